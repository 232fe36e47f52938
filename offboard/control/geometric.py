"""Geometric controller of Sreenath, Lee & Kumar (CDC 2013) for the slung load: the baseline.

Three nested loops, written for our NED world and FRD body (thrust ``ubar`` along -b3):

1. Load position: A = -k_x e_x - k_v e_v + m (a_d - g e3) + m_q L |q_dot|^2 q  (m = m_q + m_p);
   the desired cable direction (vehicle -> load) is q_c = -A / |A|.
2. Cable direction on S^2: e_q = q x (q x q_c), e_w = q_dot - (q_c x q_c_dot) x q,
   F = (A . q) q - F_pd - F_ff with F_pd = -k_q e_q - k_dq e_w and
   F_ff = m_q L (q . (q_c x q_c_dot)) (q x q_dot) + m_q L (q_c x q_c_ddot) x q.
   F is the desired thrust vector; ubar = F . (-R e3), saturated at 0.
3. Vehicle attitude on SO(3) (Lee, Leok & McClamroch 2010): b3c = -F / |F|; R_c has exactly the
   reference's ZYX yaw psi_d (b1c in the vertical plane of heading psi_d); e_R, e_W and
   tau = -k_r e_R - k_omega e_W + w x J w - J (w^ R^T R_c w_c - R^T R_c w_c_dot).

The paper's equations carry over to NED unchanged except for gravity (+g e3 here) and the thrust
vector (-ubar R e3): the load and cable dynamics have the same form (see ``docs/geometric.md``).

Simplification (documented there): q_c_dot, q_c_ddot and the attitude command's rate w_c and
its derivative are not differentiated analytically (that needs the load's jerk and snap, i.e. the
thrust's derivatives). q_c's derivatives are those of the reference's own cable direction q_d
(exact, from y_d's 3rd and 4th derivatives by differential flatness) plus those of the deviation
q_c - q_d from a critically damped second-order filter; w_c and its rate come from the same
filter on the finite-difference rate of R_c. The filters run at the controller's rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import linalg

from airframe import Body
from offboard.control.interface import ControlOutput, hover_output
from offboard.control.trajectory import Trajectory

E3 = np.array([0.0, 0.0, 1.0])
MIN_FORCE = 1e-3  # N: below this the thrust direction is undefined


@dataclass(frozen=True)
class GeometricGains:
    """Gains of the three loops (the paper's k_x, k_v, k_q, k_dq, k_r, k_omega) and the filter.

    Parameters
    ----------
    k_x, k_v : float
        Load position PD on the total mass, N/m and N s/m.
    k_q, k_dq : float
        Cable direction PD on m_q L, N/rad and N s/rad.
    k_r, k_omega : float
        Attitude PD, N m/rad and N m s/rad.
    filter_hz : float
        Natural frequency of the derivative filters, Hz.

    Raises
    ------
    ValueError
        When a value is not finite and > 0.
    """

    k_x: float = 3.73
    k_v: float = 2.49
    k_q: float = 40.0
    k_dq: float = 12.0
    k_r: float = 8.0
    k_omega: float = 0.8
    filter_hz: float = 2.0

    def __post_init__(self) -> None:
        """Check that every gain is finite and > 0."""
        for name, v in vars(self).items():
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"GeometricGains.{name} must be finite and > 0, got {v!r}")


def _hat(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Return a x b for 3-vectors (np.cross is slow on single vectors)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])  # fmt: skip


def _vee(S: np.ndarray) -> np.ndarray:
    return np.array([S[2, 1], S[0, 2], S[1, 0]])


def rotation_zyx(phi: float, theta: float, psi: float) -> np.ndarray:
    """Build the body (FRD) to world (NED) rotation R3(psi) R2(theta) R1(phi), thesis (2.2).

    Parameters
    ----------
    phi, theta, psi : float
        ZYX Euler angles (roll, pitch, yaw), rad.

    Returns
    -------
    ndarray, shape (3, 3)
        R.
    """
    cf, sf, ct, st, cp, sp = (math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta),
                              math.cos(psi), math.sin(psi))  # fmt: skip
    return np.array([
        [ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp],
        [ct * sp, sf * st * sp + cp * cf, cf * st * sp - sf * cp],
        [-st, sf * ct, cf * ct],
    ])  # fmt: skip


def cable(alpha: float, beta: float, d_alpha: float, d_beta: float) -> tuple[np.ndarray, ...]:
    """Compute the cable direction (vehicle -> load) and its rate.

    Parameters
    ----------
    alpha, beta : float
        Cable angles, rad.
    d_alpha, d_beta : float
        Their rates, rad/s.

    Returns
    -------
    q : ndarray, shape (3,)
        [sb, -sa cb, ca cb] (NED).
    dq : ndarray, shape (3,)
        dq/dt, 1/s.
    """
    sa, ca, sb, cb = math.sin(alpha), math.cos(alpha), math.sin(beta), math.cos(beta)
    q = np.array([sb, -sa * cb, ca * cb])
    dq = np.array([0.0, -ca * cb, -sa * cb]) * d_alpha + np.array([cb, sa * sb, -ca * sb]) * d_beta
    return q, dq


def rotation_log(R: np.ndarray) -> np.ndarray:
    """Compute the rotation vector of a rotation (vee of log R).

    Parameters
    ----------
    R : ndarray, shape (3, 3)
        Rotation with angle < pi.

    Returns
    -------
    ndarray, shape (3,)
        Rotation vector, rad.
    """
    c = min(1.0, max(-1.0, (float(np.trace(R)) - 1.0) / 2.0))
    angle = math.acos(c)
    scale = 0.5 if angle < 1e-6 else angle / (2.0 * math.sin(angle))
    return scale * _vee(R - R.T)


def attitude_command(b3c: np.ndarray, psi_d: float) -> np.ndarray | None:
    """Build the attitude command R_c from a third body axis and a ZYX yaw.

    Parameters
    ----------
    b3c : ndarray, shape (3,)
        Desired third body axis (unit, NED).
    psi_d : float
        Desired ZYX yaw, rad.

    Returns
    -------
    ndarray, shape (3, 3), or None
        R_c, or None when b3c is horizontal along the heading's normal (no such rotation).
    """
    n = np.array([-math.sin(psi_d), math.cos(psi_d), 0.0])
    b1 = _cross(n, b3c)
    nb1 = float(np.linalg.norm(b1))
    if nb1 < 1e-6:
        return None
    b1 /= nb1
    return np.column_stack([b1, _cross(b3c, b1), b3c])


class _SecondOrderFilter:
    """Critically damped z'' = w^2 (u - z) - 2 w z' on a 3-vector, exact zero-order-hold steps.

    Gives a smoothed signal z, its rate z' and acceleration z'' (the derivatives of u, lagged by
    about 2 / w).
    """

    def __init__(self, omega: float, dt: float) -> None:
        self._w = omega
        M = np.array([[0.0, 1.0, 0.0], [-omega**2, -2 * omega, omega**2], [0.0, 0.0, 0.0]])
        self._Phi = linalg.expm(M * dt)[:2, :]
        self.z = np.zeros((2, 3))

    def reset(self, u: np.ndarray) -> None:
        self.z = np.array([u, np.zeros(3)])

    def update(self, u: np.ndarray) -> None:
        self.z = self._Phi @ np.vstack([self.z, u])

    def outputs(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        z, dz = self.z
        return z, dz, self._w**2 * (u - z) - 2 * self._w * dz


class GeometricController:
    """Load-position / cable-direction / attitude controller with the controllers' interface.

    ``ctrl(t, x)`` takes the thesis state (16,) and returns a :class:`ControlOutput`; call
    :meth:`reset` first.

    Parameters
    ----------
    body : airframe.Body
        Parameters (Table 3.1 by default in :class:`Body`).
    trajectory : Trajectory
        y_d(t) (4, 7); uses derivatives 0..4 of p_d, psi_d itself.
    rate_hz : float
        The call rate the derivative filters are discretized for, Hz.
    gains : GeometricGains, optional
        Defaults tuned for the thesis' 3 s / 15 % spec (see docs/geometric.md).

    Raises
    ------
    ValueError
        When ``rate_hz`` is not finite and > 0.

    Examples
    --------
    >>> from airframe import Body
    >>> from offboard.control.trajectory import hold
    >>> ctrl = GeometricController(Body(), hold((0.0, 0.0, 0.0)))
    >>> x = np.zeros(16)  # thesis state: at rest at the target
    >>> ctrl.reset(0.0, x)
    >>> out = ctrl(0.0, x)
    >>> out.u.round(4), out.degraded  # hover thrust (m_q + m_p) g (N), no torque
    (array([17.2656,  0.    ,  0.    ,  0.    ]), False)
    """

    def __init__(self, body: Body, trajectory: Trajectory, rate_hz: float = 250.0,
                 gains: GeometricGains | None = None) -> None:  # fmt: skip
        if not (math.isfinite(rate_hz) and rate_hz > 0.0):
            raise ValueError(f"rate_hz must be finite and > 0, got {rate_hz!r}")
        self.body = body
        self.trajectory = trajectory
        self.rate_hz = float(rate_hz)
        self.gains = gains if gains is not None else GeometricGains()
        self._J = np.diag(body.J)
        dt = 1.0 / self.rate_hz
        omega = 2 * math.pi * self.gains.filter_hz
        self._qf = _SecondOrderFilter(omega, dt)
        self._wf = _SecondOrderFilter(omega, dt)
        self._t_last = -math.inf  # time of the last filter update, s
        self._Rc_last = np.eye(3)
        self._fresh = True  # the next call starts the filters

    def reset(self, t: float, x: np.ndarray) -> None:
        """Start at a time and state.

        The first call from then on sets the derivative filters at its commands, at rest.

        Parameters
        ----------
        t : float
            Time, s.
        x : ndarray, shape (16,)
            Thesis state.
        """
        self._t_last = float(t) - 1.0 / self.rate_hz
        self._fresh = True

    def _commands(self, t: float, x: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """(q_c, A) at (t, x), or None when A vanishes."""
        b, k = self.body, self.gains
        yd = self.trajectory(t)
        q, dq = cable(x[3], x[4], x[11], x[12])
        m = b.m_q + b.m_p
        A = (-k.k_x * (x[0:3] - yd[:3, 0]) - k.k_v * (x[8:11] - yd[:3, 1])
             + m * (yd[:3, 2] - b.g * E3) + b.m_q * b.L * float(dq @ dq) * q)  # fmt: skip
        nA = float(np.linalg.norm(A))
        if not nA > MIN_FORCE:
            return None
        return -A / nA, A

    def __call__(self, t: float, x: np.ndarray) -> ControlOutput:
        """Compute the command for the measured state.

        Parameters
        ----------
        t : float
            Time, s.
        x : ndarray, shape (16,)
            Thesis state.

        Returns
        -------
        ControlOutput
            [ubar (N), tau (N m)]; the hover command, flagged degraded, for a non-finite
            input or where no valid command exists.
        """
        x = np.asarray(x, dtype=float).reshape(16)
        t = float(t)
        if not (np.all(np.isfinite(x)) and math.isfinite(t)):
            return hover_output(self.body, "invalid state")
        with np.errstate(all="ignore"):
            u = self._law(t, x)
        if not np.all(np.isfinite(u.u)):
            return hover_output(self.body, "no valid command")
        return u

    def _reference_cable(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return the reference's cable direction q_d = u / |u|, u = g e3 - a_d, and its rates.

        Its two derivatives (3,) each come from the reference's jerk and snap (differential
        flatness).
        """
        yd = self.trajectory(t)
        u, du, ddu = self.body.g * E3 - yd[:3, 2], -yd[:3, 3], -yd[:3, 4]
        r = float(np.linalg.norm(u))
        n = u / r
        dr = float(n @ du)
        dn = (du - dr * n) / r
        ddr = float(dn @ du + n @ ddu)
        return n, dn, (ddu - 2.0 * dr * dn - ddr * n) / r

    def _law(self, t: float, x: np.ndarray) -> ControlOutput:
        b, k = self.body, self.gains
        cmd = self._commands(t, x)
        if cmd is None:
            return hover_output(self.body, "position command vanishes")
        qc, A = cmd
        # cable-direction loop
        q, dq = cable(x[3], x[4], x[11], x[12])
        step = t > self._t_last
        qd, dqd, ddqd = self._reference_cable(t)
        if self._fresh:
            self._qf.reset(qc - qd)
        elif step:
            self._qf.update(qc - qd)
        _, d_dev, dd_dev = self._qf.outputs(qc - qd)
        dqc, ddqc = dqd + d_dev, ddqd + dd_dev
        mL = b.m_q * b.L
        wc = _cross(qc, dqc)
        e_q = _cross(q, _cross(q, qc))
        e_w = dq - _cross(wc, q)
        F_pd = -k.k_q * e_q - k.k_dq * e_w
        F_ff = mL * float(q @ wc) * _cross(q, dq) + mL * _cross(_cross(qc, ddqc), q)
        F = float(A @ q) * q - F_pd - F_ff
        nF = float(np.linalg.norm(F))
        Rc = attitude_command(-F / nF, float(self.trajectory(t)[3, 0])) if nF > MIN_FORCE else None
        if Rc is None:
            return hover_output(self.body, "thrust direction undefined")
        # the attitude command's rate: finite difference of R_c, filtered
        if self._fresh:
            w_raw = np.zeros(3)
            self._wf.reset(w_raw)
        elif step:
            w_raw = rotation_log(self._Rc_last.T @ Rc) / (t - self._t_last)
            self._wf.update(w_raw)
        else:
            w_raw = self._wf.z[0]
        if step or self._fresh:
            self._Rc_last, self._t_last, self._fresh = Rc, t, False
        w_c, dw_c, _ = self._wf.outputs(w_raw)
        # attitude loop on SO(3)
        R = rotation_zyx(x[5], x[6], x[7])
        w = x[13:16]
        J = self._J
        RtRc = R.T @ Rc
        e_R = 0.5 * _vee(Rc.T @ R - R.T @ Rc)
        e_W = w - RtRc @ w_c
        tau = (-k.k_r * e_R - k.k_omega * e_W + _cross(w, J @ w)
               - J @ (_hat(w) @ RtRc @ w_c - RtRc @ dw_c))  # fmt: skip
        ubar = -float(F @ R[:, 2])
        if ubar < 0.0:
            return ControlOutput(np.array([0.0, *tau]), True, "thrust saturated at 0")
        return ControlOutput(np.array([ubar, *tau]))


