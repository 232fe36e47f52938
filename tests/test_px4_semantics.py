"""The emulated autopilot's PX4 1.14 semantics, driven in-process through :meth:`Autopilot.handle`
and :meth:`Autopilot.tick`: setpoint type masks and frames, attitude setpoints, the offboard-loss
failsafe, parameter types and command results.
"""

from __future__ import annotations

import math
import struct

import pytest
from pymavlink.generator.mavcrc import x25crc

from airframe import load_airframe
from mavwire.px4 import (
    LAND,
    MAIN_AUTO,
    MAIN_OFFBOARD,
    OFFBOARD,
    SUB_LOITER,
)
from sim_bridge.autopilot import (
    Autopilot,
    StartOptions,
    int_to_param_float,
    param_float_to_int,
)
from sim_bridge.link import mavlink as mav
from sim_bridge.px4_control import Setpoint, input_valid
from sim_bridge.streams import StreamTable

AF = load_airframe(None)
SYSID = 7
TICK = 1 / 250
NAN3 = (math.nan, math.nan, math.nan)

# SET_POSITION_TARGET_LOCAL_NED type masks (set bit = ignore)
IGN_X, IGN_Y, IGN_Z, IGN_VX, IGN_VY, IGN_VZ = 0x001, 0x002, 0x004, 0x008, 0x010, 0x020
IGN_POS, IGN_VEL, IGN_ACC, IGN_YAW, IGN_YAW_RATE = 0x007, 0x038, 0x1C0, 0x400, 0x800
IGN_AFZ, FORCE = 0x100, 0x200
PURE_TICK = 0x0DFF


class Vehicle:
    """An :class:`Autopilot` and the stream table of the link its messages come on."""

    def __init__(self, altitude: float | None = 2.0) -> None:
        opts = StartOptions() if altitude is None else StartOptions("airborne", altitude)
        self.ap = Autopilot(AF, sysid=SYSID, tick=TICK, options=opts)
        self.streams = StreamTable("offboard", TICK)

    def send(self, msg: mav.MAVLink_message) -> list[mav.MAVLink_message]:
        """Hand one message to the autopilot; its replies."""
        return [m for m, _ in self.ap.handle(msg, self.streams)]

    def command(self, cmd: int, *params: float, target_system: int = SYSID,
                target_component: int = 1) -> tuple[int, list[mav.MAVLink_message]]:
        """COMMAND_LONG; the ACK's result and the other replies."""
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        replies = self.send(mav.MAVLink_command_long_message(
            target_system, target_component, cmd, 0, *p))
        acks = [m for m in replies if m.get_type() == "COMMAND_ACK"]
        assert len(acks) == 1 and acks[0].command == cmd
        return acks[0].result, [m for m in replies if m.get_type() != "COMMAND_ACK"]

    def fly(self, seconds: float, msg: mav.MAVLink_message | None = None) -> None:
        """Tick for ``seconds`` of simulated time, handing ``msg`` over before each tick."""
        for _ in range(round(seconds / TICK)):
            if msg is not None:
                self.send(msg)
            self.ap.tick()

    def enter_offboard(self, msg: mav.MAVLink_message) -> None:
        """Stream ``msg`` for 1 s, switch to OFFBOARD."""
        self.fly(1.0, msg)
        assert self.command(mav.MAV_CMD_DO_SET_MODE, 1, MAIN_OFFBOARD)[0] == mav.MAV_RESULT_ACCEPTED
        assert self.ap.mode == OFFBOARD

    def set_param(self, name: str, value: float, ptype: int) -> list[mav.MAVLink_message]:
        """PARAM_SET, INT32 values byte-wise; the replies."""
        wire = int_to_param_float(int(value)) if ptype == mav.MAV_PARAM_TYPE_INT32 else value
        return self.send(mav.MAVLink_param_set_message(SYSID, 1, name.encode(), wire, ptype))

    def texts(self, part: str) -> int:
        """How many queued STATUSTEXTs contain ``part``."""
        return sum(part in text for _, text in self.ap.statustext)

    @property
    def velocity(self) -> list[float]:
        return [float(v) for v in self.ap.plant.vehicle_velocity()]

    @property
    def position(self) -> list[float]:
        return [float(v) for v in self.ap.plant.vehicle_position()]

    @property
    def yaw(self) -> float:
        w, x, y, z = self.ap.plant.quaternion()
        return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def position_target(mask: int, *, frame: int = mav.MAV_FRAME_LOCAL_NED,
                    pos: tuple[float, float, float] = (0.0, 0.0, 0.0),
                    vel: tuple[float, float, float] = (0.0, 0.0, 0.0),
                    acc: tuple[float, float, float] = (0.0, 0.0, 0.0), yaw: float = 0.0,
                    yaw_rate: float = 0.0) -> mav.MAVLink_message:
    return mav.MAVLink_set_position_target_local_ned_message(
        0, SYSID, 1, frame, mask, *pos, *vel, *acc, yaw, yaw_rate)


