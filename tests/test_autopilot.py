"""``sls sim`` over UDP loopback: the emulated PX4 autopilot seen from a pymavlink client.

Every test starts the emulator as its own process on free loopback ports picked at run time (so
it clashes neither with other tests, nor with a concurrent run, nor with a running PX4) and
always stops it. What the emulator does in time is asserted on its own clock (the ODOMETRY time
stamps), never on the wall clock, whose pace a busy machine does not keep; wall-clock timeouts
are only there to end a test that would otherwise hang.
"""

from __future__ import annotations

import math
import os
import random
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager

import pytest
from conftest import stop_process

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mav  # noqa: E402

from mavwire.px4 import (  # noqa: E402
    HOLD,
    LAND,
    MAIN_AUTO,
    MAIN_OFFBOARD,
    MAIN_POSCTL,
    OFFBOARD,
    SUB_LOITER,
    pack_custom_mode,
    unpack_custom_mode,
)
from sim_bridge.autopilot import (  # noqa: E402
    param_float_to_int,
)
from sim_bridge.telemetry import PAYLOAD_COMPID  # noqa: E402

PURE_TICK_MASK = 0x0DFF  # every field of SET_POSITION_TARGET_LOCAL_NED ignored
HOLD_POS_MASK = 0x0DF8  # position only


class Client:
    """A pymavlink client on the emulator's offboard link."""

    def __init__(self, sysid: int) -> None:
        self.sysid = sysid
        self.conn = mavutil.mavlink_connection(
            "udpin:127.0.0.1:0", source_system=245, source_component=190)
        self.port = self.conn.port.getsockname()[1]
        self.emulator_port = 0
        self.mav = self.conn.mav
        self.t_usec = 0  # latest vehicle ODOMETRY time stamp
        self.payload_t_usec = 0
        self.mode = (0, 0)
        self.armed = False
        self.texts: list[str] = []
        self.last: dict[str, object] = {}

    def _note(self, m) -> None:
        kind = m.get_type()
        if kind == "ODOMETRY":
            if m.get_srcComponent() == PAYLOAD_COMPID:
                self.payload_t_usec = m.time_usec
                self.last["PAYLOAD"] = m
                return
            self.t_usec = m.time_usec
        elif kind == "HEARTBEAT" and m.get_srcComponent() == 1:
            self.mode = unpack_custom_mode(m.custom_mode)
            self.armed = bool(m.base_mode & 128)
        elif kind == "STATUSTEXT":
            self.texts.append(m.text)
        self.last[kind] = m

    def recv(self, timeout: float = 0.5):
        m = self.conn.recv_match(blocking=True, timeout=timeout)
        if m is not None:
            self._note(m)
        return m

    def wait(self, pred, timeout: float = 15.0, what: str = "condition"):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = self.recv(0.2)
            if m is not None and pred(m):
                return m
        raise AssertionError(f"timed out waiting for {what}")

    def command(self, command: int, *params: float, target_comp: int = 1) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        self.mav.command_long_send(self.sysid, target_comp, command, 0, *p)
        ack = self.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == command,
                        what=f"ack of {command}")
        return ack.result

    def set_mode(self, main: int, sub: int = 0) -> int:
        return self.command(mav.MAV_CMD_DO_SET_MODE, 1, main, sub)

    def param(self, name: str) -> float:
        self.mav.param_request_read_send(self.sysid, 1, name.encode(), -1)
        m = self.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name,
                      what=f"PARAM_VALUE {name}")
        if m.param_type == mav.MAV_PARAM_TYPE_INT32:
            return param_float_to_int(m.param_value)
        return m.param_value

    def setpoint(self, mask: int, x=0.0, y=0.0, z=0.0, vx=0.0, vy=0.0, vz=0.0) -> None:
        self.mav.set_position_target_local_ned_send(
            0, self.sysid, 1, mav.MAV_FRAME_LOCAL_NED, mask, x, y, z, vx, vy, vz, 0, 0, 0, 0, 0)

    def tick(self, mask: int = PURE_TICK_MASK, **kw: float) -> None:
        """Lockstep: send one tick message and wait for the tick's batch (payload ODOMETRY)."""
        before = self.payload_t_usec
        self.setpoint(mask, **kw)
        self.wait(lambda m: self.payload_t_usec > before, timeout=10.0, what="tick batch")

    def ticks_until(self, pred, max_s: float, **kw) -> None:
        n = int(max_s * 250)
        for _ in range(n):
            self.tick(**kw)
            if pred():
                return
        raise AssertionError(f"condition not reached within {max_s} s simulated")

    def close(self) -> None:
        self.conn.close()


