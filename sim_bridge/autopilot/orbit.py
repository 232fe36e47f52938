"""MAV_CMD_DO_ORBIT as PX4 1.18 flies it (``FlightTaskOrbit``), a mixin of ``Autopilot``.

DO_ORBIT is accepted in every state and switches to PX4's Orbit mode, which PX4 reports as a
Position sub mode: HEARTBEAT ``custom_mode`` main 3 (POSCTL), sub 1 (``POSCTL_ORBIT``),
``base_mode`` CUSTOM_MODE and STABILIZE. On the ground the motors idle, as in Hold; in the air
the vehicle circles the centre:

* param1 radius, m, its sign the direction (positive clockwise seen from above), clamped to
  [1, ``MC_ORBIT_RAD_MAX``]; param2 tangential speed, m/s, at most 10 and at most
  √(2 m/s² · radius) (PX4's centripetal limit); param3 yaw behaviour (MAVLink
  ORBIT_YAW_BEHAVIOUR: 0 front to the centre, 1 the heading at the command, 2 uncontrolled and
  4 RC-controlled, which without RC hold that heading too, 3 front tangent to the circle);
  params 5, 6 the centre's latitude and longitude (COMMAND_INT: degE7, INT32_MAX unset), param 7
  its altitude above mean sea level. A NaN (unset) value keeps the one before; entering Orbit
  starts from a 1 m radius at 1 m/s around the vehicle's position at its altitude, with the yaw
  behaviour ``MC_ORBIT_YAW_MOD``.
* Off the circle (more than 1 m from its radius or ``NAV_MC_ALT_RAD`` from its altitude) the
  vehicle first flies a :class:`~sim_bridge.autopilot.legs.Leg` to the circle's nearest point at
  ``MPC_XY_CRUISE``, facing the centre; on it, the setpoint is PX4's: the tangential velocity
  plus the radial error as a velocity towards the circle, the centripetal acceleration as
  feed-forward, and the yaw of the behaviour (with the yaw rate ``v / r`` as feed-forward).

Extends ``ModeMachine._enter`` and ``ModeMachine._setpoint`` through ``super()``, so
``Autopilot`` lists it before ``ModeMachine``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mavwire.px4 import MAIN_POSCTL
from sim_bridge.autopilot.legs import Leg, local_down, local_from_global
from sim_bridge.autopilot.replies import ACCEPTED
from sim_bridge.autopilot.state import AutopilotState
from sim_bridge.px4_control import Setpoint

SUB_ORBIT = 1  # PX4_CUSTOM_SUB_MODE_POSCTL_ORBIT
ORBIT = (MAIN_POSCTL, SUB_ORBIT)
NAV_STATE_ORBIT = 21  # vehicle_status.nav_state

RADIUS_MIN_M = 1.0
SPEED_MAX = 10.0  # m/s
ACCEL_MAX = 2.0  # centripetal, m/s²
ON_CIRCLE_M = 1.0  # horizontal acceptance of the circle, m
_INT32_MAX = 2**31 - 1

YAW_TO_CENTRE, YAW_INITIAL, YAW_UNCONTROLLED, YAW_TANGENT, YAW_RC = range(5)


@dataclass
class OrbitState:
    """What an orbit flies: its centre, radius, signed speed and yaw behaviour.

    Parameters
    ----------
    centre : tuple of float, shape (3,)
        NED, m (down: the circle's altitude).
    radius : float
        m, > 0.
    speed : float
        Tangential speed, m/s; positive clockwise seen from above.
    yaw_behaviour : int
        ORBIT_YAW_BEHAVIOUR.
    initial_heading : float
        The heading when the orbit was commanded, rad.
    approach : Leg or None
        The leg to the circle's nearest point while the vehicle is not yet on the circle;
        None once on it.
    """

    centre: tuple[float, float, float]
    radius: float = RADIUS_MIN_M
    speed: float = 1.0
    yaw_behaviour: int = YAW_TO_CENTRE
    initial_heading: float = 0.0
    approach: Leg | None = None


def sanitize(radius: float, speed: float, radius_max: float) -> tuple[float, float]:
    """PX4's ``_sanitizeParams``: the radius clamped, the speed limited by ``SPEED_MAX`` and by
    the centripetal acceleration ``ACCEL_MAX``.

    Parameters
    ----------
    radius : float
        m.
    speed : float
        Signed tangential speed, m/s.
    radius_max : float
        ``MC_ORBIT_RAD_MAX``, m.

    Returns
    -------
    tuple of (float, float)
        The radius and the signed speed flown.
    """
    radius = min(max(radius, RADIUS_MIN_M), max(radius_max, RADIUS_MIN_M))
    speed = min(max(speed, -SPEED_MAX), SPEED_MAX)
    if speed * speed >= ACCEL_MAX * radius:
        speed = math.copysign(math.sqrt(ACCEL_MAX * radius), speed)
    return radius, speed


def circle_setpoint(orbit: OrbitState, pos: tuple[float, float, float],
                    yaw_now: float) -> Setpoint:
    """The setpoint on the circle, from the vehicle's position, as PX4's
    ``_generate_circle_setpoints`` and ``_generate_circle_yaw_setpoints``.

    Parameters
    ----------
    orbit : OrbitState
        The orbit.
    pos : tuple of float, shape (3,)
        The vehicle's position, NED, m.
    yaw_now : float
        Its heading, rad (unused unless the orbit has no heading of its own).

    Returns
    -------
    Setpoint
        Horizontal velocity and acceleration, the circle's altitude, the heading and yaw rate.
    """
    cn, ce, cd = orbit.centre
    dn, de = pos[0] - cn, pos[1] - ce
    dist = math.hypot(dn, de)
    un, ue = (dn / dist, de / dist) if dist > 1e-6 else (0.0, 0.0)
    v, r = orbit.speed, orbit.radius
    radial = r - dist
    vel = (-ue * v + radial * un, un * v + radial * ue, math.nan)
    acc = (-un * v * v / r, -ue * v * v / r, math.nan)
    yaw, rate = orbit.initial_heading, math.nan
    if orbit.yaw_behaviour == YAW_TANGENT:
        s = math.copysign(1.0, v)
        yaw, rate = math.atan2(s * dn, -s * de), v / r
    elif orbit.yaw_behaviour not in (YAW_INITIAL, YAW_UNCONTROLLED, YAW_RC):
        yaw, rate = math.atan2(-de, -dn), v / r
    if not math.isfinite(yaw):
        yaw = yaw_now
    return Setpoint(position=(math.nan, math.nan, cd), velocity=vel, acceleration=acc, yaw=yaw,
                    yaw_rate=rate)


class OrbitFlight(AutopilotState):
    """Orbit mode and DO_ORBIT (module docstring)."""

    def orbit(self, p: list[float], frame: int | None) -> int:
        """MAV_CMD_DO_ORBIT: Orbit mode with the command's parameters (module docstring).

        Parameters
        ----------
        p : list of float
            param1..param7; for COMMAND_INT (``frame`` given) params 5 and 6 are degE7.
        frame : int or None
            COMMAND_INT's frame; None for COMMAND_LONG.

        Returns
        -------
        int
            MAV_RESULT: ACCEPTED, as PX4 answers (on the ground too).
        """
        pos = tuple(float(c) for c in self.plant.vehicle_position())
        yaw = self._yaw()
        if self.mode != ORBIT or self._orbit is None:
            self._enter(ORBIT)
            self.failsafe = False
            self._orbit = OrbitState(centre=pos,
                                     yaw_behaviour=int(self.params["MC_ORBIT_YAW_MOD"].value))
        o = self._orbit
        radius, speed = o.radius, o.speed
        if math.isfinite(p[0]):
            radius, speed = abs(p[0]), abs(speed) if p[0] > 0 else -abs(speed)
        if math.isfinite(p[1]):
            speed = math.copysign(p[1], speed)
        o.radius, o.speed = sanitize(radius, speed, self.params["MC_ORBIT_RAD_MAX"].value)
        if math.isfinite(p[2]):
            o.yaw_behaviour = int(p[2])
        o.initial_heading = yaw
        lat, lon = p[4], p[5]
        if frame is not None:
            lat = math.nan if lat == _INT32_MAX else lat * 1e-7
            lon = math.nan if lon == _INT32_MAX else lon * 1e-7
        north, east, down = o.centre
        if math.isfinite(lat) and math.isfinite(lon):
            north, east = local_from_global(lat, lon)
        if math.isfinite(p[6]):
            down = local_down(p[6], False, float(self.home[2]))
        o.centre = (north, east, down)
        o.approach = None if self._on_circle(o, pos) else self._approach(o, pos)
        return ACCEPTED

    def _on_circle(self, o: OrbitState, pos: tuple[float, ...]) -> bool:
        """PX4's ``_is_position_on_circle``."""
        dist = math.hypot(pos[0] - o.centre[0], pos[1] - o.centre[1])
        return (abs(dist - o.radius) < ON_CIRCLE_M
                and abs(pos[2] - o.centre[2]) < self.params["NAV_MC_ALT_RAD"].value)

    def _approach(self, o: OrbitState, pos: tuple[float, ...]) -> Leg:
        """A leg to the circle's nearest point at its altitude, facing the centre."""
        cn, ce, cd = o.centre
        dn, de = cn - pos[0], ce - pos[1]
        dist = math.hypot(dn, de)
        un, ue = (dn / dist, de / dist) if dist > 1e-6 else (1.0, 0.0)
        target = (pos[0] + un * (dist - o.radius), pos[1] + ue * (dist - o.radius), cd)
        return Leg(pos, target, self.t, self.params["MPC_XY_CRUISE"].value,
                   self.params["MPC_ACC_HOR"].value, math.atan2(ue, un))

    def _enter(self, mode: tuple[int, int]) -> None:
        """As :meth:`ModeMachine._enter`; leaving Orbit forgets the orbit."""
        super()._enter(mode)
        if mode != ORBIT:
            self._orbit = None

    def _setpoint(self) -> Setpoint | None:
        """As :meth:`ModeMachine._setpoint`, with the orbit in Orbit mode (in the air)."""
        o = self._orbit
        if self.mode != ORBIT or o is None:
            return super()._setpoint()
        if self.landed:
            return None
        pos = tuple(float(c) for c in self.plant.vehicle_position())
        if o.approach is not None:
            if not (o.approach.done(self.t) and self._on_circle(o, pos)):
                return o.approach.setpoint(self.t)
            o.approach = None
        return circle_setpoint(o, pos, self._yaw())