def attitude_target(mask: int, q: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0),
                    rates: tuple[float, float, float] = (0.0, 0.0, 0.0),
                    thrust: float = 0.5) -> mav.MAVLink_message:
    return mav.MAVLink_set_attitude_target_message(0, SYSID, 1, mask, q, *rates, thrust)


def yawed(v: Vehicle, yaw: float) -> None:
    """Put the hovering vehicle on heading ``yaw`` and re-enter Hold there."""
    x, y, z = v.ap.plant.load_position()
    v.ap.plant.reset_hover((float(x), float(y), float(z)), yaw)
    assert v.command(mav.MAV_CMD_DO_SET_MODE, 1, MAIN_AUTO, SUB_LOITER)[0] == \
        mav.MAV_RESULT_ACCEPTED


# ---------------------------------------------------------------- type_mask, frames, controller
def test_type_mask_ignores_each_component_on_its_own() -> None:
    v = Vehicle()
    x0, y0, z0 = v.position
    climb = position_target(IGN_Z | IGN_VX | IGN_VY | IGN_ACC | IGN_YAW_RATE,
                            pos=(x0, y0, 0.0), vel=(0.0, 0.0, -1.0))
    v.enter_offboard(climb)
    v.fly(2.0, climb)
    x, y, z = v.position
    assert v.velocity[2] == pytest.approx(-1.0, abs=0.1)  # climbs by vz, not to z = 0
    assert z < z0 - 1.3
    assert math.hypot(x - x0, y - y0) < 0.1  # x, y held by position


def test_yaw_and_yaw_rate_bits() -> None:
    turned = []
    for mask in (IGN_YAW, IGN_YAW | IGN_YAW_RATE):
        v = Vehicle()
        turn = position_target(IGN_VEL | IGN_ACC | mask, pos=tuple(v.position), yaw=1.0,
                               yaw_rate=0.5)
        v.enter_offboard(turn)
        yaw0 = v.yaw
        v.fly(2.0, turn)
        turned.append(v.yaw - yaw0)
    assert 0.4 < turned[0] < 1.0  # yaw ignored, the yaw rate is followed
    assert abs(turned[1]) < 0.01  # both ignored: the heading is held


def test_acceleration_drives_an_axis_without_position_or_velocity() -> None:
    v = Vehicle()
    x0, y0, z0 = v.position
    north = position_target(IGN_X | IGN_Y | IGN_VEL | IGN_AFZ | IGN_YAW_RATE,
                            pos=(0.0, 0.0, z0), acc=(1.0, 0.0, 0.0))
    v.enter_offboard(north)
    v.fly(2.0, north)
    vn, ve, vd = v.velocity
    assert vn == pytest.approx(2.0, abs=0.3)  # 1 m/s² for 2 s, the velocity loop not holding 0
    assert abs(ve) < 0.1 and abs(vd) < 0.1


def test_setpoint_leaving_an_axis_unset_or_unpaired_fails_safe() -> None:
    assert input_valid(Setpoint(position=(0.0, 0.0, math.nan), velocity=(math.nan, math.nan, 1.0)))
    assert input_valid(Setpoint(acceleration=(1.0, 0.0, 0.0)))
    assert not input_valid(Setpoint(position=(0.0, 0.0, math.nan)))  # z: nothing
    assert not input_valid(Setpoint(position=(0.0, math.nan, 0.0), velocity=(math.nan, 0.0, 0.0)))
    v = Vehicle()
    x0, y0, z0 = v.position
    no_z = position_target(IGN_Z | IGN_VEL | IGN_ACC | IGN_YAW_RATE, pos=(x0 + 5.0, y0, 0.0))
    v.enter_offboard(no_z)
    v.fly(1.5, no_z)
    assert max(abs(c) for c in v.velocity) < 0.1  # PX4's failsafe setpoint: stop
    assert v.position[2] == pytest.approx(z0, abs=0.1)