def autopilot_heartbeat(m) -> bool:
    """The autopilot's HEARTBEAT (component 1), not the payload tracker's."""
    return m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1


def free_udp_port() -> int:
    """A UDP port on the loopback that nobody uses right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def sim(sysid: int, *args: str) -> Iterator[Client]:
    """Run ``sls sim ARGS`` on free ports with a connected client; always stop the process."""
    client = Client(sysid)
    client.emulator_port = free_udp_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "sim_bridge", "--sysid", str(sysid), "--no-gcs", "--quiet",
         "--offboard-port", str(client.emulator_port), "--offboard-remote", str(client.port),
         *args], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        client.wait(lambda m: m.get_type() == "HEARTBEAT", timeout=30, what="first heartbeat")
        yield client
        assert proc.poll() is None, "emulator exited early"
    finally:
        client.close()
        stop_process(proc)


@pytest.mark.slow
def test_heartbeat_fields() -> None:
    with sim(41) as c:
        hb = c.wait(autopilot_heartbeat, what="heartbeat")
        assert hb.get_srcSystem() == 41 and hb.get_srcComponent() == 1
        assert hb.autopilot == mav.MAV_AUTOPILOT_PX4 and hb.type == mav.MAV_TYPE_QUADROTOR
        assert hb.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        assert not hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
        assert hb.custom_mode == pack_custom_mode(MAIN_AUTO, SUB_LOITER) == (4 << 16) | (3 << 24)
        assert hb.system_status == mav.MAV_STATE_STANDBY
        assert hb.mavlink_version == 3
        # 1 Hz: two more heartbeats take two seconds of the vehicle's clock (the payload
        # tracker's ODOMETRY, every 4 ms tick, closes each tick's batch)
        t0 = c.payload_t_usec
        for _ in range(2):
            c.wait(autopilot_heartbeat, what="heartbeat")
        assert (c.payload_t_usec - t0) * 1e-6 == pytest.approx(2.0, abs=0.01)


@pytest.mark.slow
def test_command_acks_and_message_interval() -> None:
    with sim(42) as c:
        assert c.command(31999) == mav.MAV_RESULT_UNSUPPORTED
        assert c.command(mav.MAV_CMD_REQUEST_MESSAGE,
                         mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == mav.MAV_RESULT_ACCEPTED
        v = c.wait(lambda m: m.get_type() == "AUTOPILOT_VERSION", what="AUTOPILOT_VERSION")
        assert v.capabilities & mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        assert c.command(mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1) == mav.MAV_RESULT_ACCEPTED
        c.wait(lambda m: m.get_type() == "AUTOPILOT_VERSION", what="AUTOPILOT_VERSION (legacy)")
        # COMMAND_INT is answered too
        c.mav.command_int_send(c.sysid, 1, 0, 31998, 0, 0, 0, 0, 0, 0, 0, 0, 0)
        ack = c.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == 31998, what="ack")
        assert ack.result == mav.MAV_RESULT_UNSUPPORTED
        # SET_MESSAGE_INTERVAL: ATTITUDE at 100 Hz, then off
        rid = mav.MAVLINK_MSG_ID_ATTITUDE
        assert c.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, rid, 10000) == mav.MAV_RESULT_ACCEPTED
        c.wait(lambda m: m.get_type() == "MESSAGE_INTERVAL" and m.interval_us == 10000,
               what="MESSAGE_INTERVAL")
        stamps: list[int] = []
        while len(stamps) < 50:
            m = c.wait(lambda m: m.get_type() == "ATTITUDE", what="ATTITUDE")
            stamps.append(m.time_boot_ms)
        mean_ms = (stamps[-1] - stamps[10]) / (len(stamps) - 11)
        assert mean_ms == pytest.approx(10.0, abs=0.5)  # 100 Hz in simulated time, on ticks
        assert c.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, rid, -1) == mav.MAV_RESULT_ACCEPTED
        time.sleep(0.2)
        drain_until = time.monotonic() + 1.0  # bounded: other streams keep arriving
        while time.monotonic() < drain_until and c.recv(0.05) is not None:
            pass
        t0 = time.monotonic()
        while time.monotonic() - t0 < 0.5:
            m = c.recv(0.1)
            assert m is None or m.get_type() != "ATTITUDE"
        # all telemetry of the issue is there, and the payload tracker speaks as its component
        seen = set()
        t_end = c.payload_t_usec + 2_500_000  # 2.5 s of the vehicle's clock
        deadline = time.monotonic() + 60.0
        while c.payload_t_usec < t_end and time.monotonic() < deadline:
            m = c.recv(0.1)
            if m is not None:
                seen.add((m.get_type(), m.get_srcComponent()))
        for kind in ("ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "ODOMETRY", "HIGHRES_IMU",
                     "SYS_STATUS", "EXTENDED_SYS_STATE", "HOME_POSITION", "GLOBAL_POSITION_INT",
                     "BATTERY_STATUS"):
            assert (kind, 1) in seen, kind
        assert ("ODOMETRY", PAYLOAD_COMPID) in seen


def test_param_protocol() -> None:
    with sim(43) as c:
        c.mav.param_request_list_send(c.sysid, 1)
        got: dict[str, object] = {}
        t0 = time.monotonic()
        count = None
        while time.monotonic() - t0 < 30 and (count is None or len(got) < count):
            m = c.recv(0.2)
            if m is not None and m.get_type() == "PARAM_VALUE":
                got[m.param_id] = m
                count = m.param_count
        assert count is not None and len(got) == count
        for name in ("COM_OF_LOSS_T", "COM_OBL_RC_ACT", "MPC_XY_P", "MC_ROLL_P", "SLS_MASS_Q",
                     "SLS_CABLE_L", "SLS_RX_BAD_CRC"):
            assert name in got, name
        assert c.param("COM_OF_LOSS_T") == pytest.approx(1.0)
        assert c.param("COM_OBL_RC_ACT") == 4  # Land, byte-wise INT32
        assert c.param("MPC_XY_P") == pytest.approx(0.95)
        assert c.param("SLS_CABLE_L") == pytest.approx(1.0)
        # read by index
        c.mav.param_request_read_send(c.sysid, 1, b"", 0)
        c.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_index == 0, what="index 0")
        # set: writable float, byte-wise int, read-only
        c.mav.param_set_send(c.sysid, 1, b"COM_OF_LOSS_T", 0.5, mav.MAV_PARAM_TYPE_REAL32)
        m = c.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "COM_OF_LOSS_T",
                   what="echo")
        assert m.param_value == pytest.approx(0.5)
        import struct

        raw5 = struct.unpack("<f", struct.pack("<i", 5))[0]
        c.mav.param_set_send(c.sysid, 1, b"COM_OBL_RC_ACT", raw5, mav.MAV_PARAM_TYPE_INT32)
        c.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "COM_OBL_RC_ACT",
               what="echo")
        assert c.param("COM_OBL_RC_ACT") == 5
        c.mav.param_set_send(c.sysid, 1, b"SLS_MASS_Q", 9.0, mav.MAV_PARAM_TYPE_REAL32)
        m = c.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "SLS_MASS_Q",
                   what="echo")
        assert m.param_value == pytest.approx(1.6)


def test_arming_rejected_by_prearm_then_accepted() -> None:
    with sim(44) as c:
        assert c.set_mode(MAIN_POSCTL) == mav.MAV_RESULT_ACCEPTED
        assert c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == \
            mav.MAV_RESULT_TEMPORARILY_REJECTED
        c.wait(lambda m: m.get_type() == "STATUSTEXT" and "Arming denied" in m.text,
               what="pre-arm STATUSTEXT")
        assert c.set_mode(MAIN_AUTO, SUB_LOITER) == mav.MAV_RESULT_ACCEPTED
        assert c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
        hb = c.wait(autopilot_heartbeat, what="heartbeat")
        assert hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
        assert hb.system_status == mav.MAV_STATE_ACTIVE
        assert c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0) == mav.MAV_RESULT_ACCEPTED


@pytest.mark.slow
def test_offboard_entry_needs_a_fresh_setpoint() -> None:
    """PX4's rule (its commander's OffboardChecks): armed, OFFBOARD needs a setpoint newer than
    COM_OF_LOSS_T (1 s), and one is enough; disarmed, any mode is taken and arming checks it."""
    with sim(45, "--lockstep") as c:
        arm = mav.MAV_CMD_COMPONENT_ARM_DISARM
        assert c.set_mode(MAIN_OFFBOARD) == mav.MAV_RESULT_ACCEPTED  # disarmed
        assert c.command(arm, 1) == mav.MAV_RESULT_TEMPORARILY_REJECTED  # no setpoint
        assert c.set_mode(MAIN_AUTO, SUB_LOITER) == mav.MAV_RESULT_ACCEPTED
        assert c.command(arm, 1) == mav.MAV_RESULT_ACCEPTED
        c.tick()
        assert c.set_mode(MAIN_OFFBOARD) == mav.MAV_RESULT_TEMPORARILY_REJECTED  # none yet
        c.tick(HOLD_POS_MASK, z=-0.1)
        for _ in range(260):  # 1.04 s (simulated) later: too old
            c.tick()
        assert c.set_mode(MAIN_OFFBOARD) == mav.MAV_RESULT_TEMPORARILY_REJECTED
        c.tick(HOLD_POS_MASK, z=-0.1)  # one setpoint: enough
        assert c.set_mode(MAIN_OFFBOARD) == mav.MAV_RESULT_ACCEPTED
        c.ticks_until(lambda: c.mode == OFFBOARD, 1.5, mask=HOLD_POS_MASK, z=-0.1)


def _takeoff(c: Client) -> None:
    assert c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
    assert c.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan,
                     math.nan) == mav.MAV_RESULT_ACCEPTED
    c.ticks_until(lambda: "Takeoff complete" in c.texts, 8.0)


@pytest.mark.slow
def test_takeoff_and_land_lift_and_set_down_the_load() -> None:
    with sim(46, "--lockstep") as c:
        c.tick()
        load0 = c.last["PAYLOAD"].z
        assert load0 == pytest.approx(0.0, abs=1e-6)  # resting on the ground
        _takeoff(c)
        c.ticks_until(lambda: c.mode == HOLD, 1.0)
        for _ in range(250):  # settle 1 s in Hold
            c.tick()
        veh, load = c.last["ODOMETRY"], c.last["PAYLOAD"]
        assert veh.z == pytest.approx(-2.6, abs=0.1)  # MIS_TAKEOFF_ALT 2.5 m above home
        assert load.z == pytest.approx(veh.z + 1.0, abs=0.05)  # lifted, hanging on the cable
        assert c.command(mav.MAV_CMD_NAV_LAND) == mav.MAV_RESULT_ACCEPTED
        c.ticks_until(lambda: not c.armed and c.mode == HOLD, 15.0)
        assert "Landing detected" in c.texts
        veh, load = c.last["ODOMETRY"], c.last["PAYLOAD"]
        assert veh.z == pytest.approx(-0.1, abs=0.02) and load.z == pytest.approx(0.0, abs=0.01)
        ext = c.last["EXTENDED_SYS_STATE"]
        assert ext.landed_state == mav.MAV_LANDED_STATE_ON_GROUND


@pytest.mark.slow
def test_offboard_loss_failsafe_lands_with_the_load() -> None:
    with sim(47, "--lockstep") as c:
        c.tick()
        _takeoff(c)
        for name in ("EXTENDED_SYS_STATE", "ODOMETRY"):  # HEARTBEAT's interval is fixed (PX4)
            msg_id = getattr(mav, f"MAVLINK_MSG_ID_{name}")
            assert c.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 4000) == \
                mav.MAV_RESULT_ACCEPTED
        hold = c.last["ODOMETRY"]
        for _ in range(300):  # 1.2 s of position setpoints, then OFFBOARD
            c.tick(HOLD_POS_MASK, x=hold.x, y=hold.y, z=hold.z)
        assert c.set_mode(MAIN_OFFBOARD) == mav.MAV_RESULT_ACCEPTED
        c.ticks_until(lambda: c.mode == OFFBOARD, 1.5, mask=HOLD_POS_MASK, x=hold.x, y=hold.y,
                      z=hold.z)  # until a heartbeat shows it
        t_last = c.t_usec  # the batch of the last setpoint's tick
        # silence: the emulator free-runs after the grace period and must leave OFFBOARD for
        # Land, which EXTENDED_SYS_STATE shows in the batch of the switch
        c.wait(lambda m: m.get_type() == "EXTENDED_SYS_STATE"
               and m.landed_state == mav.MAV_LANDED_STATE_LANDING, timeout=15,
               what="failsafe mode change")
        c.wait(lambda m: m.get_type() == "ODOMETRY" and m.get_srcComponent() == 1,
               what="the ODOMETRY of the mode change's batch")
        delay = (c.t_usec - t_last) * 1e-6
        print(f"\nfailsafe: OFFBOARD left {delay:.4f} s (simulated) after the last setpoint; "
              f"COM_OF_LOSS_T 1.0 s, error {1e3 * (delay - 1.0):+.1f} ms")
        assert delay == pytest.approx(1.0, abs=0.008)  # docs/sim.md: one 4 ms tick or less
        assert c.last["PAYLOAD"].z < -1.0  # the load still hangs when the landing begins
        assert any("offboard" in t.lower() for t in c.texts)
        c.wait(lambda m: autopilot_heartbeat(m) and c.mode != OFFBOARD, what="Land heartbeat")
        assert c.mode == LAND
        c.ticks_until(lambda: not c.armed, 15.0)  # pure ticks: not setpoints, time moves fast
        veh, load = c.last["ODOMETRY"], c.last["PAYLOAD"]
        assert veh.z == pytest.approx(-0.1, abs=0.02) and load.z == pytest.approx(0.0, abs=0.01)


def _frame(c: Client, msg) -> bytearray:
    enc = mav.MAVLink(None, srcSystem=245, srcComponent=190)
    return bytearray(msg.pack(enc))


def test_malformed_input_is_ignored_and_counted() -> None:
    with sim(48) as c:
        sock_send = c.conn.port.sendto
        addr = ("127.0.0.1", c.emulator_port)
        rng = random.Random(7)
        sock_send(bytes(rng.randrange(256) for _ in range(200)), addr)
        bad = _frame(c, mav.MAVLink_param_request_read_message(c.sysid, 1, b"MPC_XY_P", -1))
        bad[-1] ^= 0x5A
        sock_send(bytes(bad), addr)
        unknown = _frame(c, mav.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
        unknown[7:10] = bytes([0x21, 0x43, 0x00])  # message id 0x4321, not in common.xml
        sock_send(bytes(unknown), addr)
        c.mav.command_long_send(99, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        c.mav.set_actuator_control_target_send(0, 0, c.sysid, 1,
                                               [math.nan, 1.7, -0.2, 0.5, 0, 0, 0, 0])
        t0 = time.monotonic()
        while time.monotonic() - t0 < 0.5:
            m = c.recv(0.1)
            assert m is None or m.get_type() != "COMMAND_ACK", "answered a foreign command"
        assert c.param("SLS_RX_BAD_CRC") >= 1
        assert c.param("SLS_RX_UNKNOWN") >= 1
        assert c.param("SLS_RX_BAD_DATA") + c.param("SLS_RX_UNKNOWN") >= 2
        assert c.param("SLS_RX_WRONG_TGT") == 1
        assert c.param("SLS_ACT_CLAMPED") == 3
        assert any("clamped" in t for t in c.texts)
        assert not c.armed
        # still running and answering
        assert c.command(31999) == mav.MAV_RESULT_UNSUPPORTED
        c.wait(lambda m: m.get_type() == "HEARTBEAT", what="heartbeat after garbage")


def _lockstep_log(instance: int, seed: int) -> tuple[list[tuple], float, float]:
    with sim(instance, "--lockstep", "--seed", str(seed), "--gust", "0.5",
             "--start", "airborne") as c:
        log = []
        t0 = time.perf_counter()
        c.tick()
        s0 = c.payload_t_usec
        for _ in range(750):
            c.tick()
            o, p = c.last["ODOMETRY"], c.last["PAYLOAD"]
            log.append((o.time_usec, o.x, o.y, o.z, *o.q, p.time_usec, p.x, p.y, p.z))
        wall = time.perf_counter() - t0
        return log, (c.payload_t_usec - s0) * 1e-6, wall


@pytest.mark.slow
def test_lockstep_is_deterministic_and_fast() -> None:
    """Each tick message advances the vehicle's clock by exactly one 4 ms tick, so the
    simulation runs as fast as the client sends them (the speed is printed, not asserted: a
    busy machine sets it), and the same seed gives the same flight."""
    a, sim_s, wall = _lockstep_log(49, seed=3)
    b, _, _ = _lockstep_log(50, seed=3)
    d, _, _ = _lockstep_log(51, seed=4)
    assert a == b
    assert a != d
    print(f"\nlockstep: {sim_s:.2f} s simulated in {wall:.2f} s wall, "
          f"{sim_s / wall:.1f}x real time (client waits for every tick)")
    assert sim_s == pytest.approx(750 * 0.004, abs=1e-9)
    stamps = [row[8] for row in a]  # the payload tracker's ODOMETRY, one per tick
    assert all(t1 - t0 == 4000 for t0, t1 in zip(stamps, stamps[1:]))


def test_instance_offsets_ports_as_px4_sitl() -> None:
    from sim_bridge.link import PortPlan

    assert PortPlan.for_instance(0) == PortPlan(14580, 14540, 18570, 14550)
    assert PortPlan.for_instance(3) == PortPlan(14583, 14543, 18573, 14550)


@pytest.mark.slow
def test_bad_arguments_give_one_line() -> None:
    for args in (["--rate", "5"], ["--instance", "x"], ["--airframe", "/nonexistent.toml"],
                 ["--wind", "1,2"]):
        r = subprocess.run([sys.executable, "-m", "sim_bridge", *args], capture_output=True,
                           text=True, timeout=30)
        assert r.returncode == 2, args
        assert r.stderr.count("\n") == 1 and "error" in r.stderr, (args, r.stderr)
        assert "Traceback" not in r.stderr
