"""pymavlink flows, as MAVProxy and plain scripts use PX4: mode changes by name, the arming checks
and the take-off rule, offboard entry and offboard loss per COM_OBL_RC_ACT, the link's peer rule,
and the message set and rates on each link, run unchanged against the emulator and a real PX4.
"""

from __future__ import annotations

import math
import time
from collections import Counter

import pytest

from .clients import Link, mav, mavutil

MAIN_AUTO, MAIN_POSCTL, MAIN_OFFBOARD = 4, 3, 6
SUB_TAKEOFF, SUB_LOITER, SUB_LAND = 2, 3, 6
HOLD, LAND, TAKEOFF, OFFBOARD = (4, 3), (4, 6), (4, 2), (6, 0)
POS_ONLY = 0b110111111000  # SET_POSITION_TARGET_LOCAL_NED: x, y, z and nothing else

# the modes by pymavlink's PX4 names (MAVProxy's "mode NAME") a flow switches through, disarmed
MODES_BY_NAME = ("POSCTL", "ALTCTL", "LOITER", "MANUAL", "STABILIZED", "ACRO", "RTL", "LAND",
                 "MISSION", "TAKEOFF", "OFFBOARD", "LOITER")

# PX4 1.18 SITL's rates (Hz) on the offboard link ("onboard" mode) for what the emulator also
# sends, measured (docs/conformance.md); the emulator's must be within a factor of 2.5 (a 0.5 Hz
# message gives 1 to 3 in the 4 s measured)
PX4_OFFBOARD_RATES = {"HEARTBEAT": 1, "SYS_STATUS": 5, "EXTENDED_SYS_STATE": 5,
                      "HOME_POSITION": 0.5, "BATTERY_STATUS": 0.5, "GLOBAL_POSITION_INT": 50,
                      "GPS_RAW_INT": 10, "LOCAL_POSITION_NED": 30, "ATTITUDE": 100,
                      "ATTITUDE_QUATERNION": 50, "HIGHRES_IMU": 50, "ODOMETRY": 30,
                      "VFR_HUD": 10, "ALTITUDE": 10, "MISSION_CURRENT": 1}
PX4_GCS_RATES = {"HEARTBEAT": 1, "SYS_STATUS": 1, "EXTENDED_SYS_STATE": 1,
                 "HOME_POSITION": 0.5, "BATTERY_STATUS": 0.5, "GLOBAL_POSITION_INT": 50,
                 "GPS_RAW_INT": 5, "LOCAL_POSITION_NED": 50, "ATTITUDE": 50,
                 "ATTITUDE_QUATERNION": 50, "VFR_HUD": 4, "ALTITUDE": 1, "MISSION_CURRENT": 1}


def _setpoint(link: Link, z: float) -> None:
    link.conn.mav.set_position_target_local_ned_send(
        0, link.sysid, 1, mav.MAV_FRAME_LOCAL_NED, POS_ONLY, 0.0, 0.0, z, 0, 0, 0, 0, 0, 0, 0, 0)