# --------------------------------------------------------------------------- tuning
FAR, NEAR = (3.0, 3.0, 4.0), (1.0, 1.0, 2.0)  # the thesis' stabilization starts (m, NED)
SPEC_SETTLING, SPEC_OVERSHOOT = 3.0, 0.15  # 10 % settling time (s) and overshoot


def stabilization_metrics(gains: GeometricGains, p0: tuple[float, float, float],
                          body: Body | None = None,
                          duration: float = 12.0) -> list[tuple[float, float]]:  # fmt: skip
    """Measure the stabilization from rest at ``p0`` to y_d = 0.

    Simulated on the controller's own model (:class:`~offboard.control.interface.ModelPlant`).

    Parameters
    ----------
    gains : GeometricGains
        The gains.
    p0 : tuple of float, shape (3,)
        Initial load position, m, NED.
    body : airframe.Body, optional
        Parameters; default thesis Table 3.1.
    duration : float
        Simulated time, s.

    Returns
    -------
    list of tuple of float
        (10 % settling time s, overshoot fraction) per load axis.

    Raises
    ------
    ValueError
        When the simulation diverges (the plant state stops being finite).
    """
    from offboard.control.interface import ModelPlant, simulate, step_metrics
    from offboard.control.trajectory import hold

    body = body if body is not None else Body()
    x0 = np.zeros(16)
    x0[:3] = p0
    run = simulate(GeometricController(body, hold((0.0, 0.0, 0.0)), gains=gains),
                   ModelPlant(body), x0, duration)  # fmt: skip
    return [step_metrics(run.t, run.x[:, i]) for i in range(3)]


