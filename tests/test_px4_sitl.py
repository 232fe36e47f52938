"""A real PX4 SITL flown against ``sls sim --sitl``: ready from a cold start, arm, take off, land,
disarm; and the simulator's loss.

Runs when a PX4 SITL build (``run.sh`` and ``bin/px4``, see its README) is at ``../shared/px4-sitl``
from the repository root or at ``$SLS_PX4_SITL``; skipped otherwise. Each test starts
``sls sim --sitl --instance N``, then ``run.sh ext N`` with its working folder in a temporary
directory (:class:`offboard.flight.px4sitl.Px4Sitl`, as ``sls fly --px4`` does), and talks to
PX4 with pymavlink on PX4's offboard link. Every process runs in a
process group of its own and is stopped (and checked gone) in a ``finally`` block.
"""

from __future__ import annotations

import math
import os
import signal
import time
from collections.abc import Callable
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mav  # noqa: E402

from mavwire.px4 import PAYLOAD_COMPID  # noqa: E402
from offboard.flight.px4sitl import Px4Sitl, group_gone, stop_group  # noqa: E402
from sim_bridge.sitl import LOAD_PORT  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PX4_DIR = Path(os.environ.get("SLS_PX4_SITL") or ROOT.parent / "shared" / "px4-sitl")
INSTANCE = int(os.environ.get("SLS_PX4_INSTANCE", "80"))
READY_TIMEOUT_S = 60.0  # wall clock

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not (PX4_DIR / "run.sh").is_file() or not (PX4_DIR / "bin/px4").is_file(),
                       reason=f"no PX4 SITL build at {PX4_DIR} (set SLS_PX4_SITL)"),
]


def _stop_group(proc) -> float:
    """Stop a process group (:func:`offboard.flight.px4sitl.stop_group`); the seconds it took.
    Asserts the group is gone."""
    took = stop_group(proc)
    assert group_gone(proc), f"process group {proc.pid} ({proc.args[0]}) outlived its stop"
    return took


class Companion:
    """The offboard computer's two links: PX4's offboard link and the simulator's load link
    (pymavlink), and what arrived on them."""

    def __init__(self, instance: int) -> None:
        # PX4 instance N listens on UDP 14580+N and answers its first sender; it sends to
        # 14540+N only for N <= 9 (14549 above), so speak first, from a port of our own
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{14580 + instance}",
                                               source_system=255, source_component=190)
        self.load = mavutil.mavlink_connection(f"udpin:127.0.0.1:{LOAD_PORT + instance}")
        self.sysid = instance + 1
        self.texts: list[str] = []
        self.last: dict[str, object] = {}
        self.odometry = None  # the latest load ODOMETRY

    def heartbeat(self) -> None:
        self.conn.mav.heartbeat_send(mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID,
                                     0, 0, mav.MAV_STATE_ACTIVE)

    def pump(self, timeout: float = 0.1) -> None:
        """Read what has arrived on both links for up to ``timeout`` s; a HEARTBEAT of ours."""
        end = time.monotonic() + timeout
        self.heartbeat()
        while True:
            while (m := self.load.recv_match(type="ODOMETRY", blocking=False)) is not None:
                self.odometry = m
            m = self.conn.recv_match(blocking=True, timeout=max(0.0, end - time.monotonic()))
            if m is None:
                return
            if m.get_srcSystem() != self.sysid:
                continue
            self.last[m.get_type()] = m
            if m.get_type() == "STATUSTEXT":
                self.texts.append(m.text)

    def wait(self, what: str, cond: Callable[[], bool], timeout: float) -> float:
        """Pump until ``cond()``; the wall-clock seconds it took. Fails naming ``what``."""
        t0 = time.monotonic()
        while not cond():
            if time.monotonic() - t0 > timeout:
                raise AssertionError(f"no {what} within {timeout:g} s; PX4 said: "
                                     + "; ".join(self.texts[-8:]))
            self.pump(0.1)
        return time.monotonic() - t0

    def command(self, cmd: int, *params: float) -> int:
        """COMMAND_LONG to the autopilot; its COMMAND_ACK result."""
        p = list(params) + [0.0] * (7 - len(params))
        self.last.pop("COMMAND_ACK", None)
        for _ in range(5):
            self.conn.mav.command_long_send(self.sysid, 1, cmd, 0, *p)
            t0 = time.monotonic()
            while time.monotonic() - t0 < 1.0:
                self.pump(0.05)
                ack = self.last.get("COMMAND_ACK")
                if ack is not None and ack.command == cmd:
                    return ack.result
        raise AssertionError(f"no COMMAND_ACK for command {cmd}")

    def prearm_ok(self) -> bool:
        """SYS_STATUS: the pre-arm check healthy (PX4 would arm)."""
        s = self.last.get("SYS_STATUS")
        return s is not None and bool(
            s.onboard_control_sensors_health & mav.MAV_SYS_STATUS_PREARM_CHECK)

    def armed(self) -> bool:
        hb = self.last.get("HEARTBEAT")
        return hb is not None and bool(hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)

    def relative_alt(self) -> float:
        g = self.last.get("GLOBAL_POSITION_INT")
        return math.nan if g is None else g.relative_alt * 1e-3

    def landed_state(self) -> int:
        e = self.last.get("EXTENDED_SYS_STATE")
        return mav.MAV_LANDED_STATE_UNDEFINED if e is None else e.landed_state

    def px4_time(self) -> float:
        """PX4's clock (s since boot): the latest load sample's (lockstep: the simulator's time)."""
        return math.nan if self.odometry is None else self.odometry.time_usec * 1e-6

    def close(self) -> None:
        self.conn.close()
        self.load.close()


