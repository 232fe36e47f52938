"""The vehicle as the emulated autopilot reports it after a tick, and wire-field saturation."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from sim_bridge.link import mavlink

# PX4 SITL's default home (Zurich), used for the geodetic messages.
HOME_LAT_DEG = 47.397742
HOME_LON_DEG = 8.545594
HOME_ALT_M = 488.0
EARTH_RADIUS_M = 6371000.0  # the flat-earth map's radius
CELLS = 4  # battery cells in series (4S)
CELL_FULL_V = 4.2  # cell voltage when full, V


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
        return to_body(self.quat, self.velocity)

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
        return CELLS * (3.5 + (CELL_FULL_V - 3.5) * self.battery_remaining)


def to_body(q: Sequence[float], v: Sequence[float]) -> tuple[float, float, float]:
    """``R(q)^T v``: an NED vector in the body FRD frame of a unit quaternion.

    Parameters
    ----------
    q : sequence of float, shape (4,)
        Unit quaternion ``(w, x, y, z)``, body FRD to NED.
    v : sequence of float, shape (3,)
        Vector in NED (any unit).

    Returns
    -------
    tuple of (float, float, float)
        The vector in body FRD (same unit).
    """
    w, x, y, z = q
    a, b, c = v
    return (
        (1 - 2 * (y * y + z * z)) * a + 2 * (x * y + w * z) * b + 2 * (x * z - w * y) * c,
        2 * (x * y - w * z) * a + (1 - 2 * (x * x + z * z)) * b + 2 * (y * z + w * x) * c,
        2 * (x * z + w * y) * a + 2 * (y * z - w * x) * b + (1 - 2 * (x * x + y * y)) * c,
    )