def test_body_ned_velocity_turns_with_the_heading() -> None:
    v = Vehicle()
    yawed(v, math.pi / 2)  # facing east
    forward = position_target(IGN_POS | IGN_ACC | IGN_YAW_RATE, frame=mav.MAV_FRAME_BODY_NED,
                              pos=(9.0, 9.0, 9.0), vel=(1.0, 0.0, 0.0), yaw=math.pi / 2)
    v.enter_offboard(forward)  # BODY_NED setpoints are an offboard stream
    v.fly(2.0, forward)
    vn, ve, vd = v.velocity
    assert ve == pytest.approx(1.0, abs=0.2)  # the load's swing shows as ±0.15 m/s
    assert abs(vn) < 0.05 and abs(vd) < 0.05
    assert v.ap.mode == OFFBOARD and not v.ap.failsafe
    assert v.ap.counters["act_ignored"] == 0


def test_body_ned_acceleration_turns_with_the_attitude() -> None:
    v = Vehicle()
    yawed(v, math.pi / 2)
    push = position_target(IGN_POS | IGN_VEL | IGN_YAW_RATE, frame=mav.MAV_FRAME_BODY_NED,
                           acc=(1.0, 0.0, 0.0), yaw=math.pi / 2)
    v.enter_offboard(push)
    v.fly(1.5, push)
    vn, ve, _ = v.velocity
    assert ve == pytest.approx(1.5, abs=0.3) and abs(vn) < 0.2


def test_unsupported_frame_and_force_are_dropped_with_a_statustext() -> None:
    v = Vehicle()
    offset = position_target(IGN_VEL | IGN_ACC, frame=mav.MAV_FRAME_LOCAL_OFFSET_NED)
    force = position_target(IGN_POS | IGN_VEL | FORCE, acc=(0.0, 0.0, 1.0))
    v.fly(1.2, offset)
    v.fly(0.1, force)
    assert v.texts("SET_POSITION_TARGET_LOCAL_NED frame 7 unsupported") == 300
    assert v.texts("SET_POSITION_TARGET_LOCAL_NED force not supported") == 25
    assert v.ap.counters["act_ignored"] == 325
    assert v.ap.last_setpoint_time is None  # no setpoint: no offboard stream
    assert v.command(mav.MAV_CMD_DO_SET_MODE, 1, MAIN_OFFBOARD)[0] == \
        mav.MAV_RESULT_TEMPORARILY_REJECTED


# ---------------------------------------------------------------- SET_ATTITUDE_TARGET
def test_attitude_target_flies_offboard_and_counts_for_the_loss_timer() -> None:
    v = Vehicle()
    roll = 0.1
    q = (math.cos(roll / 2), math.sin(roll / 2), 0.0, 0.0)
    hover = v.ap.params["MPC_THR_HOVER"].value
    tilt = attitude_target(mav.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE, q=q,
                           thrust=hover / math.cos(roll))
    v.enter_offboard(tilt)
    v.fly(1.0, tilt)
    w, x, _, _ = v.ap.plant.quaternion()
    assert 2 * math.atan2(x, w) == pytest.approx(roll, abs=0.02)
    assert v.velocity[1] > 0.4  # rolled right: accelerates east
    t_last = v.ap.last_setpoint_time
    v.fly(1.1)  # silence: the attitude stream is lost after COM_OF_LOSS_T
    assert v.ap.mode == LAND and v.texts("offboard signal lost") == 1
    assert v.ap.last_setpoint_time == t_last


def test_attitude_target_body_rates_and_what_is_no_setpoint() -> None:
    v = Vehicle()
    ign = mav.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
    hover = v.ap.params["MPC_THR_HOVER"].value
    v.send(attitude_target(ign | mav.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE))
    v.send(attitude_target(0, q=(0.0, 0.0, 0.0, 0.0)))
    assert v.ap.last_setpoint_time is None  # neither attitude nor roll and pitch rates
    spin = attitude_target(ign, rates=(0.0, 0.0, 0.5), thrust=hover)
    v.enter_offboard(spin)
    yaw0 = v.yaw
    v.fly(2.0, spin)
    assert 0.4 < v.yaw - yaw0 < 1.0