def _pair(instance: int, tmp: Path, *options: str) -> Px4Sitl:
    """``sls sim --sitl --instance N`` (with ``options``), then ``run.sh ext N`` with its working
    folder in ``tmp``, each in a process group of its own; consoles ``tmp/sim.log``,
    ``tmp/px4.log``."""
    return Px4Sitl(PX4_DIR, instance, tmp, tmp / "px4", list(options))


_SAID = ("Preflight", "commander", "health_and_arming", "simulator_mavlink", "ekf2", "Fail")


def test_px4_ready_arm_takeoff_land_disarm(tmp_path: Path) -> None:
    """From a cold start PX4 gets ready on the simulated sensors, arms, takes off to 5 m, holds,
    lands and disarms; the load link's load hangs a cable length below PX4's vehicle."""
    n = INSTANCE
    pair = _pair(n, tmp_path)
    com = Companion(n)
    try:
        pair.start()
        t_start = pair.px4_started
        com.wait("HEARTBEAT from PX4", lambda: "HEARTBEAT" in com.last, 30)
        com.wait("pre-arm checks passed and home set",
                 lambda: com.prearm_ok() and "HOME_POSITION" in com.last, READY_TIMEOUT_S)
        print(f"\nPX4 ready {time.monotonic() - t_start:.1f} s (wall) after its start, at "
              f"{com.px4_time():.1f} s PX4 time")

        # the load link: ODOMETRY of the load from the payload tracker, in PX4's local frame
        odo, lpos = com.odometry, com.last["LOCAL_POSITION_NED"]
        assert odo is not None, "no load ODOMETRY on the load link"
        assert (odo.get_srcSystem(), odo.get_srcComponent()) == (n + 1, PAYLOAD_COMPID)
        att = com.last["ATTITUDE"]
        print(f"at rest: load ({odo.x:.3f}, {odo.y:.3f}, {odo.z:.3f}) m at {odo.time_usec} us; "
              f"PX4's vehicle ({lpos.x:.3f}, {lpos.y:.3f}, {lpos.z:.3f}) m, ATTITUDE at "
              f"{att.time_boot_ms} ms")
        assert abs(odo.x - lpos.x) < 0.3 and abs(odo.y - lpos.y) < 0.3
        assert abs(odo.time_usec * 1e-3 - att.time_boot_ms) < 500  # one clock

        home_amsl = com.last["HOME_POSITION"].altitude * 1e-3
        assert com.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
        com.wait("armed HEARTBEAT", com.armed, 10)
        t_arm = com.px4_time()
        assert com.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan,
                           home_amsl + 5.0) == mav.MAV_RESULT_ACCEPTED
        com.wait("5 m", lambda: com.relative_alt() > 4.7, 60)
        climb = com.px4_time() - t_arm
        t_hold = com.px4_time()
        alts, cable = [], []
        while com.px4_time() - t_hold < 3.0:
            com.pump(0.05)
            o, lp = com.odometry, com.last["LOCAL_POSITION_NED"]
            cable.append(math.dist((o.x, o.y, o.z), (lp.x, lp.y, lp.z)))
            alts.append(com.relative_alt())
        print(f"took off: 4.7 m {climb:.1f} s (PX4 time) after arming; held 3 s at "
              f"{min(alts):.2f}..{max(alts):.2f} m; load to PX4's vehicle "
              f"{min(cable):.3f}..{max(cable):.3f} m")
        assert min(alts) > 4.5 and max(alts) < 5.5
        assert 0.9 < sum(cable) / len(cable) < 1.1  # the 1 m cable, taut
        t_land = com.px4_time()
        assert com.command(mav.MAV_CMD_NAV_LAND) == mav.MAV_RESULT_ACCEPTED
        com.wait("landing and disarm", lambda: not com.armed(), 90)
        print(f"landed and disarmed {com.px4_time() - t_land:.1f} s (PX4 time) after the land "
              f"command; landed state {com.landed_state()}")
        assert com.landed_state() == mav.MAV_LANDED_STATE_ON_GROUND
        print("PX4 said:\n  " + "\n  ".join(pair.said(*_SAID)))
        _stop_group(pair.px4)
        assert pair.sim.wait(10) == 0  # PX4 gone: the simulator ends by itself
    finally:
        com.close()
        assert pair.stop(), "a process group outlived its stop"


