"""The emulated PX4 autopilot: modes, arming, commands, offboard rules, failsafe, parameters.

:class:`Autopilot` is the vehicle's flight stack without any networking: :meth:`Autopilot.handle`
takes one received MAVLink message and returns the replies; :meth:`Autopilot.tick` advances the
simulation by one control period (flight controller or offboard motor command → motors →
physics) and runs the state machine; :meth:`Autopilot.snapshot` is what telemetry reports.

PX4 behaviour reproduced (see ``docs/sim.md``): custom modes packed as ``px4_custom_mode.h``,
COMMAND_ACK for every command, pre-arm checks with TEMPORARILY_REJECTED, OFFBOARD only after a
setpoint stream faster than 2 Hz for 1 s, offboard loss after ``COM_OF_LOSS_T`` → the
``COM_OBL_RC_ACT`` action, automatic take-off, hold, land (with land detection and disarm after
``COM_DISARM_LAND``), return, and the parameter protocol with PX4's byte-wise integer encoding.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from airframe import Airframe
from mavwire.px4 import (
    ALTCTL,
    HOLD,
    LAND,
    MAIN_ACRO,
    MAIN_ALTCTL,
    MAIN_AUTO,
    MAIN_MANUAL,
    MAIN_OFFBOARD,
    MAIN_POSCTL,
    MAIN_STABILIZED,
    MODE_NAMES,
    OFFBOARD,
    POSCTL,
    RTL,
    SUB_MISSION,
    TAKEOFF,
    pack_custom_mode,
)
from mixer.mixer import effectiveness_matrix
from mixer.mixer import inverse as mix_inverse
from sim_bridge.link import LinkCounters, mavlink
from sim_bridge.physics import SlungLoadPlant, clamp_motor_list
from sim_bridge.px4_control import (
    DEFAULT_GAINS,
    AttitudeSetpoint,
    CascadedController,
    Setpoint,
    VehicleState,
)
from sim_bridge.telemetry import (
    AUTOPILOT_COMPID,
    ENCODERS,
    HOME_ALT_M,
    PAYLOAD_COMPID,
    Snapshot,
    StreamTable,
    stream_for,
)

# AUTO sub modes PX4 1.14 flies that the emulator does not (0 selects Mission): mission, follow
# target, precision land, VTOL take-off
SUB_NOT_EMULATED = (0, SUB_MISSION, 8, 9, 10)
EMULATED_MODES = (HOLD, TAKEOFF, LAND, RTL, POSCTL, ALTCTL, OFFBOARD)
FORCE_MAGIC = 21196

OFFBOARD_MIN_RATE_HZ = 2.0
OFFBOARD_ENTRY_S = 1.0
LAND_DETECT_S = 0.3
TAKEOFF_REACHED_M = 0.15
RTL_REACHED_M = 0.5
BATTERY_ENDURANCE_S = 1200.0

# COM_OBL_RC_ACT values
OBL_ACTIONS = {0: POSCTL, 1: ALTCTL, 2: POSCTL, 3: RTL, 4: LAND, 5: HOLD}
OBL_TERMINATE, OBL_DISARM = 6, 7

# type_mask bits of SET_POSITION_TARGET_LOCAL_NED (bits 0..8: x y z vx vy vz afx afy afz)
_IGN_VEL, _IGN_ACC, _IGN_YAW, _IGN_YAW_RATE = 0x038, 0x1C0, 0x400, 0x800
_FORCE_SET = mavlink.POSITION_TARGET_TYPEMASK_FORCE_SET
_NAN3 = (math.nan, math.nan, math.nan)
# type_mask bits of SET_ATTITUDE_TARGET
_ATT_IGN_ROLL_RATE = mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
_ATT_IGN_PITCH_RATE = mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
_ATT_IGN_YAW_RATE = mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
_ATT_IGN_THROTTLE = mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
_ATT_IGN_ATTITUDE = mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
# commands PX4's evaluate_target_ok takes for any component and from target system 0 too
_BROADCAST_COMMANDS = (mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                       mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION)
MAVLINK_MSG_ID_PROTOCOL_VERSION = 300
# legacy requests PX4 answers as MAV_CMD_REQUEST_MESSAGE of this message
_REQUEST_COMMANDS = {
    mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
    mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION: MAVLINK_MSG_ID_PROTOCOL_VERSION,
    mavlink.MAV_CMD_GET_HOME_POSITION: mavlink.MAVLINK_MSG_ID_HOME_POSITION,
}

_R = mavlink.MAV_PARAM_TYPE_REAL32
_I = mavlink.MAV_PARAM_TYPE_INT32
ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
DENIED = mavlink.MAV_RESULT_DENIED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
FAILED = mavlink.MAV_RESULT_FAILED


def int_to_param_float(v: int) -> float:
    """PX4's byte-wise encoding of an INT32 parameter in PARAM_VALUE's float field."""
    return struct.unpack("<f", struct.pack("<i", int(v)))[0]


def param_float_to_int(f: float) -> int:
    """Inverse of :func:`int_to_param_float`."""
    return struct.unpack("<i", struct.pack("<f", f))[0]


class ProtocolVersionMessage(mavlink.MAVLink_message):
    """PROTOCOL_VERSION (300), which pymavlink's common dialect lacks: sent only, as PX4's
    ``send_protocol_version`` fills it (version 200 on a MAVLink 2 link, 100..200, no hashes)."""

    id = MAVLINK_MSG_ID_PROTOCOL_VERSION
    msgname = "PROTOCOL_VERSION"
    fieldnames = ["version", "min_version", "max_version", "spec_version_hash",
                  "library_version_hash"]
    crc_extra = 217
    unpacker = struct.Struct("<HHH8B8B")

    def __init__(self, version: int = 200, min_version: int = 100,
                 max_version: int = 200) -> None:
        super().__init__(self.id, self.msgname)
        self._fieldnames = self.fieldnames
        self.version, self.min_version, self.max_version = version, min_version, max_version
        self.spec_version_hash = self.library_version_hash = bytes(8)

    def pack(self, mav: mavlink.MAVLink, force_mavlink1: bool = False) -> bytes:
        """The MAVLink 2 frame."""
        payload = self.unpacker.pack(self.version, self.min_version, self.max_version,
                                     *self.spec_version_hash, *self.library_version_hash)
        return self._pack(mav, self.crc_extra, payload, force_mavlink1=force_mavlink1)


@dataclass
class Param:
    """One parameter: value, MAVLink type, whether PARAM_SET may change it, allowed range."""

    value: float
    ptype: int = _R
    writable: bool = True
    lo: float = -math.inf
    hi: float = math.inf


@dataclass
class StartOptions:
    """Where and how the vehicle starts."""

    start: str = "landed"  # "landed" or "airborne"
    load_altitude: float = 1.5  # airborne start: load height above ground, m
    position: tuple[float, float] = (0.0, 0.0)  # vehicle (and home) north, east of the origin, m
    yaw: float = 0.0  # heading, rad (0 north, positive east)
    wind: tuple[float, float, float] = (0.0, 0.0, 0.0)  # steady force on the vehicle, N, NED
    gust: float = 0.0  # gust force std dev, N (first-order Gauss-Markov)
    gust_time: float = 2.0  # gust correlation time, s
    seed: int = 0


Reply = tuple[mavlink.MAVLink_message, int]  # (message, source component)


class Autopilot:
    """The emulated autopilot of one simulated vehicle (see the module docstring)."""

    def __init__(self, airframe: Airframe, *, sysid: int = 1, tick: float = 1 / 250,
                 physics_rate_hz: float = 1000.0, options: StartOptions | None = None) -> None:
        self.airframe = airframe
        self.sysid = sysid
        self.tick_s = tick
        self.opts = options or StartOptions()
        self.plant = SlungLoadPlant(airframe, physics_rate_hz=physics_rate_hz,
                                    tick=tick)
        self.link_counters: list[LinkCounters] = []
        self.statustext: list[tuple[int, str]] = []  # pending (severity, text), for all links
        self._rng = np.random.default_rng(self.opts.seed)
        self._gust = np.zeros(3)
        body, rotors = airframe.body, airframe.rotors
        B = effectiveness_matrix(rotors)
        thrust_max = float(B[0].sum())
        hover = (body.m_q + body.m_p) * body.g / thrust_max
        self.counters = {"wrong_target": 0, "act_clamped": 0, "act_ignored": 0}
        self.params = self._make_params(hover)
        gains = {k: self.params[k].value for k in DEFAULT_GAINS}
        self._gains = gains
        self.ctrl = CascadedController(gains, hover_thrust=hover, thrust_max_n=thrust_max,
                                       torque_max_nm=np.clip(B[1:], 0, None).sum(axis=1),
                                       gravity=body.g)
        self.armed = False
        self.mode = HOLD
        self.failsafe = False
        self.terminated = False  # flight termination latched until the next arming
        self._armed_time = 0.0
        self._land_timer = 0.0
        self._landed_since: float | None = None
        self._hold_sp = Setpoint()
        self._takeoff_z = 0.0
        self._sp_last_t: float | None = None
        self._sp_stream_start = 0.0
        self._offboard_sp: Setpoint | AttitudeSetpoint | None = None
        self._offboard_motors: list[float] | None = None
        self._motors: Sequence[float] = np.zeros(4)
        # the plant's raw state before and after the last tick (the controller's acceleration
        # measurement reads its velocities and body rates)
        self._kinematics = ([0.0] * 19, [0.0] * 19)
        self._status: tuple[tuple[object, ...], tuple[int, int, int, int]] = ((), (0, 0, 0, 0))
        self._start()

    # ------------------------------------------------------------------ set-up
    def _start(self) -> None:
        """Place the vehicle as the start options say; home is where it starts, on the ground."""
        o = self.opts
        north, east = (float(v) for v in o.position)
        if not all(math.isfinite(v) for v in (north, east, o.yaw)):
            raise ValueError(f"start position and heading must be finite, got {o.position}, "
                             f"{o.yaw}")
        if o.start == "airborne":
            alt = o.load_altitude
            if not alt > 0:
                raise ValueError(f"--altitude must be > 0 m, got {alt}")
            self.plant.reset_hover((north, east, -alt), o.yaw)
            self.armed = True
            self._motors = self.plant.state.motors.copy()
            self._enter(HOLD)
        else:
            self.plant.reset_landed((north, east), o.yaw)
        self.home = np.array([north, east, float(self.plant.vehicle_position()[2])])
        if self.plant.ground_z is not None:
            self.home[2] = self.plant.ground_z - self.plant.leg_height

    def _make_params(self, hover: float) -> dict[str, Param]:
        b, r = self.airframe.body, self.airframe.rotors
        p: dict[str, Param] = {k: Param(v, lo=0.0) for k, v in DEFAULT_GAINS.items()}
        p.update({
            "MPC_THR_HOVER": Param(hover, lo=0.05, hi=0.95),
            "MPC_TKO_SPEED": Param(1.5, lo=0.1, hi=5.0),
            "MPC_LAND_SPEED": Param(0.7, lo=0.1, hi=3.0),
            "MIS_TAKEOFF_ALT": Param(2.5, lo=0.0, hi=100.0),
            "COM_OF_LOSS_T": Param(1.0, lo=0.0, hi=60.0),
            "COM_OBL_RC_ACT": Param(4, _I, lo=0, hi=7),
            "COM_DISARM_LAND": Param(2.0, lo=-1.0, hi=20.0),
            "MAV_SYS_ID": Param(self.sysid, _I, writable=False),
            "SLS_MASS_Q": Param(b.m_q, writable=False),
            "SLS_MASS_P": Param(b.m_p, writable=False),
            "SLS_CABLE_L": Param(b.L, writable=False),
            "SLS_J1": Param(b.J[0], writable=False),
            "SLS_J2": Param(b.J[1], writable=False),
            "SLS_J3": Param(b.J[2], writable=False),
            "SLS_GRAVITY": Param(b.g, writable=False),
            "SLS_ARM_L": Param(r.arm_length, writable=False),
            "SLS_ARM_ANG": Param(r.arm_angle_deg, writable=False),
            "SLS_K_U": Param(r.k_u, writable=False),
            "SLS_K_TAU": Param(r.k_tau, writable=False),
            "SLS_PWM_MIN": Param(r.pwm_min, writable=False),
            "SLS_PWM_MAX": Param(r.pwm_max, writable=False),
            "SLS_MOT_TC": Param(r.time_constant, writable=False),
            "SLS_TICK_US": Param(int(round(self.tick_s * 1e6)), _I, writable=False),
        })
        for name in self._counter_values():
            p[name] = Param(0, _I, writable=False)
        for name, value in self.airframe.px4_params:  # the airframe's own defaults, as in PX4
            param = p.get(name)
            if param is None or not param.writable:
                raise ValueError(f"{self.airframe.source}: px4.{name}: not a settable parameter "
                                 "of the emulated autopilot (PARAM_REQUEST_LIST lists them)")
            if not param.lo <= value <= param.hi:
                raise ValueError(f"{self.airframe.source}: px4.{name}: {value:g} is outside "
                                 f"[{param.lo:g}, {param.hi:g}]")
            param.value = int(value) if param.ptype == _I else value
        return p

    def _counter_values(self) -> dict[str, int]:
        lc, c = self.link_counters, self.counters
        return {
            "SLS_RX_BAD_CRC": sum(x.bad_crc for x in lc),
            "SLS_RX_BAD_DATA": sum(x.bad_data for x in lc),
            "SLS_RX_UNKNOWN": sum(x.unknown_id for x in lc),
            "SLS_RX_BAD_SIG": sum(x.bad_signature for x in lc),
            "SLS_RX_WRONG_TGT": c.get("wrong_target", 0),
            "SLS_ACT_CLAMPED": c.get("act_clamped", 0),
            "SLS_ACT_IGNORED": c.get("act_ignored", 0),
        }

    # ------------------------------------------------------------------ status
    @property
    def t(self) -> float:
        """Simulated time since boot (s)."""
        return self.plant.t

    @property
    def landed(self) -> bool:
        """The vehicle stands on the ground."""
        return self.plant.vehicle_landed

    def custom_mode(self) -> int:
        """HEARTBEAT ``custom_mode``."""
        return pack_custom_mode(*self.mode)

    def base_mode(self) -> int:
        """HEARTBEAT ``base_mode`` as PX4 sets it (``get_mavlink_navigation_mode``): AUTO,
        STABILIZE and GUIDED in the AUTO modes and OFFBOARD; MANUAL_INPUT and STABILIZE in
        Altitude, and GUIDED too in Position."""
        C = mavlink
        auto = (C.MAV_MODE_FLAG_AUTO_ENABLED | C.MAV_MODE_FLAG_STABILIZE_ENABLED
                | C.MAV_MODE_FLAG_GUIDED_ENABLED)
        manual = C.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | C.MAV_MODE_FLAG_STABILIZE_ENABLED
        flags = {MAIN_AUTO: auto, MAIN_OFFBOARD: auto, MAIN_ALTCTL: manual,
                 MAIN_POSCTL: manual | C.MAV_MODE_FLAG_GUIDED_ENABLED}
        m = C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | flags[self.mode[0]]
        if self.armed:
            m |= C.MAV_MODE_FLAG_SAFETY_ARMED
        return m

    def system_status(self) -> int:
        """HEARTBEAT ``system_status`` as PX4's: FLIGHT_TERMINATION after a termination,
        CRITICAL while armed in a failsafe, ACTIVE armed, STANDBY disarmed."""
        if self.terminated:
            return mavlink.MAV_STATE_FLIGHT_TERMINATION
        if not self.armed:
            return mavlink.MAV_STATE_STANDBY
        return mavlink.MAV_STATE_CRITICAL if self.failsafe else mavlink.MAV_STATE_ACTIVE

    def landed_state(self) -> int:
        """EXTENDED_SYS_STATE ``landed_state``."""
        if self.landed and not (self.armed and self.mode == TAKEOFF):
            return mavlink.MAV_LANDED_STATE_ON_GROUND
        if self.mode == TAKEOFF:
            return mavlink.MAV_LANDED_STATE_TAKEOFF
        if self.mode == LAND:
            return mavlink.MAV_LANDED_STATE_LANDING
        return mavlink.MAV_LANDED_STATE_IN_AIR

    def _status_fields(self) -> tuple[int, int, int, int]:
        """HEARTBEAT base mode, custom mode, system status and the landed state, recomputed
        only when what they depend on changed."""
        key = (self.armed, self.mode, self.failsafe, self.terminated, self.plant.vehicle_landed)
        cached_key, fields = self._status
        if key != cached_key:
            fields = (self.base_mode(), self.custom_mode(), self.system_status(),
                      self.landed_state())
            self._status = (key, fields)
        return fields

    def snapshot(self) -> Snapshot:
        """The vehicle as telemetry reports it now."""
        plant = self.plant
        s = plant.raw_state()
        base, custom, status, landed = self._status_fields()
        return Snapshot(
            plant.t, s[0:3], s[3:6], s[6:10], s[10:13], _SpecificForce(plant), s[13:16],
            s[16:19], self.armed, base, custom, status, landed,
            max(0.0, 1.0 - self._armed_time / BATTERY_ENDURANCE_S), self.home, self.opts.yaw,
            self.prearm_failure)

    def say(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        """Queue a STATUSTEXT for every link."""
        self.statustext.append((severity, text[:50]))

    # ------------------------------------------------------------------ offboard stream
    def offboard_available(self) -> bool:
        """The setpoint stream has run faster than 2 Hz for at least 1 s (simulated time)."""
        if self._sp_last_t is None:
            return False
        fresh = self.t - self._sp_last_t <= 1.0 / OFFBOARD_MIN_RATE_HZ
        return fresh and self.t - self._sp_stream_start >= OFFBOARD_ENTRY_S - 1e-9

    def _setpoint_received(self) -> None:
        t = self.t
        if self._sp_last_t is None or t - self._sp_last_t > 1.0 / OFFBOARD_MIN_RATE_HZ:
            self._sp_stream_start = t
        self._sp_last_t = t

    @property
    def last_setpoint_time(self) -> float | None:
        """Simulated time of the last offboard setpoint (s), or None."""
        return self._sp_last_t

    # ------------------------------------------------------------------ modes and arming
    def _enter(self, mode: tuple[int, int]) -> None:
        if mode == self.mode and mode != HOLD:
            return
        pos = self.plant.vehicle_position()
        if mode in (HOLD, POSCTL, ALTCTL):
            self._hold_sp = Setpoint(position=tuple(pos), yaw=self._yaw())
        if mode == LAND:
            self._landed_since = None
        self.mode = mode
        if mode != OFFBOARD:
            self._offboard_sp = None
            self._offboard_motors = None

    def _yaw(self) -> float:
        w, x, y, z = self.plant.quaternion()
        return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))

    def prearm_failure(self, mode: tuple[int, int] | None = None) -> str | None:
        """Why arming is refused now, or None (PX4's pre-arm checks as far as they apply here)."""
        mode = self.mode if mode is None else mode
        if mode in (POSCTL, ALTCTL):
            return "Arming denied: no manual control input"
        if mode in (LAND, RTL):
            return f"Arming denied: not in {MODE_NAMES[mode]} mode"
        if mode == OFFBOARD and not self.offboard_available():
            return "Arming denied: offboard signal lost"
        if not self.landed and self.opts.start != "airborne":
            return "Arming denied: vehicle not landed"
        R33 = 1.0 - 2.0 * float(np.sum(self.plant.quaternion()[1:3] ** 2))
        if math.cos(math.radians(60.0)) > R33:
            return "Arming denied: vehicle attitude"
        if self._armed_time >= BATTERY_ENDURANCE_S:
            return "Arming denied: battery empty"
        return None

    def arm(self, force: bool = False) -> int:
        """Arm (MAV_CMD_COMPONENT_ARM_DISARM param1 = 1); the MAV_RESULT."""
        if self.armed:
            return ACCEPTED
        why = None if force else self.prearm_failure()
        if why is not None:
            self.say(why, mavlink.MAV_SEVERITY_CRITICAL)
            return REJECTED
        self.armed = True
        self.failsafe = self.terminated = False
        self.ctrl.reset()
        if self.mode in (HOLD, POSCTL):
            self._enter(HOLD)
        self.say("Armed")
        return ACCEPTED

    def disarm(self, force: bool = False, reason: str = "") -> int:
        """Disarm (refused in the air unless forced) and clear the failsafe, as PX4 does on
        disarming; the MAV_RESULT."""
        if not self.armed:
            return ACCEPTED
        if not force and not self.landed:
            self.say("Disarming denied: not landed", mavlink.MAV_SEVERITY_CRITICAL)
            return REJECTED
        self.armed = False
        self.failsafe = False
        self._motors = np.zeros(4)
        self.ctrl.reset()
        self.say("Disarmed" + (f" ({reason})" if reason else ""))
        return ACCEPTED

    def set_mode(self, main: int, sub: int) -> int:
        """DO_SET_MODE with a PX4 custom mode (AUTO sub mode 0 is Mission, as in PX4's
        commander); the MAV_RESULT."""
        if (main in (MAIN_MANUAL, MAIN_ACRO, MAIN_STABILIZED)
                or (main == MAIN_AUTO and sub in SUB_NOT_EMULATED)):
            self.say("Mode not supported by the emulator", mavlink.MAV_SEVERITY_WARNING)
            return UNSUPPORTED
        if main == MAIN_AUTO:
            target = (MAIN_AUTO, sub)
        elif main in (MAIN_POSCTL, MAIN_ALTCTL, MAIN_OFFBOARD):
            target = (main, 0)
        else:
            return DENIED
        if target not in EMULATED_MODES:
            self.say("Unsupported auto mode", mavlink.MAV_SEVERITY_CRITICAL)
            return REJECTED
        if target == OFFBOARD and not self.offboard_available():
            self.say("Switching to Offboard is currently not possible",
                     mavlink.MAV_SEVERITY_CRITICAL)
            return REJECTED
        if target == TAKEOFF:
            return self.takeoff(math.nan)
        self._enter(target)
        self.failsafe = False
        return ACCEPTED

    def takeoff(self, altitude_amsl: float) -> int:
        """MAV_CMD_NAV_TAKEOFF: climb to ``altitude_amsl`` (NaN: MIS_TAKEOFF_ALT above home)."""
        if not self.armed:
            self.say("Takeoff denied: disarmed", mavlink.MAV_SEVERITY_CRITICAL)
            return REJECTED
        if math.isfinite(altitude_amsl):
            rel = altitude_amsl - (HOME_ALT_M - float(self.home[2]))
        else:
            rel = self.params["MIS_TAKEOFF_ALT"].value
        if rel <= 0.0:
            return DENIED
        pos = self.plant.vehicle_position()
        self._takeoff_z = float(self.home[2]) - rel
        self._hold_sp = Setpoint(position=(float(pos[0]), float(pos[1]), self._takeoff_z),
                                 yaw=self._yaw())
        self.mode = TAKEOFF
        self.failsafe = False
        return ACCEPTED

    # ------------------------------------------------------------------ messages
    def handle(self, msg: mavlink.MAVLink_message, streams: StreamTable) -> list[Reply]:
        """Act on one received message; the replies for the link it came on."""
        kind = msg.get_type()
        tgt = getattr(msg, "target_system", None)
        if tgt is not None and tgt not in (0, self.sysid):
            self.counters["wrong_target"] += 1
            return []
        handler = self._HANDLERS.get(kind)
        return handler(self, msg, streams) if handler else []

    def is_tick_message(self, msg: mavlink.MAVLink_message) -> bool:
        """Lockstep: this message advances simulated time by one tick (see docs/sim.md)."""
        kind = msg.get_type()
        if getattr(msg, "target_system", self.sysid) not in (0, self.sysid):
            return False
        if kind == "SET_ACTUATOR_CONTROL_TARGET":
            return msg.group_mlx == 0
        return kind == "SET_POSITION_TARGET_LOCAL_NED"

    def _on_command(self, msg: mavlink.MAVLink_message, streams: StreamTable) -> list[Reply]:
        """COMMAND_LONG / COMMAND_INT for the autopilot or the payload tracker: executed and
        acknowledged. Any other target is answered FAILED and counted, as PX4 1.14 does for a
        target it has not seen."""
        comp = msg.target_component
        if comp == PAYLOAD_COMPID and msg.target_system == self.sysid:
            src = PAYLOAD_COMPID
        elif self._command_for_autopilot(msg.command, msg.target_system, comp):
            src = AUTOPILOT_COMPID
        else:
            self.counters["wrong_target"] += 1
            return [(_command_ack(msg, FAILED), AUTOPILOT_COMPID)]
        params = _command_params(msg)
        extra: list[Reply] = []
        try:
            if src == PAYLOAD_COMPID:
                result = self._payload_command(msg.command, params, streams, extra)
            else:
                result = self._command(msg.command, params, streams, extra)
        except (ValueError, OverflowError):  # NaN or inf where an integer is meant
            result, extra = DENIED, []
        return [(_command_ack(msg, result), src), *extra]

    def _command_for_autopilot(self, cmd: int, target_system: int, target_component: int) -> bool:
        """PX4's ``evaluate_target_ok``: this system id and component 0 or 1; the capability
        and protocol-version requests from any component and to target system 0 too."""
        if cmd in _BROADCAST_COMMANDS:
            return target_system in (0, self.sysid)
        return target_system == self.sysid and target_component in (0, AUTOPILOT_COMPID)

    def _interval_command(self, cmd: int, p: list[float], compid: int, streams: StreamTable,
                          extra: list[Reply]) -> int:
        """SET/GET_MESSAGE_INTERVAL as PX4's: GET answers interval 0 for a message it does not
        stream; SET is FAILED for an unknown message or the autopilot's HEARTBEAT; a NaN
        interval is DENIED and changes nothing."""
        msg_id = int(p[0])
        name = stream_for(msg_id, compid)
        if cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            if name is None or name == "HEARTBEAT":
                return FAILED
            if math.isnan(p[1]):
                return DENIED
            streams.set_interval(name, p[1], self.t)
        interval = 0 if name is None else streams.interval_us(name)
        extra.append((mavlink.MAVLink_message_interval_message(msg_id, interval), compid))
        return ACCEPTED

    def _payload_command(self, cmd: int, p: list[float], streams: StreamTable,
                         extra: list[Reply]) -> int:
        if cmd in (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL):
            return self._interval_command(cmd, p, PAYLOAD_COMPID, streams, extra)
        if cmd == mavlink.MAV_CMD_REQUEST_MESSAGE and int(p[0]) == mavlink.MAVLINK_MSG_ID_ODOMETRY:
            _, comp, enc = ENCODERS["PAYLOAD_ODOMETRY"]
            extra.append((enc(self.snapshot()), comp))
            return ACCEPTED
        return UNSUPPORTED

    def _command(self, cmd: int, p: list[float], streams: StreamTable,
                 extra: list[Reply]) -> int:
        C = mavlink
        if cmd == C.MAV_CMD_COMPONENT_ARM_DISARM:
            return self._arm_command(p)
        if cmd == C.MAV_CMD_DO_SET_MODE:
            if not int(p[0]) & C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return DENIED
            return self.set_mode(int(p[1]), int(p[2]))
        if cmd == C.MAV_CMD_NAV_TAKEOFF:
            return self.takeoff(p[6])
        if cmd == C.MAV_CMD_NAV_LAND:
            self._enter(LAND)
            return ACCEPTED
        if cmd == C.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self._enter(RTL)
            return ACCEPTED
        if cmd == C.MAV_CMD_NAV_LOITER_UNLIM:
            self._enter(HOLD)
            return ACCEPTED
        if cmd == C.MAV_CMD_DO_FLIGHTTERMINATION:
            if p[0] > 0.5:
                self._terminate()
            return ACCEPTED
        if cmd in (C.MAV_CMD_SET_MESSAGE_INTERVAL, C.MAV_CMD_GET_MESSAGE_INTERVAL):
            return self._interval_command(cmd, p, AUTOPILOT_COMPID, streams, extra)
        requested = _REQUEST_COMMANDS.get(cmd)
        if requested is not None:
            return self._request_message(requested, extra)
        if cmd == C.MAV_CMD_REQUEST_MESSAGE:
            return self._request_message(int(p[0]), extra)
        return UNSUPPORTED

    def _arm_command(self, p: list[float]) -> int:
        """COMPONENT_ARM_DISARM as PX4's commander: param1 rounding to 1 arms, to 0 disarms,
        anything else is UNSUPPORTED (NaN: DENIED); param2 21196 forces."""
        action = _lround(p[0])
        if action not in (0, 1):
            self.say(f"Unsupported ARM_DISARM param: {p[0]:.3f}", mavlink.MAV_SEVERITY_CRITICAL)
            return UNSUPPORTED
        force = p[1] == FORCE_MAGIC
        return self.arm(force) if action == 1 else self.disarm(force)

    def _request_message(self, msg_id: int, extra: list[Reply]) -> int:
        """MAV_CMD_REQUEST_MESSAGE as PX4's: the message once, ACCEPTED; DENIED for a message
        it cannot send."""
        if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            extra.append((self.autopilot_version(), AUTOPILOT_COMPID))
        elif msg_id == MAVLINK_MSG_ID_PROTOCOL_VERSION:
            extra.append((ProtocolVersionMessage(), AUTOPILOT_COMPID))
        else:
            name = stream_for(msg_id, AUTOPILOT_COMPID)
            if name is None:
                return DENIED
            _, comp, enc = ENCODERS[name]
            extra.append((enc(self.snapshot()), comp))
        return ACCEPTED

    def autopilot_version(self) -> mavlink.MAVLink_message:
        """AUTOPILOT_VERSION: MAVLink 2, COMMAND_INT, local-NED and attitude offboard, flight
        termination, byte-wise params."""
        C = mavlink
        caps = (C.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | C.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | C.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | C.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | C.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION
                | C.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE)
        version = (1 << 24) | (14 << 16) | (0 << 8) | 0xFF  # reports PX4 v1.14.0 behaviour
        return C.MAVLink_autopilot_version_message(
            caps, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 1000 + self.sysid)

    def _on_param_request_list(self, msg, streams) -> list[Reply]:
        names = list(self.params)
        return [(self._param_value(n, i, len(names)), AUTOPILOT_COMPID)
                for i, n in enumerate(names)]

    def _on_param_request_read(self, msg, streams) -> list[Reply]:
        names = list(self.params)
        if msg.param_index >= 0:
            if msg.param_index >= len(names):
                return []
            name = names[msg.param_index]
        else:
            name = _param_name(msg.param_id)
            if name not in self.params:
                return []
        return [(self._param_value(name, names.index(name), len(names)), AUTOPILOT_COMPID)]

    def _on_param_set(self, msg, streams) -> list[Reply]:
        """PARAM_SET as PX4's: unknown names and a ``param_type`` other than the parameter's
        are dropped unanswered; otherwise the (possibly unchanged) value is echoed."""
        name = _param_name(msg.param_id)
        par = self.params.get(name)
        if par is None or msg.param_type != par.ptype:
            return []
        if par.ptype == _I:
            new = float(param_float_to_int(msg.param_value))
        else:
            new = float(msg.param_value)
        if not par.writable:
            self.say(f"{name} is read-only", mavlink.MAV_SEVERITY_WARNING)
        elif not (math.isfinite(new) and par.lo <= new <= par.hi):
            self.say(f"{name}: {new} out of range", mavlink.MAV_SEVERITY_WARNING)
        else:
            par.value = new
            if name in self._gains:
                self._gains[name] = new
            if name == "MPC_THR_HOVER":
                self.ctrl.hover_thrust = new
        names = list(self.params)
        return [(self._param_value(name, names.index(name), len(names)), AUTOPILOT_COMPID)]

    def _param_value(self, name: str, index: int, count: int) -> mavlink.MAVLink_message:
        par = self.params[name]
        value = par.value
        live = self._counter_values()
        if name in live:
            value = live[name]
        wire = int_to_param_float(int(value)) if par.ptype == _I else float(value)
        return mavlink.MAVLink_param_value_message(name.encode(), wire, par.ptype, count, index)

    def _on_position_target(self, msg, streams) -> list[Reply]:
        """SET_POSITION_TARGET_LOCAL_NED: an offboard setpoint unless every component is
        ignored; dropped and counted in an unsupported frame or with FORCE."""
        sp = self._position_setpoint(msg)
        if sp is None:
            self.counters["act_ignored"] += 1
            return []
        if not any(math.isfinite(x) for v in (sp.position, sp.velocity, sp.acceleration)
                   for x in v):
            return []
        self._setpoint_received()
        self._offboard_sp = sp
        self._offboard_motors = None
        return []

    def _position_setpoint(self, msg: mavlink.MAVLink_message) -> Setpoint | None:
        """The setpoint as PX4 1.14's receiver makes it: in LOCAL_NED each component whose
        type_mask bit is set is NaN; in BODY_NED the position is ignored, the velocity (rotated
        by the heading) and the acceleration (rotated by the attitude) are taken only when none
        of their bits is set; any other frame, or FORCE, gives None and a STATUSTEXT."""
        m, frame = msg.type_mask, msg.coordinate_frame
        vel, acc = (msg.vx, msg.vy, msg.vz), (msg.afx, msg.afy, msg.afz)
        if frame == mavlink.MAV_FRAME_LOCAL_NED:
            pos, vel, acc = (_masked(m, i, v) for i, v in ((0, (msg.x, msg.y, msg.z)), (3, vel),
                                                           (6, acc)))
        elif frame == mavlink.MAV_FRAME_BODY_NED:
            pos = _NAN3
            vel = _NAN3 if m & _IGN_VEL else _yaw_to_ned(self._yaw(), vel)
            acc = _NAN3 if m & _IGN_ACC else _body_to_ned(self.plant.quaternion(), acc)
        else:
            self.say(f"SET_POSITION_TARGET_LOCAL_NED frame {frame} unsupported",
                     mavlink.MAV_SEVERITY_CRITICAL)
            return None
        if m & _FORCE_SET and any(math.isfinite(a) for a in acc):
            self.say("SET_POSITION_TARGET_LOCAL_NED force not supported",
                     mavlink.MAV_SEVERITY_CRITICAL)
            return None
        return Setpoint(position=pos, velocity=vel, acceleration=acc,
                        yaw=math.nan if m & _IGN_YAW else float(msg.yaw),
                        yaw_rate=math.nan if m & _IGN_YAW_RATE else float(msg.yaw_rate))

    def _on_attitude_target(self, msg, streams) -> list[Reply]:
        """SET_ATTITUDE_TARGET: an offboard setpoint when it sets an attitude or body rates."""
        sp = _attitude_setpoint(msg)
        if sp is None:
            return []
        self._setpoint_received()
        self._offboard_sp = sp
        self._offboard_motors = None
        return []

    def _on_actuator_target(self, msg, streams) -> list[Reply]:
        if msg.group_mlx != 0:
            return []
        W, changed = clamp_motor_list(msg.controls[:4])
        if changed:
            if self.counters["act_clamped"] == 0:
                self.say("Motor command out of [0, 1] or NaN: clamped",
                         mavlink.MAV_SEVERITY_WARNING)
            self.counters["act_clamped"] += changed
        self._setpoint_received()
        self._offboard_motors = W
        self._offboard_sp = None
        return []

    def _on_timesync(self, msg, streams) -> list[Reply]:
        if msg.tc1 != 0:
            return []
        reply = mavlink.MAVLink_timesync_message(int(self.t * 1e9), msg.ts1)
        return [(reply, AUTOPILOT_COMPID)]

    _HANDLERS: dict[str, Callable[..., list[Reply]]] = {
        "COMMAND_LONG": _on_command,
        "COMMAND_INT": _on_command,
        "PARAM_REQUEST_LIST": _on_param_request_list,
        "PARAM_REQUEST_READ": _on_param_request_read,
        "PARAM_SET": _on_param_set,
        "SET_POSITION_TARGET_LOCAL_NED": _on_position_target,
        "SET_ATTITUDE_TARGET": _on_attitude_target,
        "SET_ACTUATOR_CONTROL_TARGET": _on_actuator_target,
        "TIMESYNC": _on_timesync,
    }

    # ------------------------------------------------------------------ simulation
    def _terminate(self) -> None:
        """Flight termination: motors off, disarmed, latched (PX4 keeps the mode)."""
        self.armed = False
        self._motors = np.zeros(4)
        self.failsafe = self.terminated = True
        self.say("Flight termination", mavlink.MAV_SEVERITY_EMERGENCY)

    def _offboard_lost(self) -> None:
        """Offboard signal lost: STATUSTEXT, failsafe flag and the COM_OBL_RC_ACT action."""
        action = int(self.params["COM_OBL_RC_ACT"].value)
        self.say("Failsafe: offboard signal lost", mavlink.MAV_SEVERITY_CRITICAL)
        self.failsafe = True
        if action == OBL_TERMINATE:
            self._terminate()
        elif action == OBL_DISARM:
            self.disarm(force=True, reason="offboard lost")
            self._enter(HOLD)
        else:
            self._enter(OBL_ACTIONS[action])

    def _state_machine(self) -> None:
        """Offboard loss, take-off and return progress, land detection; nothing while
        disarmed (PX4 takes no failsafe action then)."""
        if not self.armed:
            return
        t = self.t
        if (self.mode == OFFBOARD and self._sp_last_t is not None
                and t - self._sp_last_t >= self.params["COM_OF_LOSS_T"].value - 1e-9):
            self._offboard_lost()
        mode = self.mode
        if mode in (TAKEOFF, RTL):
            pos = self.plant.vehicle_position()
            if mode == TAKEOFF and abs(pos[2] - self._takeoff_z) < TAKEOFF_REACHED_M:
                self.mode = HOLD  # keeps the take-off setpoint as the hold point
                self.say("Takeoff complete")
            home_dist = math.hypot(pos[0] - self.home[0], pos[1] - self.home[1])
            if self.mode == RTL and home_dist < RTL_REACHED_M:
                self._enter(LAND)
        if self.mode == LAND:
            if self.landed:
                if self._landed_since is None:
                    self._landed_since = t
                    self.say("Landing detected")
                delay = self.params["COM_DISARM_LAND"].value
                if delay >= 0 and t - self._landed_since >= LAND_DETECT_S + delay - 1e-9:
                    self.disarm(reason="landed")
                    self._enter(HOLD)
            else:
                self._landed_since = None

    def _setpoint(self) -> Setpoint | AttitudeSetpoint | None:
        """The cascaded controller's setpoint, or None when the motors idle."""
        mode = self.mode
        if mode == OFFBOARD:
            return self._offboard_sp
        if mode == TAKEOFF:
            sp = self._hold_sp
            return Setpoint(position=sp.position, yaw=sp.yaw,
                            max_up=self.params["MPC_TKO_SPEED"].value)
        if self.landed and mode in (HOLD, POSCTL, ALTCTL, LAND, RTL):
            return None
        if mode == LAND:
            pos = self.plant.vehicle_position()
            speed = self.params["MPC_LAND_SPEED"].value
            return Setpoint(position=(float(pos[0]), float(pos[1]), math.nan),
                            velocity=(0.0, 0.0, speed), yaw=self._hold_sp.yaw, max_down=speed)
        if mode == RTL:
            z = self._hold_sp.position[2]
            return Setpoint(position=(float(self.home[0]), float(self.home[1]), z),
                            yaw=self._hold_sp.yaw)
        return self._hold_sp

    def _measure(self) -> VehicleState:
        s = self.plant.state
        s0, s1 = self._kinematics
        dt = self.tick_s
        return VehicleState(position=s.vehicle_position, velocity=s.vehicle_velocity,
                            acceleration=(np.array(s1[3:6]) - s0[3:6]) / dt, quat=s.quaternion,
                            rates=s.body_rates,
                            angular_accel=(np.array(s1[10:13]) - s0[10:13]) / dt)

    def _disturbance(self) -> np.ndarray | tuple[float, float, float]:
        o = self.opts
        if o.gust > 0.0:
            a = math.exp(-self.tick_s / o.gust_time)
            noise = self._rng.standard_normal(3)
            self._gust = a * self._gust + o.gust * math.sqrt(1 - a * a) * noise
            return np.asarray(o.wind, float) + self._gust
        return o.wind

    def tick(self, on_substep: Callable[[], None] | None = None) -> None:
        """Advance one control period: state machine, controller or offboard motors, physics;
        ``on_substep`` is called at each physics substep within it (telemetry faster than the
        tick, see :meth:`SlungLoadPlant.step`)."""
        dt = self.tick_s
        self._state_machine()
        if not self.armed:
            self._motors = np.zeros(4)
        elif self.mode == OFFBOARD and self._offboard_motors is not None:
            self._motors = self._offboard_motors
        else:
            sp = self._setpoint()
            if sp is None:
                self.ctrl.reset()
                self._motors = np.zeros(4)
            else:
                thr, torque = self.ctrl.update(dt, self._measure(), sp)
                self._motors = mix_inverse(self.ctrl.wrench(thr, torque), self.airframe.rotors).W
        plant = self.plant
        s0 = plant.raw_state()
        plant.step(dt, motors=self._motors, d_q=self._disturbance(), on_substep=on_substep)
        self._kinematics = (s0, plant.raw_state())
        if self.armed:
            self._armed_time += dt


class _SpecificForce:
    """The plant's accelerometer reading as a lazy 3-sequence: evaluated when first read (only
    HIGHRES_IMU needs it), which telemetry does before the plant steps again."""

    def __init__(self, plant: SlungLoadPlant) -> None:
        self._plant = plant
        self._value: list[float] | None = None

    def _get(self) -> list[float]:
        if self._value is None:
            self._value = self._plant.specific_force().tolist()
        return self._value

    def __getitem__(self, i: int) -> float:
        return self._get()[i]

    def __len__(self) -> int:
        return 3

    def __iter__(self) -> Iterator[float]:
        return iter(self._get())


def _param_name(raw: bytes | str) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.split("\x00", 1)[0]


def _lround(x: float) -> int:
    """C's ``lroundf``: the nearest integer, halves away from zero (ValueError for NaN)."""
    return int(math.copysign(math.floor(abs(x) + 0.5), x))


def _command_params(msg: mavlink.MAVLink_message) -> list[float]:
    """param1..param7 of a COMMAND_LONG, or of a COMMAND_INT (x, y, z as params 5..7)."""
    if msg.get_type() == "COMMAND_INT":
        return [msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z]
    return [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]


def _command_ack(msg: mavlink.MAVLink_message, result: int) -> mavlink.MAVLink_message:
    """COMMAND_ACK of command ``msg`` with ``result``, addressed to its sender."""
    return mavlink.MAVLink_command_ack_message(msg.command, result, 0, 0, msg.get_srcSystem(),
                                               msg.get_srcComponent())


def _masked(mask: int, first_bit: int, v: Sequence[float]) -> tuple[float, float, float]:
    """The three components of ``v``, NaN where their type_mask bit (from ``first_bit``) is set."""
    x, y, z = (math.nan if mask & (1 << (first_bit + i)) else float(c) for i, c in enumerate(v))
    return x, y, z


def _yaw_to_ned(yaw: float, v: Sequence[float]) -> tuple[float, float, float]:
    """A BODY_NED velocity in NED as PX4 takes it: x, y turned by the heading, z as is."""
    c, s = math.cos(yaw), math.sin(yaw)
    return (c * v[0] - s * v[1], s * v[0] + c * v[1], float(v[2]))


def _body_to_ned(q: Sequence[float], v: Sequence[float]) -> tuple[float, float, float]:
    """``R(q) v``: a body FRD vector in NED for the unit attitude quaternion ``q``."""
    w, x, y, z = map(float, q)
    a, b, c = map(float, v)
    return (
        (1 - 2 * (y * y + z * z)) * a + 2 * (x * y - w * z) * b + 2 * (x * z + w * y) * c,
        2 * (x * y + w * z) * a + (1 - 2 * (x * x + z * z)) * b + 2 * (y * z - w * x) * c,
        2 * (x * z - w * y) * a + 2 * (y * z + w * x) * b + (1 - 2 * (x * x + y * y)) * c,
    )


def _attitude_setpoint(msg: mavlink.MAVLink_message) -> AttitudeSetpoint | None:
    """The setpoint of a SET_ATTITUDE_TARGET as PX4 1.14's receiver reads it: the attitude
    unless ignored, else body rates when roll and pitch rate are both set; thrust 0 when the
    throttle is ignored. None when it sets neither, or its quaternion has no direction."""
    m = msg.type_mask
    thrust = 0.0 if m & _ATT_IGN_THROTTLE else _unit_interval(msg.thrust)
    yaw_rate = math.nan if m & _ATT_IGN_YAW_RATE else float(msg.body_yaw_rate)
    if not m & _ATT_IGN_ATTITUDE:
        q = np.array(msg.q, float)
        norm = float(np.linalg.norm(q))
        if not (math.isfinite(norm) and norm > 1e-6):
            return None
        return AttitudeSetpoint(thrust, quat=tuple(q / norm), yaw_rate=yaw_rate)
    if m & (_ATT_IGN_ROLL_RATE | _ATT_IGN_PITCH_RATE):
        return None
    return AttitudeSetpoint(thrust, body_rates=(float(msg.body_roll_rate),
                                                float(msg.body_pitch_rate), yaw_rate))


def _unit_interval(x: float) -> float:
    """``x`` clamped to [0, 1]; NaN becomes 0."""
    return min(max(float(x), 0.0), 1.0) if math.isfinite(x) else 0.0