# ---------------------------------------------------------------- failsafe
def test_terminate_fires_once_and_keeps_offboard() -> None:
    v = Vehicle()
    assert v.set_param("COM_OBL_RC_ACT", 6, mav.MAV_PARAM_TYPE_INT32)
    hold = position_target(IGN_VEL | IGN_ACC, pos=tuple(v.position))
    v.enter_offboard(hold)
    v.fly(3.0)
    assert v.texts("offboard signal lost") == 1 and v.texts("Flight termination") == 1
    assert v.ap.mode == OFFBOARD and not v.ap.armed
    assert v.ap.system_status() == mav.MAV_STATE_FLIGHT_TERMINATION


def test_failsafe_clears_on_disarm() -> None:
    v = Vehicle(altitude=0.5)
    hold = position_target(IGN_VEL | IGN_ACC, pos=tuple(v.position))
    v.enter_offboard(hold)
    v.fly(1.1)
    assert v.ap.mode == LAND and v.ap.system_status() == mav.MAV_STATE_CRITICAL
    v.fly(8.0)  # lands, disarms after COM_DISARM_LAND
    assert not v.ap.armed and v.texts("Disarmed") == 1
    assert v.ap.system_status() == mav.MAV_STATE_STANDBY


def test_no_offboard_loss_while_disarmed() -> None:
    v = Vehicle(altitude=None)  # on the ground, disarmed
    v.enter_offboard(position_target(IGN_VEL | IGN_ACC, pos=tuple(v.position)))
    v.fly(2.0)
    assert v.texts("offboard signal lost") == 0
    assert v.ap.mode == OFFBOARD and not v.ap.failsafe
    assert v.ap.system_status() == mav.MAV_STATE_STANDBY


# ---------------------------------------------------------------- parameters
def test_param_set_with_another_type_is_dropped() -> None:
    v = Vehicle()
    assert v.set_param("COM_OF_LOSS_T", 2, mav.MAV_PARAM_TYPE_INT32) == []
    assert v.ap.params["COM_OF_LOSS_T"].value == 1.0
    assert v.set_param("COM_OBL_RC_ACT", 5.0, mav.MAV_PARAM_TYPE_REAL32) == []
    assert v.ap.params["COM_OBL_RC_ACT"].value == 4
    (echo,) = v.set_param("COM_OBL_RC_ACT", 5, mav.MAV_PARAM_TYPE_INT32)
    assert param_float_to_int(echo.param_value) == 5


# ---------------------------------------------------------------- commands
def test_message_requests_and_intervals_answer_as_px4() -> None:
    v = Vehicle()
    C = mav
    assert v.command(C.MAV_CMD_REQUEST_MESSAGE, 9999) == (C.MAV_RESULT_DENIED, [])
    assert v.command(C.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1000) == (C.MAV_RESULT_FAILED, [])
    hb_us = v.streams.interval_us("HEARTBEAT")
    assert v.command(C.MAV_CMD_SET_MESSAGE_INTERVAL, C.MAVLINK_MSG_ID_HEARTBEAT, 4000)[0] == \
        C.MAV_RESULT_FAILED
    att_us = v.streams.interval_us("ATTITUDE")
    assert v.command(C.MAV_CMD_SET_MESSAGE_INTERVAL, C.MAVLINK_MSG_ID_ATTITUDE, math.nan)[0] == \
        C.MAV_RESULT_DENIED
    assert (v.streams.interval_us("HEARTBEAT"), v.streams.interval_us("ATTITUDE")) == \
        (hb_us, att_us)
    result, (reply,) = v.command(C.MAV_CMD_GET_MESSAGE_INTERVAL, 9999)
    assert result == C.MAV_RESULT_ACCEPTED and (reply.message_id, reply.interval_us) == (9999, 0)


def test_protocol_version_is_answered_with_a_valid_frame() -> None:
    v = Vehicle()
    result, (reply,) = v.command(mav.MAV_CMD_REQUEST_PROTOCOL_VERSION, 1, target_system=0)
    assert result == mav.MAV_RESULT_ACCEPTED
    assert (reply.version, reply.min_version, reply.max_version) == (200, 100, 200)
    frame = reply.pack(mav.MAVLink(None, srcSystem=SYSID, srcComponent=1))
    assert frame[0] == mav.PROTOCOL_MARKER_V2
    assert int.from_bytes(frame[7:10], "little") == 300
    crc = x25crc(frame[1:-2])
    crc.accumulate(struct.pack("B", 217))
    assert struct.unpack("<H", frame[-2:])[0] == crc.crc
    payload = frame[10:10 + frame[1]].ljust(22, b"\0")  # MAVLink 2 drops trailing zeros
    assert struct.unpack("<HHH16B", payload) == (200, 100, 200, *[0] * 16)