def spec_cost(metrics: list[tuple[float, float]]) -> float:
    """Sum the squared relative misses of the 3 s / 15 % spec over the axes.

    Parameters
    ----------
    metrics : list of tuple of float
        (settling time s, overshoot fraction) per axis, as :func:`stabilization_metrics`.

    Returns
    -------
    float
        The cost (0: the spec met exactly).
    """
    return sum(((ts - SPEC_SETTLING) / SPEC_SETTLING) ** 2
               + ((os - SPEC_OVERSHOOT) / SPEC_OVERSHOOT) ** 2 for ts, os in metrics)  # fmt: skip


def _outer(base: GeometricGains, kx: float, kv: float) -> GeometricGains:
    return GeometricGains(**{**vars(base), "k_x": float(kx), "k_v": float(kv)})


def _far_cost(gains: GeometricGains) -> float:
    try:
        return spec_cost(stabilization_metrics(gains, FAR))
    except ValueError:  # diverged
        return math.inf


def search_outer_gains(base: GeometricGains, k_x: np.ndarray, k_v: np.ndarray) -> GeometricGains:
    """Search the (k_x, k_v) that best meet the spec in the far case, inner loops fixed.

    The best point of the grid ``k_x`` x ``k_v``, refined by Nelder-Mead (40 evaluations).

    Parameters
    ----------
    base : GeometricGains
        The other gains.
    k_x : ndarray, shape (P,)
        Grid of k_x, N/m.
    k_v : ndarray, shape (Q,)
        Grid of k_v, N s/m.

    Returns
    -------
    GeometricGains
        ``base`` with the best k_x, k_v (rounded to 0.01).
    """
    from scipy.optimize import minimize

    grid = [(_far_cost(_outer(base, kx, kv)), kx, kv) for kx in k_x for kv in k_v]
    _, kx, kv = min(grid)
    res = minimize(lambda z: _far_cost(_outer(base, *z)) if min(z) > 0 else math.inf,
                   [kx, kv], method="Nelder-Mead", options={"maxfev": 40, "xatol": 0.01})
    return _outer(base, *np.round(res.x, 2))