def test_px4_refuses_ideal_sensors(tmp_path: Path) -> None:
    """Without noise (``--sensor-noise 0``) PX4 marks the sensors stale and never gets ready."""
    n = INSTANCE + 1
    pair = _pair(n, tmp_path, "--sensor-noise", "0", "--speed-factor", "0")
    com = Companion(n)
    try:
        pair.start()
        com.wait("30 s of PX4 time", lambda: com.px4_time() > 30.0, 60)
        assert not com.prearm_ok()
        result = com.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        print(f"\narming at {com.px4_time():.0f} s PX4 time: result {result}; PX4 said:\n  "
              + "\n  ".join(pair.said(*_SAID)))
        assert result != mav.MAV_RESULT_ACCEPTED
    finally:
        com.close()
        assert pair.stop(), "a process group outlived its stop"


def test_px4_notices_the_simulator_lost_and_stops_cleanly(tmp_path: Path) -> None:
    """Kill ``sls sim`` under a running PX4: PX4's clock (lockstep) stops, its link goes silent,
    and PX4 then stops on SIGTERM like any other time, leaving no process behind."""
    n = INSTANCE + 2
    pair = _pair(n, tmp_path)
    com = Companion(n)
    try:
        pair.start()
        sim, px4 = pair.sim, pair.px4
        com.wait("HEARTBEAT from PX4", lambda: "HEARTBEAT" in com.last, 30)
        com.pump(2.0)
        os.killpg(sim.pid, signal.SIGKILL)
        sim.wait(5)
        t_kill = time.monotonic()
        com.pump(0.5)
        com.last.clear()
        com.pump(3.0)
        silent = "HEARTBEAT" not in com.last
        print(f"\nafter the simulator's loss PX4's link is silent: {silent}; PX4 said:\n  "
              + "\n  ".join(pair.said(*_SAID)[-4:]))
        assert silent, "PX4 went on without its simulator"  # its clock stopped with it
        assert px4.poll() is None, "PX4 exited on the simulator's loss"
        took = _stop_group(px4)
        print(f"PX4 stopped {took:.1f} s after SIGTERM ({time.monotonic() - t_kill:.1f} s "
              f"after the loss)")
        assert took < 10
    finally:
        com.close()
        assert pair.stop(), "a process group outlived its stop"
