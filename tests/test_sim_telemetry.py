"""``sls sim`` telemetry: streams up to the physics rate, SYS_STATUS, geodetic rounding, the
payload tracker's heartbeat, HEARTBEAT mode flags, start position and the command line's numbers.

In-process (the emulator's runner on a loopback socket, a pymavlink client on another), so fast.
"""

from __future__ import annotations

import math
import os
import select
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mav  # noqa: E402

from airframe import load_airframe  # noqa: E402
from mavwire.px4 import (  # noqa: E402
    MAIN_ALTCTL,
    MAIN_AUTO,
    MAIN_POSCTL,
    SUB_LOITER,
)
from sim_bridge.autopilot import (  # noqa: E402
    Autopilot,
    StartOptions,
)
from sim_bridge.cli import SimRunner, _start_options, build_parser, main  # noqa: E402
from sim_bridge.link import CODEC, Endpoint  # noqa: E402
from sim_bridge.snapshot import HOME_ALT_M, Snapshot  # noqa: E402
from sim_bridge.streams import StreamTable  # noqa: E402
from sim_bridge.telemetry import (  # noqa: E402
    AUTOPILOT_COMPID,
    PAYLOAD_COMPID,
    PAYLOAD_STREAM,
    OdometryFrames,
    global_position_int,
    home_position,
    odometry,
    payload_odometry,
    sys_status,
)

AF = load_airframe()
TICK = 1 / 250
SYSID = 7
AIRBORNE = StartOptions(start="airborne", load_altitude=3.0)


class Wire:
    """The emulator's runner with its offboard link, and a pymavlink client on that link."""

    def __init__(self, ap: Autopilot) -> None:
        self.conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=245,
                                               source_component=190)
        self.ep = Endpoint("offboard", 0, self.conn.port.getsockname()[1], SYSID)
        self.streams = StreamTable("offboard", TICK, ap.plant.substep(TICK))
        self.runner = SimRunner(ap, [(self.ep, self.streams)], lockstep=False, grace=0.2,
                                duration=0.0)
        self.first: list = []

    def received(self) -> list:
        """What the client has received so far, in order of arrival."""
        out = []
        while (m := self.conn.recv_match(blocking=False)) is not None:
            out.append(m)
        return out

    def command(self, cmd: int, *params: float, target_comp: int = 1) -> list:
        """A COMMAND_LONG handled by the emulator; the replies received."""
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(SYSID, target_comp, cmd, 0, *p)
        select.select([self.ep.sock], [], [], 2.0)
        self.runner._service([self.ep])
        select.select([self.conn.port], [], [], 2.0)
        return self.received()

    def close(self) -> None:
        """Release both sockets."""
        self.ep.close()
        self.conn.close()


@contextmanager
def wire(ap: Autopilot) -> Iterator[Wire]:
    """A :class:`Wire` whose client has heard the first tick's telemetry (``first``), so that
    it knows where to send; always closed."""
    w = Wire(ap)
    try:
        w.runner._tick()
        select.select([w.conn.port], [], [], 2.0)
        w.first = w.received()
        yield w
    finally:
        w.close()


def _reference_states(ticks: int) -> dict[int, tuple[list[float], list[float]]]:
    """time_usec -> (plant state, specific force) of an identical vehicle after each substep,
    read through the plant's own substep hook (the same simulation without any telemetry)."""
    ref = Autopilot(AF, sysid=SYSID, tick=TICK, options=AIRBORNE)
    out = {}

    def note() -> None:
        out[int(round(ref.t * 1e6))] = (ref.plant.raw_state(), ref.plant.specific_force().tolist())

    for _ in range(ticks):
        ref.tick(note)
        note()
    return out