def test_command_targets_as_px4_evaluate_target_ok() -> None:
    v = Vehicle(altitude=None)
    C = mav
    assert v.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 1, target_system=0) == \
        (C.MAV_RESULT_FAILED, [])
    assert v.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 1, target_component=50) == \
        (C.MAV_RESULT_FAILED, [])
    assert not v.ap.armed
    assert v.ap.counters["wrong_target"] == 2
    result, (version,) = v.command(C.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1, target_system=0,
                                   target_component=50)
    assert result == C.MAV_RESULT_ACCEPTED and version.get_type() == "AUTOPILOT_VERSION"
    assert version.capabilities & C.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    assert v.send(mav.MAVLink_command_long_message(
        SYSID + 1, 1, C.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)) == []
    assert v.ap.counters["wrong_target"] == 3


def test_arm_parameter_and_auto_sub_mode_as_px4_commander() -> None:
    v = Vehicle(altitude=None)
    C = mav
    assert v.command(C.MAV_CMD_COMPONENT_ARM_DISARM, math.nan)[0] == C.MAV_RESULT_DENIED
    assert v.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 2)[0] == C.MAV_RESULT_UNSUPPORTED
    assert v.texts("Unsupported ARM_DISARM param: 2.000") == 1
    assert not v.ap.armed
    mode = v.ap.mode
    assert v.command(C.MAV_CMD_DO_SET_MODE, 1, MAIN_AUTO, 0)[0] == C.MAV_RESULT_UNSUPPORTED
    assert v.command(C.MAV_CMD_DO_SET_MODE, 1, MAIN_AUTO, 1)[0] == \
        C.MAV_RESULT_TEMPORARILY_REJECTED
    assert v.texts("Unsupported auto mode") == 1
    assert v.ap.mode == mode
    assert v.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0] == C.MAV_RESULT_ACCEPTED


def _yaw(q) -> float:
    w, x, y, z = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


@pytest.mark.parametrize("packaged_gains", [True, False])
def test_heading_step_settles_without_large_overshoot(packaged_gains: bool) -> None:
    """A 0.5 rad heading step in OFFBOARD overshoots by under 8 % with the packaged airframe's
    yaw-rate gains; PX4's defaults on this airframe overshoot by over 40 % (docs/sim.md: 5 % and
    60 %)."""
    v = Vehicle()
    if not packaged_gains:
        for name, value in (("MC_YAWRATE_P", 0.2), ("MC_YAWRATE_I", 0.1)):
            v.set_param(name, value, mav.MAV_PARAM_TYPE_REAL32)
    p = [float(c) for c in v.ap.plant.vehicle_position()]
    hold_at = lambda yaw: mav.MAVLink_set_position_target_local_ned_message(  # noqa: E731
        0, SYSID, 1, mav.MAV_FRAME_LOCAL_NED, IGN_VEL | IGN_ACC | IGN_YAW_RATE, *p,
        0, 0, 0, 0, 0, 0, yaw, 0)
    v.enter_offboard(hold_at(0.0))
    step = hold_at(0.5)
    yaws = []
    for _ in range(round(4.0 / TICK)):
        v.send(step)
        v.ap.tick()
        yaws.append(_yaw(v.ap.plant.state.quaternion))
    overshoot = (max(yaws) - 0.5) / 0.5
    if packaged_gains:
        assert overshoot < 0.08 and abs(yaws[-1] - 0.5) < 0.01
    else:
        assert overshoot > 0.4


