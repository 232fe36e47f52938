"""pymavlink flows on the ground, run unchanged against the emulator and a real PX4: preflight
calibration (the COMMAND_ACK and PX4's "[cal]" STATUSTEXTs), failure injection's answer per unit
and type, and PX4's preflight auto-disarm (``COM_DISARM_PRFLT``).
"""

from __future__ import annotations

import re
import time

from .clients import Link, mav

CAL = mav.MAV_CMD_PREFLIGHT_CALIBRATION
INJECT = mav.MAV_CMD_INJECT_FAILURE
ARM = mav.MAV_CMD_COMPONENT_ARM_DISARM
GYRO, BARO, LEVEL = (1,), (0, 0, 1), (0, 0, 0, 0, 2)
ESC = (0, 0, 0, 0, 0, 0, 1)

# INJECT_FAILURE (unit, type) -> PX4 1.18 SIH's answer where the emulator's differs, and why
# (docs/conformance.md): PX4 accepts these sensor failures, the emulator has no such sensor
NOT_SIMULATED = {(0, 1): 0, (1, 1): 0, (2, 2): 0, (3, 1): 0, (8, 1): 0, (6, 1): 0, (4, 4): 0,
                 (101, 4): 0}
SAME = {(4, 1): 0, (4, 0): 0, (101, 1): 0, (101, 2): 0, (101, 0): 0, (100, 2): 3, (5, 1): 3,
        (7, 1): 3, (102, 1): 3, (104, 1): 3, (4, 3): 3}


def _cal(link: Link, params: tuple, done: str | None, timeout: float = 15.0) -> tuple:
    """One calibration: its ACK, its "[cal]" texts, and how long until ``done`` was said."""
    n = len(link.texts)
    t0 = time.monotonic()
    result = link.command(CAL, *params)
    took = None
    if done is not None:
        took = link.wait(done, lambda: any(done in t for t in link.texts[n:]), timeout)
    took = None if took is None else time.monotonic() - t0
    link.pump(1.5)  # PX4 takes the next calibration command only a moment after "done"
    said = [t.strip() for t in link.texts[n:] if t.startswith("[cal]")]
    return result, said, took


def test_calibration_failure_injection_and_preflight_disarm(vehicle, record) -> None:
    """Gyro, level and baro calibration accepted with PX4's texts, ESC denied; armed,
    calibration refused; armed and left on the ground, disarmed by the preflight auto-disarm
    about 1 s + COM_DISARM_PRFLT after arming, with PX4's words; INJECT_FAILURE's answers (last:
    PX4 may refuse to arm for a while after its sensor failures)."""
    link = Link(vehicle)
    C = mav
    try:
        link.ready()
        params = {k: link.param(k) for k in ("COM_DISARM_PRFLT", "SYS_FAILURE_EN",
                                             "MC_ORBIT_YAW_MOD", "MC_ORBIT_RAD_MAX")}
        cal = {"gyro": _cal(link, GYRO, "calibration done: gyro"),
               "level": _cal(link, LEVEL, "calibration done: level"),
               "baro": _cal(link, BARO, "calibration done: baro"),
               "esc": _cal(link, ESC, None)}
        record("calibration (pymavlink PREFLIGHT_CALIBRATION)", "; ".join(
            f"{k}: ACK {r}, {len(said)} texts {said[0] if said else ''} .. "
            f"{said[-1] if said else ''}" + (f", done in {took:.1f} s" if took else "")
            for k, (r, said, took) in cal.items()))
        for kind in ("gyro", "level", "baro"):
            result, said, _ = cal[kind]
            assert result == C.MAV_RESULT_ACCEPTED, kind
            assert said[0] == f"[cal] calibration started: 2 {kind}", said
            assert said[-1] == f"[cal] calibration done: {kind}", said
            assert all(re.fullmatch(r"\[cal\] progress <\d+>", t) for t in said[1:-1]), said
        counts = [len(cal[k][1]) for k in ("gyro", "level", "baro")]
        if vehicle.target == "px4":  # PX4 may run a gyro calibration's progress twice (24 texts)
            assert all(c >= e for c, e in zip(counts, [13, 9, 2])), counts
        else:
            assert counts == [13, 9, 2]
        assert cal["esc"][0] == C.MAV_RESULT_DENIED
        assert cal["esc"][1][0].startswith("[cal] calibration failed: Disconnect battery")

        link.ready()
        n = len(link.texts)
        assert link.command(ARM, 1) == C.MAV_RESULT_ACCEPTED
        t_arm = time.monotonic()
        armed_cal = link.command(CAL, *GYRO)
        link.wait("the preflight auto-disarm",
                  lambda: any("Disarmed" in t for t in link.texts[n:]), 25.0)
        after = time.monotonic() - t_arm
        said = next(t.strip() for t in link.texts[n:] if "Disarmed" in t)
        record("preflight auto-disarm (armed, left on the ground)",
               f"{', '.join(f'{k} {v}' for k, v in params.items())}; calibration armed: ACK "
               f"{armed_cal}; disarmed {after:.1f} s after arming: '{said}'")
        assert armed_cal == C.MAV_RESULT_TEMPORARILY_REJECTED
        assert said == "Disarmed by auto preflight disarming"
        assert 10.5 < after < 13.0
        assert params == {"COM_DISARM_PRFLT": 10.0, "SYS_FAILURE_EN": 1, "MC_ORBIT_YAW_MOD": 0,
                          "MC_ORBIT_RAD_MAX": 1000.0}

        link.set_param("SYS_FAILURE_EN", 0, C.MAV_PARAM_TYPE_INT32)
        link.pump(1.0)  # PX4's commander takes a changed parameter a moment later
        disabled = link.command(INJECT, 4, 1, 0)
        link.set_param("SYS_FAILURE_EN", 1, C.MAV_PARAM_TYPE_INT32)
        link.pump(1.0)
        answers = {}
        for ut in (*SAME, *NOT_SIMULATED):  # each failure ended before the next
            answers[ut] = link.command(INJECT, *ut, 0)
            if answers[ut] == C.MAV_RESULT_ACCEPTED and ut[1] != 0:
                link.command(INJECT, ut[0], 0, 0)
        record("failure injection answers (pymavlink INJECT_FAILURE unit/type: result)",
               f"SYS_FAILURE_EN 0, GPS off: {disabled}; SYS_FAILURE_EN 1: "
               + ", ".join(f"{u}/{t}: {r}" for (u, t), r in answers.items()))
        assert disabled == C.MAV_RESULT_DENIED
        for ut, px4 in SAME.items():
            assert answers[ut] == px4, ut
        for ut, px4 in NOT_SIMULATED.items():
            assert answers[ut] == (px4 if vehicle.target == "px4" else
                                   C.MAV_RESULT_UNSUPPORTED), ut
    finally:
        link.close()