def test_streams_run_up_to_the_physics_rate_with_each_substeps_state() -> None:
    ap = Autopilot(AF, sysid=SYSID, tick=TICK, options=AIRBORNE)
    with wire(ap) as w:
        assert not w.streams.fine
        replies = w.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_HIGHRES_IMU, 1000)
        reply = [m for m in replies if m.get_type() == "MESSAGE_INTERVAL"]
        assert reply and reply[0].interval_us == 1000  # one physics step, not one tick (4000)
        replies = w.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE, 2000)
        assert [m.interval_us for m in replies if m.get_type() == "MESSAGE_INTERVAL"] == [2000]
        assert w.streams.fine
        ticks = 50
        arrived = []
        for _ in range(ticks):
            w.runner._tick()
            select.select([w.conn.port], [], [], 2.0)
            arrived += w.received()
    ref = _reference_states(ticks + 1)  # the wire's vehicle ticked once before the commands
    imu = [m for m in arrived if m.get_type() == "HIGHRES_IMU"]
    stamps = [m.time_usec for m in imu]
    assert len(stamps) == 4 * ticks  # 1 kHz with the 250 Hz tick
    assert all(b - a == 1000 for a, b in zip(stamps, stamps[1:], strict=False))
    for m in imu:
        s, f = ref[m.time_usec]
        assert (m.xgyro, m.ygyro, m.zgyro) == pytest.approx(s[10:13], rel=1e-6, abs=1e-7)
        assert (m.xacc, m.yacc, m.zacc) == pytest.approx(f, rel=1e-6, abs=1e-6)
        assert m.pressure_alt == pytest.approx(HOME_ALT_M - s[2], abs=1e-4)
    # 500 Hz from its first (at once: the next substep), on even milliseconds after it
    att_ms = [m.time_boot_ms for m in arrived if m.get_type() == "ATTITUDE"][1:]
    assert len(att_ms) == 2 * ticks and all(b - a == 2 for a, b in zip(att_ms, att_ms[1:],
                                                                       strict=False))
    # the tick's own batch still closes with the payload tracker's ODOMETRY, at the tick time,
    # after the substeps' telemetry
    kinds = [(m.get_type(), m.get_srcComponent()) for m in arrived]
    closes = [i for i, k in enumerate(kinds) if k == ("ODOMETRY", PAYLOAD_COMPID)]
    assert len(closes) == ticks and closes[-1] == len(arrived) - 1
    for i in closes:
        t_us = arrived[i].time_usec
        assert t_us % 4000 == 0
        assert max(m.time_usec for m in arrived[:i] if m.get_type() == "HIGHRES_IMU") == t_us
    # the observed run is the same simulation as the unobserved one
    assert ap.plant.raw_state() == ref[int(round(ap.t * 1e6))][0]


def test_fast_streams_off_again_bring_back_the_one_call_tick() -> None:
    ap = Autopilot(AF, sysid=SYSID, tick=TICK, options=AIRBORNE)
    with wire(ap) as w:
        w.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_HIGHRES_IMU, 1000)
        assert w.streams.fine
        w.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_HIGHRES_IMU, 0)
        assert not w.streams.fine
        w.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_HIGHRES_IMU, 4000)
        assert not w.streams.fine  # once a tick: no substeps to observe
        calls = []
        plant_step = ap.plant.step
        ap.plant.step = lambda dt, **kw: calls.append(kw["on_substep"]) or plant_step(dt, **kw)
        w.runner._tick()
        assert calls == [None]


def test_sys_status_prearm_check_follows_the_pre_arm_checks() -> None:
    bit = mav.MAV_SYS_STATUS_PREARM_CHECK
    ap = Autopilot(AF, sysid=SYSID, tick=TICK)
    m = sys_status(ap.snapshot())
    assert m.onboard_control_sensors_present & bit and m.onboard_control_sensors_enabled & bit
    assert m.onboard_control_sensors_health & bit  # landed, Hold: arming would pass
    assert ap.set_mode(MAIN_POSCTL, 0) == mav.MAV_RESULT_ACCEPTED
    assert ap.prearm_failure() is not None
    m = sys_status(ap.snapshot())
    assert m.onboard_control_sensors_enabled & bit and not m.onboard_control_sensors_health & bit
    assert ap.set_mode(MAIN_AUTO, SUB_LOITER) == mav.MAV_RESULT_ACCEPTED
    assert ap.arm() == mav.MAV_RESULT_ACCEPTED
    assert sys_status(ap.snapshot()).onboard_control_sensors_health & bit  # armed: healthy


def _snapshot(**kw: object) -> Snapshot:
    base = dict(t=1.0, position=(0.0, 0.0, 0.0), velocity=(0.0, 0.0, 0.0),
                quat=(1.0, 0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0), specific_force=(0, 0, -9.8),
                load_position=(0.0, 0.0, 1.0), load_velocity=(0.0, 0.0, 0.0), armed=False,
                base_mode=0, custom_mode=0, system_status=0, landed_state=0)
    return Snapshot(**{**base, **kw})