def test_airframe_px4_table_sets_parameter_defaults(tmp_path) -> None:
    """An airframe's [px4] table sets the autopilot's parameter defaults; a name the emulator
    does not know, a read-only one or a value out of range is refused naming it."""
    from airframe import AirframeError, airframe_from_dict

    ap = Autopilot(airframe_from_dict({"px4": {"MC_YAWRATE_P": 0.7, "COM_OBL_RC_ACT": 5}}))
    assert ap.params["MC_YAWRATE_P"].value == 0.7 and ap.params["COM_OBL_RC_ACT"].value == 5
    assert Autopilot(AF).params["MC_YAWRATE_P"].value == dict(AF.px4_params)["MC_YAWRATE_P"]
    for table, part in (({"NO_SUCH_PARAM": 1.0}, "px4.NO_SUCH_PARAM"),
                        ({"SLS_MASS_Q": 2.0}, "px4.SLS_MASS_Q"),
                        ({"COM_OBL_RC_ACT": 9}, "outside")):
        with pytest.raises(ValueError, match=part):
            Autopilot(airframe_from_dict({"px4": table}))
    for table, part in (({"mc_yawrate_p": 1.0}, "px4.mc_yawrate_p"),
                        ({"MC_YAWRATE_P": "fast"}, "px4.MC_YAWRATE_P"),
                        ({"MC_YAWRATE_P": math.inf}, "px4.MC_YAWRATE_P")):
        with pytest.raises(AirframeError, match=part):
            airframe_from_dict({"px4": table})


# ---------------------------------------------------------------- orbit, failures, calibration
def _orbit_centre(v: Vehicle, north: float) -> tuple[float, float, tuple[float, float]]:
    """The latitude and longitude ``north`` m north of the vehicle, and that point NED."""
    from sim_bridge.snapshot import EARTH_RADIUS_M, HOME_LAT_DEG, HOME_LON_DEG
    n, e = v.position[0] + north, v.position[1]
    lat = HOME_LAT_DEG + math.degrees(n / EARTH_RADIUS_M)
    lon = HOME_LON_DEG + math.degrees(e / (EARTH_RADIUS_M * math.cos(math.radians(HOME_LAT_DEG))))
    return lat, lon, (n, e)


@pytest.mark.parametrize("radius,yaw_behaviour", [(5.0, 0), (-5.0, 3), (5.0, 1)])
def test_orbit_circles_the_centre_at_the_radius_and_speed(radius: float,
                                                          yaw_behaviour: int) -> None:
    """DO_ORBIT: PX4's Orbit mode (POSCTL sub 1); the vehicle reaches the circle, goes round it
    at the commanded speed in the direction of the radius' sign, with the heading of param3."""
    from sim_bridge.autopilot.orbit import ORBIT
    v = Vehicle(altitude=3.0)
    v.fly(0.5)
    yaw0 = v.yaw
    lat, lon, (cn, ce) = _orbit_centre(v, 5.0)
    res, _ = v.command(mav.MAV_CMD_DO_ORBIT, radius, 2.0, yaw_behaviour, math.nan, lat, lon,
                       math.nan)
    assert res == mav.MAV_RESULT_ACCEPTED and v.ap.mode == ORBIT
    assert v.ap.custom_mode() == (3 << 16) | (1 << 24) and v.ap.base_mode() & 0x7F == 0x11
    v.fly(4.0)
    angles, radii, yaw_err = [], [], []
    for _ in range(40):
        v.fly(0.1)
        n, e, _ = v.position
        ang = math.atan2(e - ce, n - cn)
        angles.append(ang)
        radii.append(math.hypot(n - cn, e - ce))
        want = {0: ang + math.pi, 3: ang + math.copysign(math.pi / 2, radius),
                1: yaw0}[yaw_behaviour]
        yaw_err.append(abs(math.remainder(v.yaw - want, 2 * math.pi)))
    turned = sum(math.remainder(b - a, 2 * math.pi) for a, b in zip(angles, angles[1:]))
    speed = abs(turned) / 3.9 * 5.0
    assert all(abs(r - 5.0) < 0.5 for r in radii), radii
    assert math.copysign(1.0, turned) == math.copysign(1.0, radius)  # clockwise when > 0
    assert 1.6 < speed < 2.4, speed
    assert max(yaw_err) < math.radians(15), max(yaw_err)


def test_orbit_on_the_ground_is_accepted_and_idles() -> None:
    from sim_bridge.autopilot.orbit import ORBIT, sanitize
    v = Vehicle(altitude=None)
    res, _ = v.command(mav.MAV_CMD_DO_ORBIT, 5.0, 2.0, 0, math.nan, math.nan, math.nan, math.nan)
    assert res == mav.MAV_RESULT_ACCEPTED and v.ap.mode == ORBIT
    assert v.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0] == mav.MAV_RESULT_ACCEPTED
    v.fly(1.0)
    assert v.ap.landed and max(v.ap._motors) == 0.0
    assert sanitize(0.2, 5.0, 1000.0) == (1.0, math.sqrt(2.0))  # PX4's limits
    assert sanitize(50.0, -30.0, 20.0) == (20.0, -math.sqrt(40.0))


