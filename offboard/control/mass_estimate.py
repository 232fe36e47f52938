"""An online estimate of the vehicle's mass from the thrust it commands and the motion it sees.

The slung-load system's momentum balance (thesis 2.3, both bodies, taut cable) is linear in the
vehicle's mass m_q; over one control period of length h, with the thrust ubar held,

    m_q (dv_q - g e3 h) = -ubar h (R e3)_mean - m_p (dv_p - g e3 h)         (NED, e3 down)

with dv_q, dv_p the changes of the vehicle's and the load's velocities (the vehicle's from the
load's and the cable's, v_q = v_p - L q'; (R e3)_mean the mean of the period's two ends). No
acceleration is differentiated. Both sides, divided by h, pass through the same first-order
filter (time constant T_f), and m_q is their least-squares ratio with exponential forgetting
(memory T_m), started from the nominal value with the weight of ``prior_s`` seconds of
hover. It is the slung-load form of PX4's hover-thrust estimator (``MPC_USE_HTE``): a thrust
that is off by a mass error reads as an acceleration the model did not predict.

What it assumes: the load's mass and the cable length are the model's; the cable is taut (the
vehicle's velocity is taken from the load's and the cable's); the thrust that acts is the one
commanded (a thrust-scale error reads as a mass error, as in PX4's estimator); no external force
(a constant vertical force reads as weight). The estimate is kept within ``bounds`` of the
nominal mass, and a state or command that is not finite leaves it as it was.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field


def _cable_and_thrust_axis(x: Sequence[float]) -> tuple[list[float], list[float], list[float]]:
    """Return q, dq/dt and R e3 at the thesis state x (16,)."""
    alpha, beta, phi, theta, psi = x[3:8]
    da, db = x[11], x[12]
    ca, sa, cb, sb = math.cos(alpha), math.sin(alpha), math.cos(beta), math.sin(beta)
    cp, sp_, ct, st = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta)
    cy, sy = math.cos(psi), math.sin(psi)
    q = [sb, -sa * cb, ca * cb]
    dq = [cb * db, -ca * cb * da + sa * sb * db, -sa * cb * da - ca * sb * db]
    re3 = [cp * st * cy + sp_ * sy, cp * st * sy - sp_ * cy, cp * ct]
    return q, dq, re3


@dataclass
class MassEstimator:
    """Filtered least-squares estimate of the vehicle's mass m_q.

    Parameters
    ----------
    m_q : float
        The nominal (initial) vehicle mass, kg.
    m_p : float
        The load's mass, kg.
    L : float
        The cable length, m.
    g : float
        Gravity, m/s^2.
    filter_s : float
        T_f, the time constant of the filter both sides pass through, s.
    memory_s : float
        T_m, the time constant of the forgetting, s.
    prior_s : float
        The weight of the nominal value, in seconds of hover.
    bounds : (float, float)
        The estimate is kept within these factors of the nominal mass.

    Attributes
    ----------
    m_hat : float
        The estimate, kg.

    Examples
    --------
    >>> import numpy as np
    >>> est = MassEstimator(m_q=1.6, m_p=0.16, L=1.0, g=9.81)
    >>> x = np.zeros(16)                       # hanging at rest
    >>> for _ in range(1000):                  # 4 s at 250 Hz of a thrust that holds 2.0 + 0.16 kg
    ...     m = est.update(0.004, x, (2.16 * 9.81, 0.0, 0.0, 0.0))
    >>> round(m, 2)
    2.0
    """

    m_q: float
    m_p: float
    L: float
    g: float
    filter_s: float = 0.05
    memory_s: float = 0.3
    prior_s: float = 0.01
    bounds: tuple[float, float] = (0.5, 2.0)
    m_hat: float = field(init=False)

    def __post_init__(self) -> None:
        """Check the time constants and start at the nominal mass."""
        if not (self.filter_s > 0 and self.memory_s > 0 and self.prior_s >= 0):
            raise ValueError("mass estimate: filter_s and memory_s must be > 0, prior_s >= 0")
        self.reset()

    def reset(self) -> None:
        """Forget what was seen: the estimate is the nominal mass again."""
        self.m_hat = float(self.m_q)
        self._last: tuple[list[float], list[float], list[float]] | None = None
        self._phi = [0.0] * 3  # filtered regressor and right-hand side
        self._y = [0.0] * 3
        w = self.prior_s * self.g * self.g
        self._s_pp, self._s_py = w, w * self.m_q

    def update(self, dt: float, x: Sequence[float], u: Sequence[float]) -> float:
        """Take one measurement and the command that acted since the previous one.

        Parameters
        ----------
        dt : float
            Time since the previous call, s (0 for the first).
        x : sequence of float, shape (16,)
            The thesis state now.
        u : sequence of float, shape (4,)
            The command [ubar (N), tau (N m)] held since the previous call.

        Returns
        -------
        float
            The estimate m_hat, kg (the previous one where x or u is not finite).
        """
        if not (all(map(math.isfinite, x)) and all(map(math.isfinite, u))):
            return self.m_hat
        _, dq, re3 = _cable_and_thrust_axis(x)
        vp = [float(v) for v in x[8:11]]
        vq = [v - self.L * d for v, d in zip(vp, dq, strict=True)]
        last, self._last = self._last, (vq, vp, re3)
        if last is None or not dt > 0:
            return self.m_hat
        vq0, vp0, re30 = last
        # the balance over the step, in momentum: m_q phi = y (the thrust axis trapezoidal)
        gdt = self.g * dt
        phi = [a - b for a, b in zip(vq, vq0, strict=True)]
        y = [-0.5 * float(u[0]) * dt * (a + b) - self.m_p * (c - d)
             for a, b, c, d in zip(re3, re30, vp, vp0, strict=True)]
        phi[2] -= gdt
        y[2] += self.m_p * gdt
        # both through the same filter (mean rate over about filter_s), then weighted least squares
        k = min(dt / self.filter_s, 1.0)
        self._phi = [b + k * (a / dt - b) for a, b in zip(phi, self._phi, strict=True)]
        self._y = [b + k * (a / dt - b) for a, b in zip(y, self._y, strict=True)]
        lam = math.exp(-dt / self.memory_s)
        self._s_pp = lam * self._s_pp + dt * sum(p * p for p in self._phi)
        self._s_py = lam * self._s_py + dt * sum(p * v for p, v in zip(self._phi, self._y,
                                                                       strict=True))
        lo, hi = self.bounds
        self.m_hat = min(max(self._s_py / self._s_pp, lo * self.m_q), hi * self.m_q)
        return self.m_hat


__all__ = ["MassEstimator"]
