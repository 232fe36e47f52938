"""The cable's direction and rate from the load's own motion, for when the vehicle's position is
known only as well as a GPS-aided estimator knows it.

The thesis state needs the cable direction q (vehicle to load) and its rate q̇. From the
positions, q = (p − p̄)/‖p − p̄‖ (:mod:`offboard.flight.estimation`), which carries the whole
error of the vehicle's estimate p̄: against PX4 (EKF2 on GPS, a few cm) that is about 2° of
cable direction and 3 cm/s of relative velocity, and the law, whose load acceleration is
g·q to first order, turns 2° into 0.35 m/s² of false acceleration error.

A point-mass load on a taut massless cable feels only gravity, the cable's pull along −q and its
own drag: m_p a = m_p g e3 − T q − c_p v. So

    q = (g e3 − a − (c_p/m_p) v) / ‖g e3 − a − (c_p/m_p) v‖,

from the load's acceleration a alone, which a load tracker measures as well as it measures the
load (:class:`LoadCable`: a from successive load velocities, q̇ from successive directions; a
lag of half and one sample period). It is as good as the load's samples are smooth: the
simulator's load link is exact; a motion-capture system's noise would need filtering first,
which adds lag. It needs the cable taut and pulling (the tension above :data:`MIN_PULL` of the
load's weight) and the positions to put the load at least :data:`TAUT_RATIO` of the cable's
length from the vehicle (a load resting on the ground does not accelerate either); otherwise
the positions' estimate is used. Wind on the load (an unknown force) would tilt q by its share
of the tension.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from airframe import Body
from offboard.flight.estimation import Estimate, estimate_from_euler

MIN_PULL = 0.3  # the cable must pull with at least this fraction of the load's weight ...
TAUT_RATIO = 0.9  # ... and the positions put the load this far out (their error: a few cm)


class LoadCable:
    """Cable direction and rate from successive load samples (module docstring).

    Parameters
    ----------
    body : Body
        The vehicle and load (g, m_p, the load's drag c_p, L).
    """

    def __init__(self, body: Body) -> None:
        self.g, self.L = body.g, body.L
        self.drag = body.drag_p / body.m_p
        self._t = math.nan
        self._v: tuple[float, float, float] | None = None
        self._q: tuple[float, float, float] | None = None
        self._q_rate = (0.0, 0.0, 0.0)
        self._t_q = math.nan

    def update(self, t: float, v_load: Sequence[float]) -> None:
        """Take a load sample (one not newer than the last is ignored).

        Parameters
        ----------
        t : float
            Its time, s.
        v_load : sequence of 3 floats
            The load's velocity, m/s, NED.
        """
        if t <= self._t:  # False while none came (NaN)
            return
        v = (float(v_load[0]), float(v_load[1]), float(v_load[2]))
        if self._v is not None:
            dt = t - self._t
            a = [(v[i] - self._v[i]) / dt for i in range(3)]
            pull = [-a[0] - self.drag * v[0], -a[1] - self.drag * v[1],
                    self.g - a[2] - self.drag * v[2]]
            n = math.sqrt(pull[0] ** 2 + pull[1] ** 2 + pull[2] ** 2)
            if n > MIN_PULL * self.g:
                q = (pull[0] / n, pull[1] / n, pull[2] / n)
                if self._q is not None:
                    dq = t - self._t_q
                    self._q_rate = tuple((q[i] - self._q[i]) / dq for i in range(3))
                self._q, self._t_q = q, t
            else:
                self._q = None  # not pulling: no direction
        self._t, self._v = t, v

    def estimate(self, euler: Sequence[float], rates: Sequence[float],
                 p_vehicle: Sequence[float], v_vehicle: Sequence[float],
                 p_load: Sequence[float], v_load: Sequence[float]) -> Estimate:
        """The thesis state with the cable from the load's motion where it is known.

        Parameters
        ----------
        euler, rates, p_vehicle, v_vehicle, p_load, v_load
            As for :func:`offboard.flight.estimation.estimate_from_euler`.

        Returns
        -------
        Estimate
            Cable angles and rates from :meth:`update`'s direction and rate, the vehicle's
            attitude and rates as given, the distance ratio from the positions, not slack.
            The positions' estimate as it is while the cable is not pulling or the positions
            put the load within :data:`TAUT_RATIO` of the cable's length.
        """
        geo = estimate_from_euler(euler, rates, p_vehicle, v_vehicle, p_load, v_load, self.L)
        q = self._q
        if q is None or geo.cable_ratio < TAUT_RATIO:
            return geo
        L = self.L
        r = self._q_rate
        p_bar = [p_load[i] - L * q[i] for i in range(3)]
        v_bar = [v_load[i] - L * r[i] for i in range(3)]
        dyn = estimate_from_euler(euler, rates, p_bar, v_bar, p_load, v_load, L)
        return Estimate(dyn.values, geo.cable_ratio, False, dyn.singular, dyn.cable_angle)