def test_failure_injection_gated_by_sys_failure_en_and_simulated() -> None:
    """INJECT_FAILURE: DENIED with SYS_FAILURE_EN 0; GPS off (no fix in GPS_RAW_INT), stuck,
    ok; a motor off in flight: that motor's command 0 and the vehicle falls; UNSUPPORTED for
    what is not simulated."""
    from sim_bridge.telemetry import gps_raw_int, sys_status
    C = mav
    v = Vehicle(altitude=3.0)
    v.set_param("SYS_FAILURE_EN", 0, C.MAV_PARAM_TYPE_INT32)
    assert v.command(C.MAV_CMD_INJECT_FAILURE, 4, 1, 0)[0] == C.MAV_RESULT_DENIED
    v.set_param("SYS_FAILURE_EN", 1, C.MAV_PARAM_TYPE_INT32)
    assert v.command(C.MAV_CMD_INJECT_FAILURE, 4, 1, 0)[0] == C.MAV_RESULT_ACCEPTED
    g = gps_raw_int(v.ap.snapshot())
    assert g.fix_type == 0 and g.lat == 0 and g.satellites_visible == 255
    assert not sys_status(v.ap.snapshot()).onboard_control_sensors_health & \
        C.MAV_SYS_STATUS_SENSOR_GPS
    assert v.command(C.MAV_CMD_INJECT_FAILURE, 4, 2, 0)[0] == C.MAV_RESULT_ACCEPTED
    stuck = gps_raw_int(v.ap.snapshot())
    v.ap.plant.reset_hover((10.0, 0.0, -3.0), 0.0)
    assert gps_raw_int(v.ap.snapshot()).lat == stuck.lat and stuck.fix_type == 3
    assert v.command(C.MAV_CMD_INJECT_FAILURE, 4, 0, 0)[0] == C.MAV_RESULT_ACCEPTED
    assert gps_raw_int(v.ap.snapshot()).lat != stuck.lat
    for unit, kind in ((5, 1), (0, 1), (4, 5), (100, 2), (104, 1)):
        assert v.command(C.MAV_CMD_INJECT_FAILURE, unit, kind, 0)[0] == C.MAV_RESULT_UNSUPPORTED
    z0 = v.position[2]
    assert v.command(C.MAV_CMD_INJECT_FAILURE, 101, 1, 1)[0] == C.MAV_RESULT_ACCEPTED
    v.fly(1.0)
    assert v.ap._motors[0] == 0.0 and max(v.ap._motors) > 0.2
    assert v.position[2] > z0 + 0.5  # a quadrotor does not hold its height on three motors


def test_battery_failure_drains_warns_and_refuses_arming() -> None:
    C = mav
    v = Vehicle(altitude=None)
    assert v.command(C.MAV_CMD_INJECT_FAILURE, 100, 1, 0)[0] == C.MAV_RESULT_ACCEPTED
    v.fly(3.0)
    assert 0.0 < v.ap.battery_fraction() < 0.5
    v.fly(3.0)
    assert v.ap.battery_fraction() == 0.0 and v.texts("Low battery") == 1
    assert v.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0] == C.MAV_RESULT_TEMPORARILY_REJECTED
    assert v.texts("Arming denied: Resolve system health failures firs") == 1
    assert v.command(C.MAV_CMD_INJECT_FAILURE, 100, 0, 0)[0] == C.MAV_RESULT_ACCEPTED
    assert v.ap.battery_fraction() == 1.0


