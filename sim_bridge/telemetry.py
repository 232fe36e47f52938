"""Telemetry encoders: the MAVLink messages the emulated autopilot sends, from its snapshot.

:data:`ENCODERS` turns a :class:`~sim_bridge.snapshot.Snapshot` (the vehicle as the autopilot
reports it after a simulation tick: SI units, NED world, FRD body, simulated time since boot) into
each supported MAVLink message; :class:`OdometryFrames` frames the lockstep tick's two ODOMETRY
straight from the plant's state. When each stream is due is :mod:`sim_bridge.streams`.

The load's position and velocity come from a separate component, the *payload tracker*
(:data:`PAYLOAD_COMPID`, with a HEARTBEAT of its own), as ODOMETRY in the local NED frame — as a
motion-capture system or a load-angle sensor on a real rig would report them.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Sequence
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
from sim_bridge.snapshot import (
    CELLS,
    HOME_ALT_M,
    INT8,
    INT16,
    INT32,
    UINT16,
    UINT16_UNKNOWN,
    Snapshot,
    saturate,
    to_body,
)

PAYLOAD_STREAM = "PAYLOAD_ODOMETRY"

_MAG_NED_GAUSS = (0.21, 0.01, 0.42)  # Earth field near the default home
_NAN4 = (math.nan, 0.0, 0.0, 0.0)  # no orientation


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
    vx, vy, vz = to_body(s.quat, s.velocity)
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
        vx, vy, vz = to_body(q, s[VEHICLE_VELOCITY])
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
    mag = to_body(s.quat, _MAG_NED_GAUSS)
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
    cell = saturate(s.battery_voltage() / CELLS * 1000, UINT16, UINT16_UNKNOWN, int)
    return mavlink.MAVLink_battery_status_message(
        0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO, 2500,
        [cell] * CELLS + [65535] * 6, -1, -1, -1, saturate(s.battery_remaining * 100, INT8, -1))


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