def test_millimetre_altitudes_round_to_the_nearest() -> None:
    up = _snapshot(position=(0.0, 0.0, -0.0017))  # 1.7 mm above home
    m = global_position_int(up)
    assert (m.alt, m.relative_alt) == (488002, 2)  # not 488001, 1 (truncated)
    down = _snapshot(position=(0.0, 0.0, 0.0017))
    m = global_position_int(down)
    assert (m.alt, m.relative_alt) == (487998, -2)  # not 487999, -1
    assert home_position(_snapshot(home=(0.0, 0.0, -0.0017))).altitude == 488002
    # degE7 to the nearest too: 1.2 m north and east of home
    m = global_position_int(_snapshot(position=(1.2, 1.2, 0.0)))
    lat = 47.397742 + math.degrees(1.2 / 6371000.0)
    lon = 8.545594 + math.degrees(1.2 / (6371000.0 * math.cos(math.radians(47.397742))))
    assert (m.lat, m.lon) == (round(lat * 1e7), round(lon * 1e7))


def test_payload_tracker_sends_no_heartbeat() -> None:
    """Only the autopilot sends a HEARTBEAT on the vehicle's system id: pymavlink reads the
    system's last one for its mode changes by name (docs/conformance.md)."""
    ap = Autopilot(AF, sysid=SYSID, tick=TICK)
    with wire(ap) as w:
        beats = [m for m in w.first if m.get_type() == "HEARTBEAT"]
        assert [m.get_srcComponent() for m in beats] == [1]
        # pymavlink holds on to the autopilot as the vehicle, and its last HEARTBEAT is PX4's
        state = w.conn.sysid_state[SYSID]
        assert w.conn.target_system == SYSID
        assert (state.mav_type, state.mav_autopilot) == (mav.MAV_TYPE_QUADROTOR,
                                                         mav.MAV_AUTOPILOT_PX4)
        assert w.conn.field("HEARTBEAT", "autopilot", None) == mav.MAV_AUTOPILOT_PX4
        # 1 Hz in simulated time, the autopilot's only
        arrived = []
        for _ in range(250):
            w.runner._tick()
            select.select([w.conn.port], [], [], 2.0)
            arrived += w.received()
        assert [m.get_srcComponent() for m in arrived if m.get_type() == "HEARTBEAT"] == [1]
        # the tracker's ODOMETRY is turned off by SET_MESSAGE_INTERVAL -1 to component 197
        replies = w.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ODOMETRY, -1,
                            target_comp=PAYLOAD_COMPID)
        assert [(m.get_srcComponent(), m.interval_us) for m in replies
                if m.get_type() == "MESSAGE_INTERVAL"] == [(PAYLOAD_COMPID, -1)]
        assert w.streams.interval_us(PAYLOAD_STREAM) == -1


def test_heartbeat_mode_flags_are_px4s() -> None:
    F = mav
    ap = Autopilot(AF, sysid=SYSID, tick=TICK)
    custom = F.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    auto = F.MAV_MODE_FLAG_AUTO_ENABLED | F.MAV_MODE_FLAG_STABILIZE_ENABLED | \
        F.MAV_MODE_FLAG_GUIDED_ENABLED
    manual = F.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | F.MAV_MODE_FLAG_STABILIZE_ENABLED
    assert ap.base_mode() == custom | auto  # Hold
    ap.set_mode(MAIN_ALTCTL, 0)
    assert ap.base_mode() == custom | manual  # Altitude: not GUIDED
    ap.set_mode(MAIN_POSCTL, 0)
    assert ap.base_mode() == custom | manual | F.MAV_MODE_FLAG_GUIDED_ENABLED
    ap.set_mode(MAIN_AUTO, SUB_LOITER)
    ap.arm()
    assert ap.base_mode() == custom | auto | F.MAV_MODE_FLAG_SAFETY_ARMED


@pytest.mark.parametrize("start", ["landed", "airborne"])
def test_start_position_and_heading(start: str) -> None:
    ns = build_parser().parse_args(["--start", start, "--position", "3,-4", "--heading", "90"])
    opts = _start_options(ns)
    assert opts.position == (3.0, -4.0) and opts.yaw == pytest.approx(math.pi / 2)
    ap = Autopilot(AF, sysid=SYSID, tick=TICK, options=opts)
    for _ in range(50):
        ap.tick()
    s = ap.snapshot()
    assert s.position[:2] == pytest.approx((3.0, -4.0), abs=0.02)
    assert s.load_position[:2] == pytest.approx((3.0, -4.0), abs=0.02)
    assert math.degrees(s.euler()[2]) == pytest.approx(90.0, abs=0.1)
    home = home_position(s)
    assert (home.x, home.y, home.z) == pytest.approx((3.0, -4.0, -0.1))  # home where it starts
    assert home.q == pytest.approx([math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5)])
    gpi = global_position_int(s)
    assert (gpi.lat, gpi.lon) == (home.latitude, home.longitude) or start == "airborne"
    assert gpi.hdg == pytest.approx(9000, abs=10)
    if start == "airborne":
        assert -s.load_position[2] == pytest.approx(1.5, abs=0.02)
        assert gpi.relative_alt == pytest.approx(2400, abs=20)  # L above the load, from home
    else:
        assert gpi.relative_alt == 0


