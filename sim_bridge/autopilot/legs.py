"""How the emulated autopilot flies to a point: a straight leg at a cruise speed, and where a
global position (a mission item, DO_REPOSITION) is in the local frame.

A :class:`Leg` moves the position setpoint from the start to the target along the horizontal
line with a trapezoidal speed profile (the acceleration ``MPC_ACC_HOR``, then the cruise speed,
then the same deceleration to a stop at the target), with the matching velocity and acceleration
as feed-forward;
the altitude setpoint is the target's at once, which the cascade climbs or descends to within its
vertical speed limits. This stands in for PX4's jerk-limited trajectory generator.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from sim_bridge.px4_control import Setpoint
from sim_bridge.snapshot import EARTH_RADIUS_M, HOME_ALT_M, HOME_LAT_DEG, HOME_LON_DEG


def local_from_global(lat_deg: float, lon_deg: float) -> tuple[float, float]:
    """The local north and east of a latitude and longitude (the inverse of the telemetry's
    flat-earth map around the local origin).

    Parameters
    ----------
    lat_deg, lon_deg : float
        Latitude and longitude, degrees.

    Returns
    -------
    tuple of (float, float)
        North and east of the local origin, m.
    """
    north = math.radians(lat_deg - HOME_LAT_DEG) * EARTH_RADIUS_M
    east = math.radians(lon_deg - HOME_LON_DEG) * EARTH_RADIUS_M * math.cos(
        math.radians(HOME_LAT_DEG))
    return north, east


def local_down(altitude: float, relative: bool, home_down: float) -> float:
    """The local down coordinate of an altitude.

    Parameters
    ----------
    altitude : float
        m above mean sea level, or above home when ``relative``.
    relative : bool
        The altitude is above home.
    home_down : float
        Home's down coordinate, m.

    Returns
    -------
    float
        Down, m (the local origin is on the ground at ``HOME_ALT_M`` above mean sea level).
    """
    return home_down - altitude if relative else HOME_ALT_M - altitude


@dataclass
class Leg:
    """A straight horizontal leg flown with a trapezoidal speed profile.

    Parameters
    ----------
    start : sequence of float, shape (3,)
        Where the leg starts, NED, m.
    target : sequence of float, shape (3,)
        Where it ends, NED, m.
    t0 : float
        When it starts, s (simulated time).
    speed : float
        Cruise speed, m/s (> 0).
    accel : float
        Acceleration and deceleration, m/s² (> 0).
    yaw : float
        Heading to hold, rad (NaN: the current one).
    """

    start: Sequence[float]
    target: Sequence[float]
    t0: float
    speed: float
    accel: float
    yaw: float = math.nan

    def __post_init__(self) -> None:
        dn, de = self.target[0] - self.start[0], self.target[1] - self.start[1]
        self.length = math.hypot(dn, de)
        self._dir = (dn / self.length, de / self.length) if self.length > 1e-9 else (0.0, 0.0)
        v, a = self.speed, self.accel
        if v * v / a > self.length:  # no cruise: accelerate to the middle, then stop
            v = math.sqrt(a * self.length)
        self._v, self._ta = v, v / a
        self._tc = (self.length - v * self._ta) / v if v > 0 else 0.0
        self.duration = 2.0 * self._ta + self._tc

    def _along(self, t: float) -> tuple[float, float, float]:
        """Distance along the leg, speed and acceleration at ``t`` s after its start."""
        a, v, ta, tc, total = self.accel, self._v, self._ta, self._tc, self.duration
        if t <= 0.0:
            return 0.0, 0.0, 0.0
        if t < ta:
            return 0.5 * a * t * t, a * t, a
        if t < ta + tc:
            return 0.5 * v * ta + v * (t - ta), v, 0.0
        if t < total:
            rest = total - t
            return self.length - 0.5 * a * rest * rest, a * rest, -a
        return self.length, 0.0, 0.0

    def done(self, t: float) -> bool:
        """The setpoint has arrived at the target by ``t`` (simulated time, s).

        Parameters
        ----------
        t : float
            Simulated time, s.

        Returns
        -------
        bool
            True once ``t`` is at least :attr:`duration` s after :attr:`t0`.
        """
        return t - self.t0 >= self.duration

    def setpoint(self, t: float) -> Setpoint:
        """The setpoint at ``t`` (simulated time, s).

        Parameters
        ----------
        t : float
            Simulated time, s.

        Returns
        -------
        Setpoint
            Position along the leg (the target's altitude), the leg's velocity and acceleration
            as feed-forward.
        """
        s, v, a = self._along(t - self.t0)
        (n0, e0), (dn, de) = self.start[:2], self._dir
        return Setpoint(position=(n0 + s * dn, e0 + s * de, float(self.target[2])),
                        velocity=(v * dn, v * de, math.nan),
                        acceleration=(a * dn, a * de, math.nan), yaw=self.yaw)
