"""Gains for the linear error dynamics (3.15): pole placement from a time-domain spec, or LQR.

Each position channel is the integral-augmented chain z = [int e, e, e', ..., e^(r-1)] with
e^(r) = v - y_d^(r) = K z; yaw is the plain chain [e, e'] (thesis 3.12). The spec (10 %
settling time and overshoot) is about the response of e from an offset at rest (z(0) =
[0, e0, 0, ...]), as in the thesis' stabilization cases, so poles are placed numerically until
that response meets it, rather than by second-order dominant-pair formulas.
"""

from __future__ import annotations

import hashlib
import inspect
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from offboard.cache import cache_dir, load_pickle, store_pickle
from offboard.control.interface import step_metrics

MAX_POLE = 12.0  # rad/s, the fastest pole the spec search may place
# the modules whose code decides a design: a cached design is keyed on their source
_DESIGN_SOURCES = (__file__, inspect.getsourcefile(step_metrics))


def chain_matrices(order: int) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of the integrator chain of ``order`` states (Brunovsky form).

    Parameters
    ----------
    order : int
        Number of states of the chain.

    Returns
    -------
    A : numpy.ndarray
        State matrix (order, order): ones on the first superdiagonal, 1/s.
    B : numpy.ndarray
        Input matrix (order, 1): a one in the last row.
    """
    A = np.eye(order, k=1)
    B = np.zeros((order, 1))
    B[-1, 0] = 1.0
    return A, B


def gains_from_poles(poles: np.ndarray) -> np.ndarray:
    """Row K (order,) such that eig(A + B K) = poles for the integrator chain.

    Parameters
    ----------
    poles : numpy.ndarray
        Closed-loop poles (order,), rad/s, complex ones in conjugate pairs.

    Returns
    -------
    numpy.ndarray
        Gains K (order,) of the chain (Brunovsky form), K[i] in s^-(order - i).
    """
    coeffs = np.real(np.poly(poles))  # s^n + c1 s^(n-1) + ... + cn
    return -coeffs[1:][::-1]


def offset_response(K: np.ndarray, t: np.ndarray, integral: bool = True) -> np.ndarray:
    """e(t)/e0 of the closed chain from an offset at rest (integral state, if any, at 0).

    The state is carried from sample to sample by the closed loop's transition matrix
    exp(A_cl dt) (``scipy.linalg.expm``), which holds for any poles, repeated ones included.

    Parameters
    ----------
    K : numpy.ndarray
        Row gains (order,) of the chain, e^(r) = K z.
    t : numpy.ndarray
        Non-decreasing sample times (N,), s.
    integral : bool
        Whether z[0] is the integral of e (the offset then starts in z[1]).

    Returns
    -------
    numpy.ndarray
        e(t)/e0 at the sample times (N,).
    """
    from scipy.linalg import expm  # not at import: the cached law starts without scipy

    K = np.asarray(K, dtype=float)
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or np.any(np.diff(t) < 0.0):
        raise ValueError("offset_response: t must be a 1-D array of non-decreasing times")
    A, B = chain_matrices(K.size)
    Acl = A + B @ K[None, :]
    idx = 1 if integral else 0
    out = np.empty(t.size)
    if t.size == 0:
        return out
    z = expm(Acl * t[0])[:, idx]  # from the unit offset in z[idx]
    out[0] = z[idx]
    steps = np.diff(t)
    if steps.size and np.allclose(steps, steps[0], rtol=1e-9, atol=0.0):
        transitions = [expm(Acl * steps[0])] * steps.size  # evenly spaced: one matrix
    else:
        transitions = [expm(Acl * dt) for dt in steps]
    for k, phi in enumerate(transitions, start=1):
        z = phi @ z
        out[k] = z[idx]
    return out


@dataclass(frozen=True)
class ChannelDesign:
    """A placed channel: gains K, closed-loop poles, and the achieved offset-response spec.

    Attributes
    ----------
    K : numpy.ndarray
        Gains (order,) of the chain, e^(r) = K z; K[i] in s^-(order - i).
    poles : numpy.ndarray
        Closed-loop poles (order,), eig(A + B K), rad/s (complex).
    settling : float
        Achieved 10 % settling time of the offset response, s.
    overshoot : float
        Achieved overshoot of the offset response, a fraction of the offset.
    """

    K: np.ndarray
    poles: np.ndarray
    settling: float
    overshoot: float


def _poles(params: np.ndarray, order: int) -> np.ndarray:
    wn, zeta, spread, slow = params
    pair = wn * np.array([-zeta + 1j * np.sqrt(1 - zeta ** 2), -zeta - 1j * np.sqrt(1 - zeta ** 2)])
    n_real = order - 2
    reals = -wn * (1.0 + spread * np.arange(n_real))
    if n_real:
        reals[0] = -wn * slow  # the slowest real mode (the integral mode for position channels)
    return np.concatenate([pair, reals])


def design_channel(order: int, settling: float = 3.0, overshoot: float = 0.15,
                   integral: bool = True, slow_integral: float | None = None) -> ChannelDesign:
    """Place the poles of one chain so its offset response meets (settling, overshoot).

    The search takes seconds, so designs are cached on disk, keyed on the arguments and on the
    source of the modules that decide a design (this one and that of ``step_metrics``).

    Parameters
    ----------
    order : int
        States of the chain (7 for a position channel with its integral, 2 for yaw).
    settling : float
        10 % settling time of the offset response, s.
    overshoot : float
        Overshoot of the offset response, a fraction of the offset.
    integral : bool
        Whether the chain's first state is the integral of the error.
    slow_integral : float or None
        The slowest real pole as a fraction of the pair's natural frequency (a slow integral
        mode lowers overshoot); None lets the search choose it.

    Returns
    -------
    ChannelDesign
        Gains K (order,), closed-loop poles (order,) and the achieved settling and overshoot.
    """
    args = (order, float(settling), float(overshoot), bool(integral), slow_integral)
    sources = "".join(Path(f).read_text() for f in _DESIGN_SOURCES)
    key = hashlib.sha256((sources + repr(args)).encode()).hexdigest()[:16]
    path = cache_dir() / f"gains-{key}.pkl"
    design = load_pickle(path)
    if not isinstance(design, ChannelDesign):
        design = _search(*args)
        store_pickle(path, design)
    return design


def _search(order: int, settling: float, overshoot: float, integral: bool,
            slow_integral: float | None) -> ChannelDesign:
    from scipy import optimize  # only when a design is not cached
    t = np.linspace(0.0, 6.0 * settling, 3000)

    def cost(p: np.ndarray) -> float:
        wn, zeta, spread, slow = p
        # bounded search: fast poles would make the load out-accelerate gravity (thrust -> 0)
        if not (0.05 < zeta < 0.99 and 0.1 < wn < 10.0 and 0.05 <= spread <= 1.0
                and 0.02 < slow < 3 and wn * (1 + spread * (order - 3)) <= MAX_POLE):
            return 1e6
        K = gains_from_poles(_poles(p, order))
        ts, os_ = step_metrics(t, offset_response(K, t, integral))
        return ((ts - settling) / settling) ** 2 + ((os_ - overshoot) / max(overshoot, 0.01)) ** 2

    best = None
    fixed = slow_integral is not None
    for wn0 in (1.0, 2.0):
        for zeta0 in (0.7,):
            x0 = np.array([wn0 * 3.0 / settling, zeta0, 0.3, slow_integral if fixed else 0.5])
            fun = (lambda q: cost(np.append(q, slow_integral))) if fixed else cost
            res = optimize.minimize(fun, x0[:3] if fixed else x0, method="Nelder-Mead",
                                    options={"xatol": 1e-6, "fatol": 1e-10, "maxiter": 4000})
            params = np.append(res.x, slow_integral) if fixed else res.x
            if best is None or res.fun < best[0]:
                best = (res.fun, params)
    K = gains_from_poles(_poles(best[1], order))
    ts, os_ = step_metrics(t, offset_response(K, t, integral))
    A, B = chain_matrices(order)
    return ChannelDesign(K=K, poles=np.linalg.eigvals(A + B @ K[None, :]), settling=ts,
                         overshoot=os_)


def lqr_channel(order: int, q: float | np.ndarray = 1.0, r: float = 1.0,
                integral: bool = True) -> ChannelDesign:
    """LQR gains for one chain: Q = q I (or diag(q)), R = r.

    The achieved settling and overshoot are measured on the offset response over 60 s.

    Parameters
    ----------
    order : int
        States of the chain (7 for a position channel with its integral, 2 for yaw).
    q : float or numpy.ndarray
        State weight: a scalar (Q = q I) or the diagonal (order,) of Q.
    r : float
        Input weight R (> 0).
    integral : bool
        Whether the chain's first state is the integral of the error.

    Returns
    -------
    ChannelDesign
        Gains K (order,), closed-loop poles (order,) and the achieved settling and overshoot.
    """
    from scipy import linalg
    A, B = chain_matrices(order)
    Q = np.diag(np.broadcast_to(np.asarray(q, dtype=float), (order,)))
    P = linalg.solve_continuous_are(A, B, Q, np.array([[r]]))
    K = -(B.T @ P / r).ravel()
    t = np.linspace(0.0, 60.0, 6000)
    ts, os_ = step_metrics(t, offset_response(K, t, integral))
    return ChannelDesign(K=K, poles=np.linalg.eigvals(A + B @ K[None, :]), settling=ts,
                         overshoot=os_)