def _report(gains: GeometricGains) -> None:
    print(gains)
    for name, p0 in (("stabilize-far", FAR), ("stabilize-near", NEAR)):
        m = stabilization_metrics(gains, p0)
        axes = ", ".join(f"p{i + 1}: {ts:.2f} s / {100 * os:.1f} %" for i, (ts, os) in enumerate(m))
        print(f"{name} p(0) = {p0}: 10 % settling / overshoot  {axes}")


def main(argv: list[str] | None = None) -> None:
    """Run ``python -m offboard.control.geometric [--search]``.

    Prints the default gains' figures, or a grid search over the outer-loop gains (k_x, k_v)
    for the 3 s / 15 % spec and the figures of its result.

    Parameters
    ----------
    argv : list of str, optional
        Command-line arguments; default ``sys.argv[1:]``.
    """
    import argparse

    ap = argparse.ArgumentParser(prog="python -m offboard.control.geometric",
                                 description="``python -m offboard.control.geometric "
                                 "[--search]``: the default gains' figures, or a grid search "
                                 "over the outer-loop gains (k_x, k_v) for the 3 s / 15 % spec "
                                 "and the figures of its result.")
    ap.add_argument("--search", action="store_true", help="grid-search k_x, k_v first")
    args = ap.parse_args(argv)
    gains = GeometricGains()
    if args.search:
        gains = search_outer_gains(gains, np.arange(1.0, 6.01, 0.5), np.arange(1.0, 5.01, 0.5))
    _report(gains)


if __name__ == "__main__":
    main()