@pytest.mark.parametrize("args, option", [
    (["--wind", "nan,0,0"], "--wind"), (["--wind", "0,inf,0"], "--wind"),
    (["--physics-rate", "nan"], "--physics-rate"), (["--physics-rate", "500"], "--physics-rate"),
    (["--rate", "inf"], "--rate"), (["--gust", "nan"], "--gust"),
    (["--altitude", "nan"], "--altitude"), (["--altitude", "-1"], "--altitude"),
    (["--altitude", "1e7"], "--altitude"),
    (["--grace", "inf"], "--grace"), (["--duration", "nan"], "--duration"),
    (["--heading", "nan"], "--heading"), (["--position", "nan,0"], "--position"),
    (["--position", "1,2,3"], "--position"), (["--position", "20000,0"], "--position"),
])
def test_bad_numbers_give_one_line_naming_the_option(args: list[str], option: str,
                                                      capsys: pytest.CaptureFixture) -> None:
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("sls sim: error:") and option in err, err


def test_a_non_finite_message_interval_is_denied_and_changes_nothing() -> None:
    ap = Autopilot(AF, sysid=SYSID, tick=TICK)
    streams = StreamTable("offboard", TICK, ap.plant.substep(TICK))
    for bad in (math.nan, math.inf):
        cmd = mav.MAVLink_command_long_message(SYSID, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                               mav.MAVLINK_MSG_ID_ATTITUDE, bad, 0, 0, 0, 0, 0)
        ack = ap.handle(cmd, streams)[0][0]
        assert ack.result == mav.MAV_RESULT_DENIED
        assert streams.interval_us("ATTITUDE") == 10_000  # the default, 100 Hz


def test_a_frame_torn_at_the_datagram_end_is_counted() -> None:
    """A datagram of one whole frame and the start of another: the whole one is taken, the torn
    one counted as bad data (UDP never completes it)."""
    import socket

    from sim_bridge.link import Endpoint, mavlink

    ep = Endpoint("test", 0, 9, 1)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        enc = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
        whole = bytes(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(enc))
        torn = bytes(mavlink.MAVLink_param_request_read_message(1, 1, b"MPC_XY_P", -1).pack(enc))
        tx.sendto(whole + torn[:9], ep.sock.getsockname())
        ep.sock.settimeout(2.0)
        ep.sock.setblocking(True)
        msgs = ep.receive_datagram()
        assert [m.get_type() for m in msgs] == ["HEARTBEAT"]
        assert ep.counters.bad_data == 1 and ep.counters.messages == 1
    finally:
        tx.close()
        ep.close()


def test_lockstep_odometry_frames_are_the_encoders_frames() -> None:
    """OdometryFrames packs, from the plant's state, the very bytes the ODOMETRY encoders'
    records framed by the link give, for the vehicle and the payload tracker."""
    rng = np.random.default_rng(11)
    ep = Endpoint("offboard", 0, 9, 7)
    frames = OdometryFrames(ep.sysid)
    try:
        for k in range(200):
            q = rng.normal(size=4)
            s = [*rng.normal(size=6) * 10.0 ** (k % 5 - 2), *(q / np.linalg.norm(q)),
                 *rng.normal(size=9)]
            s = [float(v) for v in s]
            t = k * 0.004 + rng.uniform(0, 1e-3)
            snap = _snapshot(t=t, position=s[0:3], velocity=s[3:6], quat=s[6:10], rates=s[10:13],
                             load_position=s[13:16], load_velocity=s[16:19])
            t_us = int(round(t * 1e6))
            for comp, encode, build in ((AUTOPILOT_COMPID, odometry, frames.vehicle),
                                        (PAYLOAD_COMPID, payload_odometry, frames.payload)):
                enc = ep.encoder(comp)
                want = CODEC.pack(encode(snap), enc)
                assert build(t_us, s, ep.next_seq(comp)) == want
                assert enc.seq == (k + 1) % 256
    finally:
        ep.close()
