"""Telemetry: what the emulated autopilot reports, how it is encoded, and when it is due.

A :class:`Snapshot` is the vehicle as the autopilot reports it after a simulation tick (SI units,
NED world, FRD body, simulated time since boot). :data:`ENCODERS` turns a snapshot into each
supported MAVLink message; a :class:`StreamTable` per link decides which messages are due at a
given simulated time (PX4-like default rates, changed with MAV_CMD_SET_MESSAGE_INTERVAL down to one
physics step).

The load's position and velocity come from a separate component, the *payload tracker*
(:data:`PAYLOAD_COMPID`, with a HEARTBEAT of its own), as ODOMETRY in the local NED frame — as a
motion-capture system or a load-angle sensor on a real rig would report them.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from mavwire.codec import checksum, pymavlink_version, record_type
from mavwire.px4 import AUTOPILOT_COMPID, PAYLOAD_COMPID  # noqa: F401 (re-exported)
from sim_bridge.link import UNKNOWN_COVARIANCE as _NO_COV
from sim_bridge.link import mavlink
from sim_bridge.rigid_body import (
    BODY_RATES,
    LOAD_POSITION,
    LOAD_VELOCITY,
    QUATERNION,
    VEHICLE_POSITION,
    VEHICLE_VELOCITY,
)

PAYLOAD_STREAM = "PAYLOAD_ODOMETRY"

# PX4 SITL's default home (Zurich), used for the geodetic messages.
HOME_LAT_DEG = 47.397742
HOME_LON_DEG = 8.545594
HOME_ALT_M = 488.0
EARTH_RADIUS_M = 6371000.0  # the flat-earth map's radius
_MAG_NED_GAUSS = (0.21, 0.01, 0.42)  # Earth field near the default home
_NAN4 = (math.nan, 0.0, 0.0, 0.0)  # no orientation
_CELLS = 4
_CELL_FULL_V = 4.2


class FieldClamps:
    """How many telemetry values did not fit their wire field (out of its range, or NaN for an
    integer field) and were saturated, over the process; read as ``SLS_TX_CLAMPED``."""

    def __init__(self) -> None:
        self.count = 0


TELEMETRY_CLAMPS = FieldClamps()
INT8 = (-128, 127)
INT16 = (-(1 << 15), (1 << 15) - 1)
UINT16 = (0, (1 << 16) - 1)
INT32 = (-(1 << 31), (1 << 31) - 1)
UINT16_UNKNOWN = UINT16[1]  # MAVLink's "unknown" of a uint16 field (heading, voltage)


def saturate(x: float, field: tuple[int, int], unknown: int = 0,
             to_int: Callable[[float], int] = round) -> int:
    """``x`` as an integer wire field: rounded to the nearest, saturated to the field's range.

    Parameters
    ----------
    x : float
        The value in the field's units.
    field : tuple of (int, int)
        The field's range (:data:`INT8`, :data:`INT16`, :data:`UINT16`, :data:`INT32`).
    unknown : int
        What NaN becomes: the field's "unknown" value where MAVLink defines one, else 0.
    to_int : callable
        How a value within the range becomes an integer (default: to the nearest; ``int``
        truncates).

    Returns
    -------
    int
        The value to put on the wire; a saturated one (or NaN) is counted in
        :data:`TELEMETRY_CLAMPS`.
    """
    lo, hi = field
    if lo <= x <= hi:  # False for NaN
        return min(max(int(to_int(x)), lo), hi)
    TELEMETRY_CLAMPS.count += 1
    if x != x:
        return unknown
    return hi if x > hi else lo


def _no_prearm_failure() -> str | None:
    """The pre-arm check of a snapshot that has none: nothing refuses arming."""
    return None


@dataclass(slots=True)
class Snapshot:
    """The vehicle after a tick or physics substep, as reported on the wire. Vectors are any
    float sequences (plain lists or tuples on the hot path; numpy arrays work too).

    Attributes
    ----------
    t : float
        Simulated time since boot (s).
    position, velocity : sequence of float, shape (3,)
        Vehicle position (m) and velocity (m/s), local NED.
    quat : sequence of float, shape (4,)
        Unit attitude quaternion ``(w, x, y, z)``, body FRD to NED.
    rates : sequence of float, shape (3,)
        Body rates ``(p, q, r)`` (rad/s), body FRD.
    specific_force : sequence of float, shape (3,)
        Accelerometer reading, body FRD (m/s²); read only by HIGHRES_IMU.
    load_position, load_velocity : sequence of float, shape (3,)
        Load position (m) and velocity (m/s), local NED.
    armed : bool
        Whether the motors are armed.
    base_mode : int
        HEARTBEAT ``base_mode`` (``MAV_MODE_FLAG`` bits).
    custom_mode : int
        HEARTBEAT ``custom_mode``: PX4 main mode in bits 16-23, sub mode in bits 24-31.
    system_status : int
        ``MAV_STATE``.
    landed_state : int
        ``MAV_LANDED_STATE``.
    battery_remaining : float
        Remaining charge, fraction in [0, 1].
    home : sequence of float, shape (3,)
        Home position, local NED (m).
    home_yaw : float
        Heading at home (rad).
    prearm_check : callable
        ``() -> str | None``: why arming is refused now; None when it would pass.
    throttle : float
        Mean motor command, in [0, 1].
    mission : tuple of (int, int, int, int)
        MISSION_CURRENT's ``seq``, ``total``, ``mission_state``, ``mission_mode``.
    gps_fix : bool
        False when the GPS has failed (no fix).
    gps_position : sequence of float, shape (3,), or None
        Local NED position (m) where a stuck GPS stays; None while the GPS is live.
    """

    t: float
    position: Sequence[float]
    velocity: Sequence[float]
    quat: Sequence[float]
    rates: Sequence[float]
    specific_force: Sequence[float]  # accelerometer, body FRD, m/s² (read only by HIGHRES_IMU)
    load_position: Sequence[float]
    load_velocity: Sequence[float]
    armed: bool
    base_mode: int
    custom_mode: int
    system_status: int
    landed_state: int
    battery_remaining: float = 1.0  # fraction
    home: Sequence[float] = (0.0, 0.0, 0.0)
    home_yaw: float = 0.0  # heading at home, rad
    prearm_check: Callable[[], str | None] = _no_prearm_failure  # why arming is refused now
    throttle: float = 0.0  # mean motor command, in [0, 1]
    # MISSION_CURRENT's seq, total, mission_state, mission_mode
    mission: tuple[int, int, int, int] = (0, 0, mavlink.MISSION_STATE_NO_MISSION, 2)
    gps_fix: bool = True  # False: the GPS has failed (no fix)
    gps_position: Sequence[float] | None = None  # NED where a stuck GPS stays, m; None: live

    @property
    def time_boot_ms(self) -> int:
        """Simulated milliseconds since boot."""
        return int(round(self.t * 1e3)) & 0xFFFFFFFF

    @property
    def time_usec(self) -> int:
        """Simulated microseconds since boot."""
        return int(round(self.t * 1e6))

    def euler(self) -> tuple[float, float, float]:
        """ZYX roll, pitch, yaw (rad).

        Returns
        -------
        tuple of (float, float, float)
            Roll, pitch and yaw of :attr:`quat` (rad); pitch in [-pi/2, pi/2], roll and yaw in
            [-pi, pi].
        """
        w, x, y, z = (float(c) for c in self.quat)
        roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
        pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
        yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        return roll, pitch, yaw

    def body_velocity(self) -> tuple[float, float, float]:
        """Velocity in the body FRD frame (m/s).

        Returns
        -------
        tuple of (float, float, float)
            ``R(quat)^T velocity`` (m/s), body FRD.
        """
        return _to_body(self.quat, self.velocity)

    def geodetic(self, ned: Sequence[float]) -> tuple[int, int, float]:
        """Latitude, longitude (degE7) and altitude AMSL (m) of a local NED position.

        Parameters
        ----------
        ned : sequence of float, shape (3,)
            Local NED position (m) about the default home (:data:`HOME_LAT_DEG`,
            :data:`HOME_LON_DEG`, :data:`HOME_ALT_M`), on a flat-earth map.

        Returns
        -------
        tuple of (int, int, float)
            Latitude and longitude (degE7, saturated to int32) and altitude AMSL (m).
        """
        lat = HOME_LAT_DEG + math.degrees(ned[0] / EARTH_RADIUS_M)
        lon = HOME_LON_DEG + math.degrees(
            ned[1] / (EARTH_RADIUS_M * math.cos(math.radians(HOME_LAT_DEG))))
        return saturate(lat * 1e7, INT32), saturate(lon * 1e7, INT32), HOME_ALT_M - float(ned[2])

    def battery_voltage(self) -> float:
        """Pack voltage (V) of a linear 4S discharge curve.

        Returns
        -------
        float
            Pack voltage (V): 14.0 V empty to 16.8 V full, linear in :attr:`battery_remaining`.
        """
        return _CELLS * (3.5 + (_CELL_FULL_V - 3.5) * self.battery_remaining)


def _to_body(q: Sequence[float], v: Sequence[float]) -> tuple[float, float, float]:
    """``R(q)^T v``: an NED vector in the body FRD frame of the unit quaternion ``q``."""
    w, x, y, z = q
    a, b, c = v
    return (
        (1 - 2 * (y * y + z * z)) * a + 2 * (x * y + w * z) * b + 2 * (x * z - w * y) * c,
        2 * (x * y - w * z) * a + (1 - 2 * (x * x + z * z)) * b + 2 * (y * z + w * x) * c,
        2 * (x * z + w * y) * a + 2 * (y * z - w * x) * b + (1 - 2 * (x * x + y * y)) * c,
    )


def _f(v: float) -> float:
    return float(v)


def _mm(metres: float) -> int:
    """Metres as whole millimetres of an int32 field, to the nearest (not truncated towards
    zero)."""
    return saturate(metres * 1000.0, INT32)


def heartbeat(s: Snapshot) -> mavlink.MAVLink_message:
    """HEARTBEAT: PX4 autopilot, quadrotor, custom mode, armed bit, system status.

    Parameters
    ----------
    s : Snapshot
        The vehicle to report.

    Returns
    -------
    MAVLink_heartbeat_message
        Type QUADROTOR, autopilot PX4, ``s.base_mode``, ``s.custom_mode``, ``s.system_status``,
        MAVLink version 3.
    """
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, s.base_mode, s.custom_mode,
        s.system_status, 3)


def payload_heartbeat(s: Snapshot) -> mavlink.MAVLink_message:
    """The payload tracker's HEARTBEAT on a link of its own (``sls sim --sitl``'s load link): a
    component that is no flight controller (GENERIC, AUTOPILOT_INVALID, no mode flags). On the
    emulated autopilot's links the tracker sends none: there a HEARTBEAT of the vehicle's system
    id that is not the autopilot's turns pymavlink's (and so MAVProxy's) mode changes by name to
    the ArduPilot path, since pymavlink reads the system's last HEARTBEAT, whatever its
    component.

    Parameters
    ----------
    s : Snapshot
        The vehicle to report.

    Returns
    -------
    MAVLink_heartbeat_message
        Type GENERIC, autopilot INVALID, base and custom mode 0, state ACTIVE; nothing of
        ``s`` is read.
    """
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_GENERIC, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE, 3)


def attitude(s: Snapshot) -> mavlink.MAVLink_message:
    """ATTITUDE: ZYX Euler angles and body rates.

    Parameters
    ----------
    s : Snapshot
        The vehicle to report.

    Returns
    -------
    MAVLink_attitude_message
        ``time_boot_ms`` (ms), roll, pitch, yaw (rad), roll, pitch and yaw speed (rad/s).
    """
    r, p, y = s.euler()
    return mavlink.MAVLink_attitude_message(s.time_boot_ms, r, p, y, *map(_f, s.rates))


def attitude_quaternion(s: Snapshot) -> mavlink.MAVLink_message:
    """ATTITUDE_QUATERNION: body FRD → NED quaternion (w, x, y, z) and body rates.

    Parameters
    ----------
    s : Snapshot
        The vehicle to report.

    Returns
    -------
    MAVLink_attitude_quaternion_message
        ``time_boot_ms`` (ms), ``q1..q4`` = ``s.quat``, body rates (rad/s), a zero
        ``repr_offset_q``.
    """
    return mavlink.MAVLink_attitude_quaternion_message(
        s.time_boot_ms, *map(_f, s.quat), *map(_f, s.rates), [0.0, 0.0, 0.0, 0.0])


def local_position_ned(s: Snapshot) -> mavlink.MAVLink_message:
    """LOCAL_POSITION_NED: vehicle position and NED velocity.

    Parameters
    ----------
    s : Snapshot
        The vehicle to report.

    Returns
    -------
    MAVLink_local_position_ned_message
        ``time_boot_ms`` (ms), ``x, y, z`` (m) and ``vx, vy, vz`` (m/s), local NED.
    """
    return mavlink.MAVLink_local_position_ned_message(
        s.time_boot_ms, *map(_f, s.position), *map(_f, s.velocity))


# the streams sent every tick are mavwire.codec records (the codec frames them; the sender fills
# in the header fields)
_Odometry = record_type(mavlink.MAVLink_odometry_message)
_LOCAL_NED, _BODY_FRD = mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD
_NAIVE, _MOCAP = mavlink.MAV_ESTIMATOR_TYPE_NAIVE, mavlink.MAV_ESTIMATOR_TYPE_MOCAP


def odometry(s: Snapshot) -> tuple:
    """ODOMETRY as PX4 sends it: pose in LOCAL_NED, velocity in BODY_FRD, body rates.

    Parameters
    ----------
    s : Snapshot
        The vehicle to report.

    Returns
    -------
    tuple
        A :mod:`mavwire.codec` ODOMETRY record: ``time_usec`` (µs), position (m, LOCAL_NED),
        ``q`` (w, x, y, z), velocity (m/s, BODY_FRD), body rates (rad/s), unknown
        covariances, estimator NAIVE, quality 100.
    """
    x, y, z = s.position
    vx, vy, vz = _to_body(s.quat, s.velocity)
    p, q, r = s.rates
    return _Odometry(
        time_usec=s.time_usec, frame_id=_LOCAL_NED, child_frame_id=_BODY_FRD, x=x, y=y, z=z,
        q=tuple(s.quat), vx=vx, vy=vy, vz=vz, rollspeed=p, pitchspeed=q, yawspeed=r,
        pose_covariance=_NO_COV, velocity_covariance=_NO_COV, reset_counter=0,
        estimator_type=_NAIVE, quality=100)


def payload_odometry(s: Snapshot) -> tuple:
    """The payload tracker's ODOMETRY: load position and NED velocity; no orientation (NaN).

    Parameters
    ----------
    s : Snapshot
        The vehicle to report.

    Returns
    -------
    tuple
        A :mod:`mavwire.codec` ODOMETRY record: ``time_usec`` (µs), load position (m) and
        velocity (m/s), both LOCAL_NED; ``q`` and rates NaN, unknown covariances, estimator
        MOCAP, quality 100.
    """
    x, y, z = s.load_position
    vx, vy, vz = s.load_velocity
    return _Odometry(
        time_usec=s.time_usec, frame_id=_LOCAL_NED, child_frame_id=_LOCAL_NED, x=x, y=y, z=z,
        q=_NAN4, vx=vx, vy=vy, vz=vz, rollspeed=math.nan, pitchspeed=math.nan,
        yawspeed=math.nan, pose_covariance=_NO_COV, velocity_covariance=_NO_COV,
        reset_counter=0, estimator_type=_MOCAP, quality=100)


#: the streams of a lockstep client's tick (both ODOMETRY every tick), in ENCODERS order
ODOMETRY_PAIR = ["ODOMETRY", PAYLOAD_STREAM]
# ODOMETRY's frame: the MAVLink 2 header (magic, length, incompat and compat flags, sequence,
# system, component, message id as 16 + 8 bits), then the payload in wire order (MAVLink orders
# fields by size, largest first): time_usec; x, y, z; q (4); vx, vy, vz; rollspeed, pitchspeed,
# yawspeed; pose_covariance and velocity_covariance (21 each, both unknown: packed once, 168
# bytes); frame_id, child_frame_id, reset_counter, estimator_type; quality. The checksum follows.
_ODOMETRY_PAYLOAD = "Q3f4f3f3f168sBBBBb"
_ODOMETRY_LEN = struct.calcsize("<" + _ODOMETRY_PAYLOAD)  # bytes
_ODOMETRY_FRAME = struct.Struct("<BBBBBBBHB" + _ODOMETRY_PAYLOAD)
_UNKNOWN_COVARIANCES = struct.pack("<21f", *_NO_COV) * 2
_CRC = struct.Struct("<H").pack


class OdometryFrames:
    """The two ODOMETRY frames of a lockstep tick straight from the plant's state: the bytes
    that framing :func:`odometry` and :func:`payload_odometry` of a snapshot gives (unsigned;
    the tests compare them), without a snapshot or records, for the tick of a lockstep client,
    whose telemetry is these two and nothing else (what that buys:
    ``benchmarks/bench_instructions.py --without odometry-frames``, ``docs/comparison.md``).

    Parameters
    ----------
    sysid : int
        The vehicle's MAVLink system id.

    Raises
    ------
    RuntimeError
        When pymavlink's ODOMETRY is not the layout above (a newer message version).
    """

    def __init__(self, sysid: int) -> None:
        cls = mavlink.MAVLink_odometry_message
        if cls.unpacker.size != _ODOMETRY_LEN:
            raise RuntimeError(f"pymavlink {pymavlink_version()}'s ODOMETRY has "
                               f"{cls.unpacker.size} bytes, not the layout of OdometryFrames")
        self.sysid = sysid
        self._id_low, self._id_high = cls.id & 0xFFFF, cls.id >> 16  # the header's id fields
        self._extra = bytes((cls.crc_extra,))

    def vehicle(self, t_us: int, s: Sequence[float], seq: int) -> bytes:
        """The autopilot's ODOMETRY (as :func:`odometry`) of the state ``s`` (19 floats, as
        :meth:`SlungLoadPlant.raw_state` gives it) at ``t_us`` (µs), sequence number ``seq``;
        never cut short (its last byte is the quality, 100).

        Parameters
        ----------
        t_us : int
            ``time_usec``: simulated time since boot (µs).
        s : sequence of float, shape (19,)
            Plant state: vehicle position (m) and velocity (m/s), NED; quaternion (w, x, y, z);
            body rates (rad/s); load position (m) and velocity (m/s), NED; in that order, as the
            :mod:`sim_bridge.rigid_body` slices index it.
        seq : int
            MAVLink sequence number, 0-255.

        Returns
        -------
        bytes
            One unsigned MAVLink 2 frame of 245 bytes (10 header, 233 payload, 2 checksum),
            from the autopilot component.
        """
        x, y, z = s[VEHICLE_POSITION]
        qw, qx, qy, qz = q = s[QUATERNION]
        vx, vy, vz = _to_body(q, s[VEHICLE_VELOCITY])
        p, q, r = s[BODY_RATES]
        f = _ODOMETRY_FRAME.pack(
            0xFD, _ODOMETRY_LEN, 0, 0, seq, self.sysid, AUTOPILOT_COMPID, self._id_low,
            self._id_high, t_us, x, y, z, qw, qx, qy, qz, vx, vy, vz, p, q, r,
            _UNKNOWN_COVARIANCES, _LOCAL_NED, _BODY_FRD, 0, _NAIVE, 100)
        return f + _CRC(checksum(f[1:], self._extra))

    def payload(self, t_us: int, s: Sequence[float], seq: int) -> bytes:
        """The payload tracker's ODOMETRY (as :func:`payload_odometry`), as :meth:`vehicle`.

        Parameters
        ----------
        t_us : int
            ``time_usec``: simulated time since boot (µs).
        s : sequence of float, shape (19,)
            Plant state, as in :meth:`vehicle`; only the load position (m) and velocity (m/s)
            are read.
        seq : int
            MAVLink sequence number, 0-255.

        Returns
        -------
        bytes
            One unsigned MAVLink 2 frame of 245 bytes, from :data:`PAYLOAD_COMPID`.
        """
        x, y, z = s[LOAD_POSITION]
        vx, vy, vz = s[LOAD_VELOCITY]
        nan = math.nan
        f = _ODOMETRY_FRAME.pack(
            0xFD, _ODOMETRY_LEN, 0, 0, seq, self.sysid, PAYLOAD_COMPID, self._id_low,
            self._id_high, t_us, x, y, z, nan, 0.0, 0.0, 0.0, vx, vy, vz, nan, nan, nan,
            _UNKNOWN_COVARIANCES, _LOCAL_NED, _LOCAL_NED, 0, _MOCAP, 100)
        return f + _CRC(checksum(f[1:], self._extra))


def highres_imu(s: Snapshot) -> mavlink.MAVLink_message:
    """HIGHRES_IMU: accelerometer (specific force), gyro, magnetometer, barometer (ideal).

    Parameters
    ----------
    s : Snapshot
        The vehicle to report.

    Returns
    -------
    MAVLink_highres_imu_message
        ``time_usec`` (µs), acceleration (m/s²), gyro (rad/s), magnetic field (gauss), all
        body FRD; absolute pressure (hPa, ISA), differential pressure 0, pressure
        altitude (m AMSL), temperature 25 °C, all fields updated.
    """
    mag = _to_body(s.quat, _MAG_NED_GAUSS)
    alt = HOME_ALT_M - float(s.position[2])
    pressure = 1013.25 * max(0.0, 1.0 - 2.25577e-5 * alt) ** 5.25588  # 0 above 44 km
    return mavlink.MAVLink_highres_imu_message(
        s.time_usec, *map(_f, s.specific_force), *map(_f, s.rates), *map(_f, mag),
        pressure, 0.0, alt, 25.0, 0x1FFF, 0)


_SENSORS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
    | mavlink.MAV_SYS_STATUS_AHRS | mavlink.MAV_SYS_STATUS_PREARM_CHECK
)
_PREARM = mavlink.MAV_SYS_STATUS_PREARM_CHECK


def sys_status(s: Snapshot) -> mavlink.MAVLink_message:
    """SYS_STATUS: all sensors present, enabled and healthy (the GPS not, when it has failed);
    the pre-arm check healthy when armed or when arming would pass (MAVSDK's
    ``health.is_armable`` reads it); battery.

    Parameters
    ----------
    s : Snapshot
        The vehicle to report.

    Returns
    -------
    MAVLink_sys_status_message
        Sensor bitmasks (``MAV_SYS_STATUS_SENSOR``), load 100 (d%), battery voltage (mV;
        65535 unknown), current -1 (unknown), remaining (%), no error counts.
    """
    ok = s.armed or s.prearm_check() is None
    health = _SENSORS if ok else _SENSORS & ~_PREARM
    if not s.gps_fix:
        health &= ~mavlink.MAV_SYS_STATUS_SENSOR_GPS
    return mavlink.MAVLink_sys_status_message(
        _SENSORS, _SENSORS, health, 100,
        saturate(s.battery_voltage() * 1000, UINT16, UINT16_UNKNOWN, int), -1,
        saturate(s.battery_remaining * 100, INT8, -1), 0, 0, 0, 0, 0, 0)


def extended_sys_state(s: Snapshot) -> mavlink.MAVLink_message:
    """EXTENDED_SYS_STATE: multicopter, landed state.

    Parameters
    ----------
    s : Snapshot
        The vehicle to report.

    Returns
    -------
    MAVLink_extended_sys_state_message
        VTOL state UNDEFINED and ``s.landed_state`` (``MAV_LANDED_STATE``).
    """
    return mavlink.MAVLink_extended_sys_state_message(
        mavlink.MAV_VTOL_STATE_UNDEFINED, s.landed_state)


def home_position(s: Snapshot) -> mavlink.MAVLink_message:
    """HOME_POSITION: the geodetic home, its local position and heading.

    Parameters
    ----------
    s : Snapshot
        The vehicle to report.

    Returns
    -------
    MAVLink_home_position_message
        Latitude, longitude (degE7), altitude AMSL (mm), local ``x, y, z`` (m, NED),
        heading as the quaternion ``q`` (w, x, y, z), a zero approach vector,
        ``time_usec`` (µs).
    """
    lat, lon, alt = s.geodetic(s.home)
    half = 0.5 * s.home_yaw
    return mavlink.MAVLink_home_position_message(
        lat, lon, _mm(alt), *map(_f, s.home), [math.cos(half), 0.0, 0.0, math.sin(half)],
        0.0, 0.0, 0.0, s.time_usec)


def global_position_int(s: Snapshot) -> mavlink.MAVLink_message:
    """GLOBAL_POSITION_INT: geodetic position, altitude above home, NED velocity, heading.

    Parameters
    ----------
    s : Snapshot
        The vehicle to report.

    Returns
    -------
    MAVLink_global_position_int_message
        ``time_boot_ms`` (ms), latitude, longitude (degE7), altitude AMSL and above home (mm),
        NED velocity (cm/s), heading (cdeg, 0-35999; 65535 unknown).
    """
    lat, lon, alt = s.geodetic(s.position)
    rel = float(s.home[2]) - float(s.position[2])
    hdg = saturate(math.degrees(s.euler()[2]) % 360.0 * 100, UINT16, UINT16_UNKNOWN)
    hdg = hdg % 36000 if hdg != UINT16_UNKNOWN else hdg
    vx, vy, vz = (saturate(v * 100, INT16) for v in s.velocity)
    return mavlink.MAVLink_global_position_int_message(
        s.time_boot_ms, lat, lon, _mm(alt), _mm(rel), vx, vy, vz, hdg)


def gps_raw_int(s: Snapshot) -> mavlink.MAVLink_message:
    """GPS_RAW_INT: a 3D fix at the vehicle's position (HDOP and VDOP 1), ground speed and course
    over ground; a failed GPS as PX4 sends it (no fix, position 0, satellites unknown), a stuck
    one at its stuck position, not moving.

    Parameters
    ----------
    s : Snapshot
        The vehicle to report.

    Returns
    -------
    MAVLink_gps_raw_int_message
        ``time_usec`` (µs), fix type, latitude, longitude (degE7), altitude AMSL (mm), HDOP and
        VDOP (×100), ground speed (cm/s), course over ground (cdeg; 65535 when not
        moving), satellites visible (255 unknown).
    """
    if not s.gps_fix:
        return mavlink.MAVLink_gps_raw_int_message(
            s.time_usec, mavlink.GPS_FIX_TYPE_NO_GPS, 0, 0, 0, UINT16_UNKNOWN, UINT16_UNKNOWN,
            UINT16_UNKNOWN, UINT16_UNKNOWN, 255)
    stuck = s.gps_position is not None
    lat, lon, alt = s.geodetic(s.gps_position if stuck else s.position)
    vn, ve = (0.0, 0.0) if stuck else (float(s.velocity[0]), float(s.velocity[1]))
    speed = math.hypot(vn, ve)
    cog = UINT16_UNKNOWN
    if speed > 0.0:
        cog = saturate(math.degrees(math.atan2(ve, vn)) % 360.0 * 100, UINT16) % 36000
    return mavlink.MAVLink_gps_raw_int_message(
        s.time_usec, mavlink.GPS_FIX_TYPE_3D_FIX, lat, lon, _mm(alt), 100, 100,
        saturate(speed * 100, UINT16, UINT16_UNKNOWN), cog, 10)


def vfr_hud(s: Snapshot) -> mavlink.MAVLink_message:
    """VFR_HUD as PX4 fills it for a multicopter: air speed = ground speed (no wind estimate),
    heading (deg), throttle (%, the mean motor command), altitude AMSL, climb rate.

    Parameters
    ----------
    s : Snapshot
        The vehicle to report.

    Returns
    -------
    MAVLink_vfr_hud_message
        Air and ground speed (m/s), heading (deg, 0-359), throttle (%), altitude AMSL (m),
        climb rate (m/s, up).
    """
    speed = math.hypot(float(s.velocity[0]), float(s.velocity[1]))
    hdg = saturate(math.degrees(s.euler()[2]) % 360.0, INT16) % 360
    _, _, alt = s.geodetic(s.position)
    return mavlink.MAVLink_vfr_hud_message(speed, speed, hdg, saturate(s.throttle * 100, UINT16),
                                           alt, -float(s.velocity[2]))


def altitude(s: Snapshot) -> mavlink.MAVLink_message:
    """ALTITUDE: AMSL (monotonic and AMSL alike: one estimate), local (up), above home, and
    above the terrain (the flat ground at home's level) for terrain and bottom clearance.

    Parameters
    ----------
    s : Snapshot
        The vehicle to report.

    Returns
    -------
    MAVLink_altitude_message
        ``time_usec`` (µs); monotonic, AMSL, local (up), relative (above home), terrain and
        bottom clearance altitudes (m).
    """
    _, _, alt = s.geodetic(s.position)
    rel = float(s.home[2]) - float(s.position[2])
    return mavlink.MAVLink_altitude_message(s.time_usec, alt, alt, -float(s.position[2]), rel,
                                            rel, rel)


def mission_current(s: Snapshot) -> mavlink.MAVLink_message:
    """MISSION_CURRENT: the current item, the mission's size, its state and whether Mission mode
    runs it.

    Parameters
    ----------
    s : Snapshot
        The vehicle to report.

    Returns
    -------
    MAVLink_mission_current_message
        ``seq``, ``total``, ``mission_state``, ``mission_mode`` of ``s.mission``.
    """
    return mavlink.MAVLink_mission_current_message(*s.mission)


def battery_status(s: Snapshot) -> mavlink.MAVLink_message:
    """BATTERY_STATUS: one 4S pack.

    Parameters
    ----------
    s : Snapshot
        The vehicle to report.

    Returns
    -------
    MAVLink_battery_status_message
        Id 0, function ALL, type LIPO, temperature 2500 (cdegC), cell voltages (mV; the 6
        unused 65535), current, consumed charge and energy -1 (unknown), remaining (%).
    """
    cell = saturate(s.battery_voltage() / _CELLS * 1000, UINT16, UINT16_UNKNOWN, int)
    return mavlink.MAVLink_battery_status_message(
        0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO, 2500,
        [cell] * _CELLS + [65535] * 6, -1, -1, -1, saturate(s.battery_remaining * 100, INT8, -1))


#: Snapshot -> message: a pymavlink message, or a mavwire.codec record for the per-tick streams
Encoder = Callable[[Snapshot], Any]

# stream name -> (message id, source component, encoder)
ENCODERS: dict[str, tuple[int, int, Encoder]] = {
    "HEARTBEAT": (mavlink.MAVLINK_MSG_ID_HEARTBEAT, AUTOPILOT_COMPID, heartbeat),
    "SYS_STATUS": (mavlink.MAVLINK_MSG_ID_SYS_STATUS, AUTOPILOT_COMPID, sys_status),
    "EXTENDED_SYS_STATE": (mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, AUTOPILOT_COMPID,
                           extended_sys_state),
    "HOME_POSITION": (mavlink.MAVLINK_MSG_ID_HOME_POSITION, AUTOPILOT_COMPID, home_position),
    "BATTERY_STATUS": (mavlink.MAVLINK_MSG_ID_BATTERY_STATUS, AUTOPILOT_COMPID, battery_status),
    "GLOBAL_POSITION_INT": (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, AUTOPILOT_COMPID,
                            global_position_int),
    "GPS_RAW_INT": (mavlink.MAVLINK_MSG_ID_GPS_RAW_INT, AUTOPILOT_COMPID, gps_raw_int),
    "LOCAL_POSITION_NED": (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, AUTOPILOT_COMPID,
                           local_position_ned),
    "ATTITUDE": (mavlink.MAVLINK_MSG_ID_ATTITUDE, AUTOPILOT_COMPID, attitude),
    "ATTITUDE_QUATERNION": (mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, AUTOPILOT_COMPID,
                            attitude_quaternion),
    "HIGHRES_IMU": (mavlink.MAVLINK_MSG_ID_HIGHRES_IMU, AUTOPILOT_COMPID, highres_imu),
    "ODOMETRY": (mavlink.MAVLINK_MSG_ID_ODOMETRY, AUTOPILOT_COMPID, odometry),
    "VFR_HUD": (mavlink.MAVLINK_MSG_ID_VFR_HUD, AUTOPILOT_COMPID, vfr_hud),
    "ALTITUDE": (mavlink.MAVLINK_MSG_ID_ALTITUDE, AUTOPILOT_COMPID, altitude),
    "MISSION_CURRENT": (mavlink.MAVLINK_MSG_ID_MISSION_CURRENT, AUTOPILOT_COMPID,
                        mission_current),
    # last on purpose: in lockstep the payload ODOMETRY closes every tick's batch
    PAYLOAD_STREAM: (mavlink.MAVLINK_MSG_ID_ODOMETRY, PAYLOAD_COMPID, payload_odometry),
}

# Default rates (Hz) per link kind; 0 = off. ``None`` for the payload tracker means "every tick".
DEFAULT_RATES: dict[str, dict[str, float | None]] = {
    "offboard": {
        "HEARTBEAT": 1.0, "SYS_STATUS": 5.0, "EXTENDED_SYS_STATE": 5.0, "HOME_POSITION": 0.5,
        "BATTERY_STATUS": 0.5, "GLOBAL_POSITION_INT": 50.0, "GPS_RAW_INT": 10.0,
        "LOCAL_POSITION_NED": 30.0, "ATTITUDE": 100.0, "ATTITUDE_QUATERNION": 50.0,
        "HIGHRES_IMU": 50.0, "ODOMETRY": 30.0, "VFR_HUD": 10.0, "ALTITUDE": 10.0,
        "MISSION_CURRENT": 1.0, PAYLOAD_STREAM: None,
    },
    "gcs": {
        "HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "EXTENDED_SYS_STATE": 1.0, "HOME_POSITION": 0.5,
        "BATTERY_STATUS": 0.5, "GLOBAL_POSITION_INT": 50.0, "GPS_RAW_INT": 5.0,
        "LOCAL_POSITION_NED": 50.0, "ATTITUDE": 50.0, "ATTITUDE_QUATERNION": 50.0,
        "HIGHRES_IMU": 0.0, "ODOMETRY": 0.0, "VFR_HUD": 4.0, "ALTITUDE": 1.0,
        "MISSION_CURRENT": 1.0, PAYLOAD_STREAM: 10.0,
    },
}


def stream_for(msg_id: int, compid: int) -> str | None:
    """The stream a SET_MESSAGE_INTERVAL addressed to ``compid`` for ``msg_id`` changes.

    Parameters
    ----------
    msg_id : int
        MAVLink message id (the command's ``param1``).
    compid : int
        Component the command is addressed to; 0 (broadcast) means the autopilot.

    Returns
    -------
    str or None
        The stream's name (a key of :data:`ENCODERS`); None when no stream of that component
        sends that message.
    """
    for name, (mid, comp, _) in ENCODERS.items():
        if mid == msg_id and (comp == compid or (compid in (0, AUTOPILOT_COMPID)
                                                 and comp == AUTOPILOT_COMPID)):
            return name
    return None


class StreamTable:
    """Per-link message intervals in simulated time, never shorter than one physics substep
    (``substep``; one tick when not given). :attr:`intervals` is read-only: change it with
    :meth:`set_interval`; :attr:`fine` is True while some stream is due more often than a tick
    (then the tick's substeps are observed too).

    Parameters
    ----------
    kind : str
        Link kind, a key of :data:`DEFAULT_RATES` (``"offboard"`` or ``"gcs"``).
    tick : float
        Simulation tick (s).
    substep : float or None
        Physics substep (s), the shortest interval; None: one tick.
    """

    def __init__(self, kind: str, tick: float, substep: float | None = None) -> None:
        self.tick = tick
        self.substep = tick if substep is None else substep
        self._defaults = {k: self._interval(v) for k, v in DEFAULT_RATES[kind].items()}
        self.intervals: dict[str, float] = dict(self._defaults)
        self._next: dict[str, float] = dict.fromkeys(self.intervals, 0.0)
        self._streams_on()

    def _streams_on(self) -> None:
        """Note the streams that are on, ``(name, interval)`` in :data:`ENCODERS` order, and
        whether one of them is faster than the tick."""
        self._active = [(name, iv) for name, iv in self.intervals.items() if iv > 0]
        self.fine = any(iv < self.tick * (1.0 - 1e-9) for _, iv in self._active)

    def _interval(self, hz: float | None) -> float:
        if hz is None:
            return self.tick
        return 0.0 if hz <= 0 else max(1.0 / hz, self.substep)

    def set_interval(self, name: str, interval_us: float, now: float) -> float:
        """MAV_CMD_SET_MESSAGE_INTERVAL (-1 off, 0 default); returns the interval set (s).
        A ValueError for NaN or an infinity, leaving the stream as it was.

        Parameters
        ----------
        name : str
            Stream name, a key of :data:`ENCODERS`.
        interval_us : float
            Requested interval (µs, the command's ``param2``): negative turns the stream off,
            0 restores its default rate.
        now : float
            Simulated time (s); the stream is next due then.

        Returns
        -------
        float
            The interval set (s), at least one substep; 0.0 when off.

        Raises
        ------
        ValueError
            When ``interval_us`` is NaN or infinite.
        """
        if not math.isfinite(interval_us):
            raise ValueError(f"message interval must be finite, got {interval_us}")
        if interval_us < 0:
            self.intervals[name] = 0.0
        elif interval_us == 0:
            self.intervals[name] = self._defaults[name]
        else:
            self.intervals[name] = max(interval_us * 1e-6, self.substep)
        self._next[name] = now
        self._streams_on()
        return self.intervals[name]

    def interval_us(self, name: str) -> int:
        """The current interval (µs) of a stream; -1 when off.

        Parameters
        ----------
        name : str
            Stream name, a key of :data:`ENCODERS`.

        Returns
        -------
        int
            The interval (µs), as MESSAGE_INTERVAL reports it; -1 when off.
        """
        iv = self.intervals[name]
        return -1 if iv <= 0 else int(round(iv * 1e6))

    def due(self, now: float) -> list[str]:
        """Streams due at simulated time ``now`` (in :data:`ENCODERS` order); schedules the next.

        Parameters
        ----------
        now : float
            Simulated time (s).

        Returns
        -------
        list of str
            Names of the streams due, in :data:`ENCODERS` order.
        """
        t = now + 1e-9
        nxt = self._next
        out = []
        for name, iv in self._active:
            if t >= nxt[name]:
                out.append(name)
                n = nxt[name] + iv
                nxt[name] = n if n > t else now + iv
        return out
