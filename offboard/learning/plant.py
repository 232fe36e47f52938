"""The learning problem's plant: the slung-load system and the controller's dynamic extension.

The plant is integrated in Newton–Euler coordinates, which need no trigonometric function per
evaluation (what makes thousands of environments per call cheap)::

    0-2   p       load position, m (NED)
    3-5   v       load velocity, m/s
    6-8   q       cable direction, vehicle to load (unit vector)
    9-11  q_dot   its rate, 1/s
    12-15 quat    attitude quaternion (w, x, y, z), body (FRD) to NED
    16-18 omega   body rates, rad/s (FRD)
    19-22 xi      the dynamic extension's states (thesis 3.8, i = 4)

Physics as the thesis' model (2.17): a rigid-body vehicle with thrust ``-ubar R e3`` and
torque tau, a point load on a massless taut cable of length L, gravity g e3, and a constant
disturbance force d_q on the vehicle (N, NED, as in (2.3b)). With the cable tension T,
``m_p v' = m_p g e3 - T q`` and ``m_q a_q = -ubar R e3 + m_q g e3 + T q + d_q``; the
constraint |p - p_bar| = L gives
``T = m_p (ubar q.Re3 - d_q.q + m_q L |q_dot|^2) / (m_q + m_p)`` and ``q'' = (v' - a_q) / L``.
The extended plant (input vbar = [xi_4', tau]) has the integrator chain xi_1' = xi_2,
xi_2' = xi_3, xi_3' = xi_4, xi_4' = vbar_1, and the thrust of the DEA's extension (3.5) with
the plant's parameters: xi_1 is the load's vertical acceleration,
``ubar = ((m_q + m_p)(g - xi_1) / q_3 - m_q L |q_dot|^2) / (q . R e3)`` (without d_q: the
extension does not know the disturbance, so with one xi_1 is not the load's acceleration). The
direct plant (input u = [ubar, tau]) leaves xi unused. The plant as flown maps xi_1 to ubar with
the controller's (nominal) parameters instead.

One RK4 substep, with q, q_dot and the quaternion projected back onto their constraints
(|q| = 1, q . q_dot = 0, |quat| = 1) after it, is one compiled function
(:func:`substep_expressions`); :func:`plant_state` and :func:`thesis_state` map between these
coordinates and the thesis' (2.17) state.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import symengine as se

from offboard.control.model import PARAM_NAMES, STATE_NAMES

STATE_SIZE = 23
P, V, Q, QD, QUAT, OMEGA, XI = (slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12),
                                slice(12, 16), slice(16, 19), slice(19, 23))
_NAMES = ("p1 p2 p3 v1 v2 v3 q1 q2 q3 dq1 dq2 dq3 qw qx qy qz omega1 omega2 omega3 "
          "xi1 xi2 xi3 xi4").split()


def state_symbols() -> list[Any]:
    """Return the symbols of the plant state, in the order of the module's layout.

    p, v, omega and xi have the names of the thesis' state and the DEA's compensator states.

    Returns
    -------
    list of symengine.Symbol, length 23
        The plant state.
    """
    return [se.Symbol(n) for n in _NAMES]


def parameter_symbols(prefix: str = "") -> list[Any]:
    """Return parameter symbols (:data:`~offboard.control.model.PARAM_NAMES`).

    Parameters
    ----------
    prefix : str
        Put before each name (the law's own parameters have none).

    Returns
    -------
    list of symengine.Symbol, length 7
        m_q, m_p, L, J1, J2, J3, g.
    """
    return [se.Symbol(prefix + n) for n in PARAM_NAMES]


def rotation(quat: list[Any]) -> list[list[Any]]:
    """Build the rotation matrix (body to NED) of a unit quaternion.

    Parameters
    ----------
    quat : list, length 4
        (w, x, y, z), numbers or expressions.

    Returns
    -------
    list of list, shape (3, 3)
        R.
    """
    w, x, y, z = quat
    return [[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]]


def _thrust(s: list[Any], p: list[Any]) -> Any:
    """ubar of the DEA's extension: the load's vertical acceleration xi_1 under parameters p."""
    m_q, m_p, L, g = p[0], p[1], p[2], p[6]
    q, qd = s[Q], s[QD]
    R = rotation(s[QUAT])
    qb = q[0] * R[0][2] + q[1] * R[1][2] + q[2] * R[2][2]
    K = qd[0] ** 2 + qd[1] ** 2 + qd[2] ** 2
    return ((m_q + m_p) * (g - s[XI][0]) / q[2] - m_q * L * K) / qb


def field_expressions(s: list[Any], w: list[Any], p: list[Any], extended: bool,
                      extension: list[Any] | None = None,
                      d: list[Any] | None = None) -> list[Any]:
    """Build the plant's time derivative.

    Parameters
    ----------
    s : list, length 23
        The state (expressions allowed: RK4 stages).
    w : list, length 4
        The input: vbar = [xi_4', tau] (``extended``) or u = [ubar, tau].
    p : list, length 7
        The parameters [m_q, m_p, L, J1, J2, J3, g].
    extended : bool
        The plant with the dynamic extension (else the direct one).
    extension : list, length 7, optional
        The parameters of the extension's thrust (default ``p``: the true extension).
    d : list, length 3, optional
        The disturbance force d_q on the vehicle, N (NED); default none.

    Returns
    -------
    list of symengine.Basic, length 23
        ds/dt.
    """
    m_q, m_p, L, J1, J2, J3, g = p
    d = [se.Integer(0)] * 3 if d is None else d
    q, qd, quat, om, xi = s[Q], s[QD], s[QUAT], s[OMEGA], s[XI]
    R = rotation(quat)
    b = [R[0][2], R[1][2], R[2][2]]  # thrust axis R e3
    qb = q[0] * b[0] + q[1] * b[1] + q[2] * b[2]
    K = qd[0] ** 2 + qd[1] ** 2 + qd[2] ** 2
    M = m_q + m_p
    ubar = _thrust(s, p if extension is None else extension) if extended else w[0]
    dq = d[0] * q[0] + d[1] * q[1] + d[2] * q[2]
    T = m_p * (ubar * qb - dq + m_q * L * K) / M
    acc_p = [-T / m_p * q[i] + (g if i == 2 else 0) for i in range(3)]
    acc_q = [(-ubar * b[i] + T * q[i] + d[i]) / m_q + (g if i == 2 else 0) for i in range(3)]
    qdd = [(acc_p[i] - acc_q[i]) / L for i in range(3)]
    qw, qx, qy, qz = quat
    o1, o2, o3 = om
    dquat = [-(qx * o1 + qy * o2 + qz * o3) / 2, (qw * o1 + qy * o3 - qz * o2) / 2,
             (qw * o2 + qz * o1 - qx * o3) / 2, (qw * o3 + qx * o2 - qy * o1) / 2]
    t1, t2, t3 = w[1:]
    domega = [(t1 - (J3 - J2) * o2 * o3) / J1, (t2 - (J1 - J3) * o3 * o1) / J2,
              (t3 - (J2 - J1) * o1 * o2) / J3]
    dxi = [xi[1], xi[2], xi[3], w[0]] if extended else [se.Integer(0)] * 4
    return [*s[V], *acc_p, *qd, *qdd, *dquat, *domega, *dxi]


def tension_expression(s: list[Any], w: list[Any], p: list[Any], extended: bool,
                       extension: list[Any] | None = None, d: list[Any] | None = None) -> Any:
    """Build the cable tension T (N) of the state; T < 0 means the cable would go slack.

    Parameters
    ----------
    s, w, p, extended, extension, d
        As for :func:`field_expressions`.

    Returns
    -------
    symengine.Basic
        T.
    """
    m_q, m_p, L, _, _, _, g = p
    q, qd = s[Q], s[QD]
    dq = se.Integer(0) if d is None else d[0] * q[0] + d[1] * q[1] + d[2] * q[2]
    if extended and extension is None:
        return m_p * (g - s[XI][0]) / q[2] - m_p * dq / (m_q + m_p)
    ubar = _thrust(s, extension) if extended else w[0]
    R = rotation(s[QUAT])
    qb = q[0] * R[0][2] + q[1] * R[1][2] + q[2] * R[2][2]
    K = qd[0] ** 2 + qd[1] ** 2 + qd[2] ** 2
    return m_p * (ubar * qb - dq + m_q * L * K) / (m_q + m_p)


def _project(s: list[Any]) -> list[Any]:
    """The state with q, q_dot and the quaternion put back onto their constraints."""
    q, qd, quat = s[Q], s[QD], s[QUAT]
    nq = se.sqrt(q[0] ** 2 + q[1] ** 2 + q[2] ** 2)
    q = [v / nq for v in q]
    radial = q[0] * qd[0] + q[1] * qd[1] + q[2] * qd[2]
    qd = [v - radial * c for v, c in zip(qd, q, strict=True)]
    nquat = se.sqrt(sum((v * v for v in quat), se.Integer(0)))
    return [*s[P], *s[V], *q, *qd, *(v / nquat for v in quat), *s[OMEGA], *s[XI]]


def substep_expressions(s: list[Any], w: list[Any], p: list[Any], h: Any,
                        extended: bool, extension: list[Any] | None = None,
                        d: list[Any] | None = None) -> list[Any]:
    """Build one RK4 substep of the plant with the input held, and the tension at its start.

    Parameters
    ----------
    s : list of symengine.Symbol, length 23
        The state.
    w : list of symengine.Symbol, length 4
        The input: vbar (``extended``) or u.
    p : list of symengine.Symbol, length 7
        The parameters.
    h : symengine.Symbol
        The substep, s.
    extended : bool
        The plant with the dynamic extension or the direct one.
    extension : list of symengine.Symbol, length 7, optional
        As for :func:`field_expressions`.
    d : list of symengine.Symbol, length 3, optional
        The disturbance force on the vehicle (N, NED), held.

    Returns
    -------
    list of symengine.Basic, length 24
        [state after the substep (23), T at its start (N)].
    """
    def f(state: list[Any]) -> list[Any]:
        return field_expressions(state, w, p, extended, extension, d)

    k1 = f(s)
    k2 = f([a + h / 2 * k for a, k in zip(s, k1, strict=True)])
    k3 = f([a + h / 2 * k for a, k in zip(s, k2, strict=True)])
    k4 = f([a + h * k for a, k in zip(s, k3, strict=True)])
    new = [a + h / 6 * (b1 + 2 * b2 + 2 * b3 + b4)
           for a, b1, b2, b3, b4 in zip(s, k1, k2, k3, k4, strict=True)]
    return [*_project(new), tension_expression(s, w, p, extended, extension, d)]


def thesis_replacements(s: list[Any]) -> dict[Any, Any]:
    """Express the thesis' state (2.17) in the plant state, without trigonometric functions.

    sin and cos (and tan) of the angles come from q and R: q = [s_b, -s_a c_b, c_a c_b],
    R e1 = c_t [c_y, s_y, .], the third row of R = [-s_t, c_t s_f, c_t c_f]; the angle rates
    from q_dot. The bare angles are not replaced (only psi appears bare in the law, as the
    output itself).

    Parameters
    ----------
    s : list of symengine.Symbol, length 23
        The plant state (:func:`state_symbols`).

    Returns
    -------
    dict
        {sin(alpha): ..., cos(alpha): ..., tan(beta): ..., gamma_alpha: ..., ...} for the
        thesis' symbols (:data:`~offboard.control.model.STATE_NAMES`).
    """
    th = {n: se.Symbol(n) for n in STATE_NAMES}
    q1, q2, q3 = s[Q]
    w1, w2, w3 = s[QD]
    R = rotation(s[QUAT])
    cb = se.sqrt(q2 * q2 + q3 * q3)
    sa, ca, sb = -q2 / cb, q3 / cb, q1
    ct = se.sqrt(R[0][0] ** 2 + R[1][0] ** 2)
    st, sf, cf = -R[2][0], R[2][1] / ct, R[2][2] / ct
    sy, cy = R[1][0] / ct, R[0][0] / ct
    out = {}
    for name, sin, cos in (("alpha", sa, ca), ("beta", sb, cb), ("phi", sf, cf),
                           ("theta", st, ct), ("psi", sy, cy)):
        out[se.sin(th[name])] = sin
        out[se.cos(th[name])] = cos
        out[se.tan(th[name])] = sin / cos
    out[th["gamma_beta"]] = w1 / cb
    out[th["gamma_alpha"]] = (-ca * w2 - sa * w3) / cb
    return out


def thesis_angles(s: list[Any]) -> list[Any]:
    """Build alpha, beta, phi, theta, psi (rad) of the plant state (psi in (-pi, pi]).

    Parameters
    ----------
    s : list of symengine.Symbol, length 23
        The plant state.

    Returns
    -------
    list of symengine.Basic, length 5
        The angles of the thesis' state.
    """
    q1, q2, q3 = s[Q]
    R = rotation(s[QUAT])
    cb = se.sqrt(q2 * q2 + q3 * q3)
    ct = se.sqrt(R[0][0] ** 2 + R[1][0] ** 2)
    return [se.atan2(-q2, q3), se.atan2(q1, cb), se.atan2(R[2][1], R[2][2]),
            se.atan2(-R[2][0], ct), se.atan2(R[1][0], R[0][0])]


def reference_states(ref: np.ndarray, g: float) -> np.ndarray:
    """Thesis states (2.17) with compensator states that agree with a reference to its jerk.

    The load at the reference's position and velocity; the cable along the tension the
    reference's acceleration needs, q = n / |n| with n = g e3 - p_d'', and turning with its
    jerk; the thrust axis along the cable (the vehicle's acceleration taken as the load's),
    heading psi_d, no body rates; xi the reference's vertical acceleration and its next three
    derivatives.

    Parameters
    ----------
    ref : ndarray, shape (N, 4, 7)
        y_d^(k) of (p1, p2, p3, psi), k = 0..6.
    g : float
        Gravity, m/s^2.

    Returns
    -------
    ndarray, shape (N, 20)
        The states.
    """
    n = -ref[:, :3, 2]
    n[:, 2] += g
    norm = np.linalg.norm(n, axis=1)
    q = n / norm[:, None]
    nd = -ref[:, :3, 3]
    qd = (nd - np.einsum("ni,ni->n", q, nd)[:, None] * q) / norm[:, None]
    cb = np.hypot(q[:, 1], q[:, 2])
    sa, ca = -q[:, 1] / cb, q[:, 2] / cb
    psi = ref[:, 3, 0]
    cy, sy = np.cos(psi), np.sin(psi)
    r1, r2 = cy * q[:, 0] + sy * q[:, 1], -sy * q[:, 0] + cy * q[:, 1]  # q in the heading frame
    x = np.zeros((ref.shape[0], 20))
    x[:, 0:3] = ref[:, :3, 0]
    x[:, 3] = np.arctan2(-q[:, 1], q[:, 2])
    x[:, 4] = np.arctan2(q[:, 0], cb)
    x[:, 5] = np.arctan2(-r2, np.hypot(r1, q[:, 2]))
    x[:, 6] = np.arctan2(r1, q[:, 2])
    x[:, 7] = psi
    x[:, 8:11] = ref[:, :3, 1]
    x[:, 11] = (-ca * qd[:, 1] - sa * qd[:, 2]) / cb
    x[:, 12] = qd[:, 0] / cb
    x[:, 16:20] = ref[:, 2, 2:6]
    return x


def plant_state(x: np.ndarray) -> np.ndarray:
    """Map thesis states (2.17), with compensator states, to plant states.

    Parameters
    ----------
    x : ndarray, shape (N, 20) or (20,)
        [p, alpha, beta, phi, theta, psi, v, gamma_alpha, gamma_beta, omega, xi].

    Returns
    -------
    ndarray, shape (N, 23) or (23,)
        The plant states.
    """
    x = np.asarray(x, dtype=float)
    flat = x.ndim == 1
    x = np.atleast_2d(x)
    a, b, f, t, y = (x[:, i] for i in range(3, 8))
    da, db = x[:, 11], x[:, 12]
    sa, ca, sb, cb = np.sin(a), np.cos(a), np.sin(b), np.cos(b)
    q = np.stack([sb, -sa * cb, ca * cb], axis=1)
    qd = np.stack([cb * db, -ca * cb * da + sa * sb * db, -sa * cb * da - ca * sb * db], axis=1)
    cf, sf, ct, st, cy, sy = (np.cos(f / 2), np.sin(f / 2), np.cos(t / 2), np.sin(t / 2),
                              np.cos(y / 2), np.sin(y / 2))
    quat = np.stack([cf * ct * cy + sf * st * sy, sf * ct * cy - cf * st * sy,
                     cf * st * cy + sf * ct * sy, cf * ct * sy - sf * st * cy], axis=1)
    s = np.concatenate([x[:, 0:3], x[:, 8:11], q, qd, quat, x[:, 13:16], x[:, 16:20]], axis=1)
    return s[0] if flat else s


def thesis_state(s: np.ndarray) -> np.ndarray:
    """Map plant states to thesis states (2.17) with compensator states.

    Parameters
    ----------
    s : ndarray, shape (N, 23) or (23,)
        Plant states.

    Returns
    -------
    ndarray, shape (N, 20) or (20,)
        [p, alpha, beta, phi, theta, psi, v, gamma_alpha, gamma_beta, omega, xi] (psi in
        (-pi, pi]).
    """
    s = np.asarray(s, dtype=float)
    flat = s.ndim == 1
    s = np.atleast_2d(s)
    q1, q2, q3 = s[:, 6], s[:, 7], s[:, 8]
    w1, w2, w3 = s[:, 9], s[:, 10], s[:, 11]
    R = np.array(rotation(list(s[:, QUAT].T)))  # (3, 3, N)
    cb = np.hypot(q2, q3)
    sa, ca = -q2 / cb, q3 / cb
    angles = [np.arctan2(-q2, q3), np.arctan2(q1, cb), np.arctan2(R[2, 1], R[2, 2]),
              np.arctan2(-R[2, 0], np.hypot(R[0, 0], R[1, 0])), np.arctan2(R[1, 0], R[0, 0])]
    rates = [(-ca * w2 - sa * w3) / cb, w1 / cb]
    x = np.column_stack([s[:, P], *angles, s[:, V], *rates, s[:, OMEGA], s[:, XI]])
    return x[0] if flat else x


__all__ = ["STATE_SIZE", "field_expressions", "parameter_symbols", "plant_state",
           "reference_states", "rotation", "state_symbols", "substep_expressions",
           "tension_expression", "thesis_angles", "thesis_replacements", "thesis_state"]