def test_calibration_answers_and_texts_as_px4_sitl() -> None:
    from sim_bridge.autopilot.calibration import DURATION_S, calibration_texts
    C = mav
    v = Vehicle(altitude=None)
    assert v.command(C.MAV_CMD_PREFLIGHT_CALIBRATION, 1)[0] == C.MAV_RESULT_ACCEPTED
    assert v.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0] == C.MAV_RESULT_TEMPORARILY_REJECTED
    assert v.command(C.MAV_CMD_PREFLIGHT_CALIBRATION, 0, 0, 1)[0] == C.MAV_RESULT_DENIED
    v.fly(DURATION_S["gyro"] + 0.1)
    said = [text for _, text in v.ap.statustext if text.startswith("[cal]")]
    assert said == calibration_texts("gyro")
    assert said[0] == "[cal] calibration started: 2 gyro" and said[-1].endswith("done: gyro")
    assert v.texts("Arming denied: calibrating") == 1
    assert v.command(C.MAV_CMD_PREFLIGHT_CALIBRATION, 0, 0, 0, 0, 2)[0] == C.MAV_RESULT_ACCEPTED
    assert v.command(C.MAV_CMD_PREFLIGHT_CALIBRATION)[0] == C.MAV_RESULT_TEMPORARILY_REJECTED
    assert v.texts("[cal] calibration cancelled") == 1
    assert v.command(C.MAV_CMD_PREFLIGHT_CALIBRATION)[0] == C.MAV_RESULT_ACCEPTED
    assert v.command(C.MAV_CMD_PREFLIGHT_CALIBRATION, 0, 1)[0] == C.MAV_RESULT_UNSUPPORTED
    assert v.command(C.MAV_CMD_PREFLIGHT_CALIBRATION, 0, 0, 0, 0, 0, 0, 1)[0] == \
        C.MAV_RESULT_DENIED
    assert v.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0] == C.MAV_RESULT_ACCEPTED
    assert v.command(C.MAV_CMD_PREFLIGHT_CALIBRATION, 1)[0] == C.MAV_RESULT_TEMPORARILY_REJECTED


def test_preflight_auto_disarm_after_com_disarm_prflt() -> None:
    """Armed and not taken off: disarmed 1 s + COM_DISARM_PRFLT (10 s) after arming, with
    PX4's STATUSTEXT; never with a negative delay."""
    C = mav
    v = Vehicle(altitude=None)
    assert v.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0] == C.MAV_RESULT_ACCEPTED
    v.fly(10.9)
    assert v.ap.armed
    v.fly(0.2)
    assert not v.ap.armed and v.texts("Disarmed by auto preflight disarming") == 1
    v.set_param("COM_DISARM_PRFLT", -1.0, C.MAV_PARAM_TYPE_REAL32)
    assert v.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0] == C.MAV_RESULT_ACCEPTED
    v.fly(12.0)
    assert v.ap.armed


def test_log_protocol_serves_the_flight_logs_byte_for_byte(tmp_path) -> None:
    """LOG_REQUEST_LIST / LOG_REQUEST_DATA over the flight logs: ids newest first, sizes, the
    bytes as on disk (and pyulog reads the reassembled file); nothing past the end."""
    pyulog = pytest.importorskip("pyulog")
    from sim_bridge.flight_ulog import FlightUlog
    C = mav
    v = Vehicle(altitude=None)
    assert [m.num_logs for m in v.send(C.MAVLink_log_request_list_message(SYSID, 1, 0, 0xFFFF))
            ] == [0]
    log = FlightUlog(v.ap, tmp_path)
    for _ in range(2):
        assert v.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0] == C.MAV_RESULT_ACCEPTED
        for _ in range(250):
            v.ap.tick()
            log.update()
        assert v.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 0)[0] == C.MAV_RESULT_ACCEPTED
        log.update()
    log.close()
    entries = v.send(C.MAVLink_log_request_list_message(SYSID, 1, 0, 0xFFFF))
    assert [(e.id, e.num_logs, e.last_log_num) for e in entries] == [(0, 2, 2), (1, 2, 2)]
    newest = sorted(log.paths)[-1]
    assert entries[0].size == newest.stat().st_size
    data = v.send(C.MAVLink_log_request_data_message(SYSID, 1, 0, 0, 0xFFFFFFFF))
    assert all(m.count == 90 for m in data[:-1]) and 0 < data[-1].count <= 90
    got = b"".join(bytes(m.data[:m.count]) for m in data)
    assert got == newest.read_bytes()
    out = tmp_path / "down.ulg"
    out.write_bytes(got)
    assert "vehicle_local_position" in {d.name for d in pyulog.ULog(str(out)).data_list}
    assert v.send(C.MAVLink_log_request_data_message(SYSID, 1, 0, entries[0].size, 90)) == []
    assert v.send(C.MAVLink_log_request_data_message(SYSID, 1, 5, 0, 90)) == []