def _stream(link: Link, z: float, seconds: float, until=None) -> None:
    """Setpoints at 20 Hz for ``seconds`` (or until ``until()``)."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds and not (until and until()):
        _setpoint(link, z)
        link.pump(0.05)


def test_mode_changes_by_name(vehicle, record) -> None:
    """pymavlink's ``set_mode(NAME)`` (what MAVProxy's ``mode NAME`` calls) takes the PX4 path
    (it reads the system's last HEARTBEAT) and every mode is entered while disarmed, as PX4's
    commander allows any mode change then."""
    link = Link(vehicle)
    try:
        link.ready()
        conn = link.conn
        conn.target_system, conn.target_component = vehicle.sysid, 1
        seen = []
        for name in MODES_BY_NAME:
            link.last.pop("COMMAND_ACK", None)
            conn.set_mode(name)
            t0 = time.monotonic()
            while time.monotonic() - t0 < 3.0 and conn.flightmode != name:
                link.pump(0.05)
            ack = link.last.get("COMMAND_ACK")
            seen.append(f"{name} {'ok' if conn.flightmode == name else conn.flightmode}"
                        + (f" (ack {ack.result})" if ack is not None else ""))
        record("mode change by name (pymavlink, disarmed)", ", ".join(seen))
        assert all(s.split()[1] == "ok" for s in seen), seen
    finally:
        link.close()


def test_arming_checks_and_takeoff_rule(vehicle, record) -> None:
    """Arming refused in Position without manual control and in Offboard without setpoints,
    accepted in Hold; NAV_TAKEOFF accepted disarmed (Takeoff mode); a take-off altitude below
    home accepted without descending (the vehicle stays on the ground)."""
    link = Link(vehicle)
    C = mav
    try:
        link.ready()
        home_amsl = link.last["HOME_POSITION"].altitude * 1e-3
        res = {}
        res["mode Position"] = link.set_mode(MAIN_POSCTL)
        res["arm in Position"] = link.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        res["mode Offboard (no setpoint)"] = link.set_mode(MAIN_OFFBOARD)
        res["arm in Offboard (no setpoint)"] = link.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        res["mode Hold"] = link.set_mode(MAIN_AUTO, SUB_LOITER)
        res["arm in Hold"] = link.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        res["disarm on the ground"] = link.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        res["takeoff disarmed"] = link.command(C.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan,
                                               math.nan, math.nan, math.nan)
        link.pump(1.2)
        res["mode after takeoff disarmed"] = link.mode()
        link.set_mode(MAIN_AUTO, SUB_LOITER)
        link.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        texts = len(link.texts)
        res["takeoff below home"] = link.command(C.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan,
                                                 math.nan, math.nan, home_amsl - 5.0)
        link.pump(2.5)
        res["height 2.5 s later"] = round(link.relative_alt(), 1)
        res["said"] = "; ".join(t.strip() for t in link.texts[texts:]) or "nothing"
        res["disarm after"] = link.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        record("arming checks and take-off rule", ", ".join(f"{k}: {v}" for k, v in res.items()))
        A, R = C.MAV_RESULT_ACCEPTED, C.MAV_RESULT_TEMPORARILY_REJECTED
        assert res["arm in Position"] == R and res["arm in Offboard (no setpoint)"] == R
        assert res["mode Position"] == res["mode Offboard (no setpoint)"] == A
        assert res["arm in Hold"] == res["disarm on the ground"] == A
        assert res["takeoff disarmed"] == A and res["mode after takeoff disarmed"] == TAKEOFF
        assert res["takeoff below home"] == A and res["height 2.5 s later"] < 0.3
        assert res["disarm after"] == A
    finally:
        link.close()


@pytest.mark.slow
def test_offboard_entry_and_loss(vehicle, record) -> None:
    """Armed: OFFBOARD refused without a setpoint, accepted right after one; the vehicle climbs
    on the stream; when it stops, COM_OBL_RC_ACT (4, Land) is taken after COM_OF_LOSS_T; it
    lands and disarms."""
    link = Link(vehicle)
    C = mav
    try:
        link.ready()
        res: dict[str, object] = {"COM_OBL_RC_ACT": link.set_param(
            "COM_OBL_RC_ACT", 4, C.MAV_PARAM_TYPE_INT32)}
        res["COM_OF_LOSS_T"] = link.param("COM_OF_LOSS_T")
        assert link.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 1) == C.MAV_RESULT_ACCEPTED
        link.pump(1.3)  # no setpoint for longer than COM_OF_LOSS_T
        res["offboard, no setpoint"] = link.set_mode(MAIN_OFFBOARD)
        _setpoint(link, -2.0)
        res["offboard after one setpoint"] = link.set_mode(MAIN_OFFBOARD)
        _stream(link, -2.0, 15.0, until=lambda: link.relative_alt() > 1.7)
        climbed = link.relative_alt()
        res["climbed"] = f"{climbed:.2f} m"
        t_last = time.monotonic()
        # EXTENDED_SYS_STATE (5 Hz) tells the landing sooner than the 1 Hz HEARTBEAT
        link.wait("the failsafe's landing", lambda: "EXTENDED_SYS_STATE" in link.last and
                  link.last["EXTENDED_SYS_STATE"].landed_state == C.MAV_LANDED_STATE_LANDING,
                  10.0)
        res["loss to landing"] = f"{time.monotonic() - t_last:.2f} s"
        link.wait("Land mode", lambda: link.mode() == LAND, 3.0)
        link.wait("landing and disarm", lambda: not link.armed(), 40.0)
        res["landed, disarmed; mode"] = link.mode()
        record("offboard entry and loss (COM_OBL_RC_ACT 4)",
               ", ".join(f"{k}: {v}" for k, v in res.items()))
        assert res["offboard, no setpoint"] == C.MAV_RESULT_TEMPORARILY_REJECTED
        assert res["offboard after one setpoint"] == C.MAV_RESULT_ACCEPTED
        assert climbed > 1.7
        assert 0.9 < float(res["loss to landing"].split()[0]) < 1.6
    finally:
        link.close()


def test_peer_rule(vehicle, record) -> None:
    """The first sender on a link is its peer and stays it: another sender's messages are
    handled, but the answers go to the peer."""
    a = Link(vehicle)
    b = None
    try:
        a.ready()
        b = Link(vehicle, sysid=246)
        for _ in range(3):
            b.heartbeat()
            b.conn.mav.param_request_read_send(vehicle.sysid, 1, b"COM_OF_LOSS_T", -1)
            a.pump(0.3)
        b.pump(1.5)
        a.pump(0.5)
        answers_to_a = a.counts[(1, "PARAM_VALUE")]
        to_b = sum(b.counts.values())
        record("peer rule", f"other sender's PARAM_REQUEST_READ answered to the peer: "
               f"{answers_to_a} PARAM_VALUE; messages to the other sender: {to_b}")
        assert answers_to_a >= 1 and to_b == 0
    finally:
        a.close()
        if b is not None:
            b.close()


def _rates(links: list[Link], seconds: float) -> list[dict[str, float]]:
    """Each link's messages from the autopilot per second of the vehicle's clock (the span of
    the ``time_boot_ms`` stamps received), over the same ``seconds`` of wall clock: a client
    that reads slower than the messages come still counts them all."""
    for link in links:  # what waited in the sockets is not counted
        link.pump(0.2)
        link.received.clear()
        link.keep = True
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds:
        for link in links:
            link.pump(0.02)
    out = []
    for link in links:
        link.keep = False
        mine = [m for m in link.received if m.get_srcComponent() == 1]
        stamps = [m.time_boot_ms for m in mine if m.get_type() == "ATTITUDE"]
        span = (stamps[-1] - stamps[0]) * 1e-3
        counts = Counter(m.get_type() for m in mine)
        out.append({kind: n / span for kind, n in counts.items()})
    return out


def test_message_set_and_rates(vehicle, record) -> None:
    """What the autopilot sends on the offboard and the GCS link, and how often: the messages
    common clients read, at PX4's rates within a factor of 2.5."""
    off = Link(vehicle)
    gcs = Link(vehicle, "gcs")
    try:
        off.ready()
        gcs.pump(0.5)
        rates = dict(zip(("offboard", "gcs"), _rates([off, gcs], 4.0)))
        for name, px4 in (("offboard", PX4_OFFBOARD_RATES), ("gcs", PX4_GCS_RATES)):
            got = rates[name]
            record(f"message rates, {name} link", ", ".join(
                f"{k} {got[k]:.1f}" for k in sorted(got)))
            for kind, hz in px4.items():
                assert kind in got, f"{name}: no {kind}"
                assert hz / 2.5 <= got[kind] <= hz * 2.5, f"{name}: {kind} {got[kind]:.1f} Hz"
    finally:
        off.close()
        gcs.close()


def test_mission_transfer_mavproxy_style(vehicle, record) -> None:
    """A mission uploaded with MISSION_ITEM_INT and listed back as MAVProxy's ``wp list`` does,
    with the float MISSION_REQUEST / MISSION_ITEM; then cleared."""
    link = Link(vehicle)
    C = mav
    try:
        link.wait("a HEARTBEAT", lambda: "HEARTBEAT" in link.last, 15.0)
        lat, lon = 473977420, 85455940
        items = [(C.MAV_CMD_NAV_TAKEOFF, lat, lon, 5.0), (C.MAV_CMD_NAV_WAYPOINT, lat + 900,
                                                          lon, 5.0)]
        link.conn.mav.mission_count_send(link.sysid, 1, len(items), 0)
        for _ in items:
            req = link.wait_message("MISSION_REQUEST_INT", 5.0)
            cmd, x, y, z = items[req.seq]
            link.conn.mav.mission_item_int_send(
                link.sysid, 1, req.seq, C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, cmd, 0, 1, 0, 0, 0,
                math.nan, x, y, z, 0)
        ack = link.wait_message("MISSION_ACK", 5.0)
        link.conn.waypoint_request_list_send()
        count = link.wait_message("MISSION_COUNT", 5.0).count
        back = []
        for seq in range(count):
            link.conn.waypoint_request_send(seq)
            m = link.wait_message("MISSION_ITEM", 5.0, lambda m, seq=seq: m.seq == seq)
            back.append((m.command, round(m.x * 1e7), round(m.y * 1e7), m.z, m.frame))
        link.conn.mav.mission_ack_send(link.sysid, 1, C.MAV_MISSION_ACCEPTED, 0)
        link.conn.waypoint_clear_all_send()
        cleared = link.wait_message("MISSION_ACK", 5.0)
        record("mission transfer (pymavlink, MAVProxy's wp list)",
               f"upload ACK {ack.type}, {count} items listed with MISSION_REQUEST: {back}; "
               f"clear ACK {cleared.type}")
        assert ack.type == cleared.type == C.MAV_MISSION_ACCEPTED
        for got, sent in zip(back, items, strict=True):  # float32 degrees: 1e-6 deg apart
            assert got[0] == sent[0] and got[3] == sent[3]
            assert abs(got[1] - sent[1]) < 50 and abs(got[2] - sent[2]) < 50
        assert all(b[4] == C.MAV_FRAME_GLOBAL_RELATIVE_ALT for b in back)
    finally:
        link.close()


def test_pymavlink_vehicle_view(vehicle, record) -> None:
    """pymavlink's view of the vehicle: the autopilot's system and component, PX4's mode map,
    the armed state and mode from the autopilot's HEARTBEAT only."""
    conn = mavutil.mavlink_connection(vehicle.pymavlink_url(), source_system=245)
    try:
        conn.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 4)
        hb = conn.wait_heartbeat(timeout=15)
        assert hb is not None
        t0 = time.monotonic()
        while time.monotonic() - t0 < 3.0:
            conn.recv_match(blocking=True, timeout=0.1)
        last = conn.messages["HEARTBEAT"]
        record("pymavlink's view", f"target {conn.target_system}/{conn.target_component}, "
               f"last HEARTBEAT from component {last.get_srcComponent()}, autopilot "
               f"{last.autopilot}, mode {conn.flightmode}, map "
               f"{'PX4' if conn.mode_mapping() is mavutil.px4_map else 'other'}")
        assert conn.target_system == vehicle.sysid
        assert last.autopilot == mav.MAV_AUTOPILOT_PX4
        assert conn.flightmode == "LOITER"
    finally:
        conn.close()
