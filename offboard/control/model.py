"""The slung-load system (SLS) in pendulum coordinates, derived from its Lagrangian (thesis ch. 2).

Nothing here is typed in from the thesis' closed forms (2.15)-(2.17): the pendulum equations come
from the Euler-Lagrange equations (2.9)-(2.12) with the vehicle force as generalized force, the
Euler-angle kinematics from R^T dR/dt = S(omega). (Doing so exposes the sign typo in row 1 of
(2.17), which should read as (2.15).) The derivation keeps the parameters symbolic and is cached
on disk, so only the first start pays for it.

State (thesis 2.17): x = [p (load position, NED), alpha, beta, phi, theta, psi, v = dp/dt,
gamma_alpha, gamma_beta, omega (FRD body rates)]; input u = [ubar (N), tau (N m)]; output
y = [p, psi]; disturbance d_q (N) is a force on the vehicle (2.3b).
"""

from __future__ import annotations

import hashlib
import sys
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import TypeVar

import numpy as np
import symengine as se
import sympy as sp

from airframe import Airframe, Body
from offboard.cache import cache_dir, load_pickle, store_pickle

STATE_NAMES = tuple(
    "p1 p2 p3 alpha beta phi theta psi v1 v2 v3 gamma_alpha gamma_beta omega1 omega2 omega3".split()
)
INPUT_NAMES = ("ubar", "tau1", "tau2", "tau3")
PARAM_NAMES = ("m_q", "m_p", "L", "J1", "J2", "J3", "g")
T = TypeVar("T")


def _rot_x(t: sp.Expr) -> sp.Matrix:
    return sp.Matrix([[1, 0, 0], [0, sp.cos(t), -sp.sin(t)], [0, sp.sin(t), sp.cos(t)]])


def _rot_y(t: sp.Expr) -> sp.Matrix:
    return sp.Matrix([[sp.cos(t), 0, sp.sin(t)], [0, 1, 0], [-sp.sin(t), 0, sp.cos(t)]])


def _rot_z(t: sp.Expr) -> sp.Matrix:
    return sp.Matrix([[sp.cos(t), -sp.sin(t), 0], [sp.sin(t), sp.cos(t), 0], [0, 0, 1]])


def rotation_zyx(phi: sp.Expr, theta: sp.Expr, psi: sp.Expr) -> sp.Matrix:
    """Build the body (FRD) to world (NED) rotation R = R3(psi) R2(theta) R1(phi), thesis (2.2).

    Parameters
    ----------
    phi, theta, psi : sympy.Expr
        ZYX Euler angles (roll, pitch, yaw), rad.

    Returns
    -------
    sympy.Matrix, shape (3, 3)
        R.
    """
    return _rot_z(psi) * _rot_y(theta) * _rot_x(phi)


def cable_direction(alpha: sp.Expr, beta: sp.Expr) -> sp.Matrix:
    """Build the unit vector from vehicle to load, R_x(alpha) R_y(beta) e3 (2.7).

    Parameters
    ----------
    alpha, beta : sympy.Expr
        Cable angles, rad.

    Returns
    -------
    sympy.Matrix, shape (3, 1)
        [sb, -sa cb, ca cb] (NED).
    """
    return _rot_x(alpha) * _rot_y(beta) * sp.Matrix([0, 0, 1])


def _simplify(e: sp.Expr) -> sp.Expr:
    return sp.factor(sp.expand_trig(sp.trigsimp(sp.factor(e))))


def derive_pendulum(force: sp.Matrix, symbols: dict[str, sp.Symbol]) -> tuple[sp.Matrix, sp.Matrix]:
    """Derive the accelerations of q = [p, alpha, beta] from the Lagrangian (2.9)-(2.12).

    The mass matrix' top-left block is checked to be (m_q + m_p) I and eliminated by its Schur
    complement, which keeps the expressions small.

    Parameters
    ----------
    force : sympy.Matrix, shape (3, 1)
        The external force on the vehicle (world frame, N) written in generalized force
        placeholders.
    symbols : dict of str to sympy.Symbol
        The state and parameter symbols by name (:data:`STATE_NAMES`, :data:`PARAM_NAMES`).

    Returns
    -------
    drift : sympy.Matrix, shape (5, 1)
        q_ddot at zero force.
    B : sympy.Matrix, shape (5, 3)
        The force gain: q_ddot = drift + B force.
    """
    s = symbols
    p = sp.Matrix([s["p1"], s["p2"], s["p3"]])
    q = sp.Matrix([*p, s["alpha"], s["beta"]])
    dq = sp.Matrix([s["v1"], s["v2"], s["v3"], s["gamma_alpha"], s["gamma_beta"]])
    m_q, m_p, L, g = s["m_q"], s["m_p"], s["L"], s["g"]
    pbar = p - L * cable_direction(s["alpha"], s["beta"])  # vehicle position
    jac = pbar.jacobian(q)
    pbar_dot = jac * dq
    kinetic = (m_q * pbar_dot.dot(pbar_dot) + m_p * dq[:3, :].dot(dq[:3, :])) / 2
    potential = -g * (m_q * pbar[2] + m_p * p[2])  # NED: height is -z
    lag = kinetic - potential
    dl_dq = sp.Matrix([sp.diff(lag, v) for v in q])
    dl_ddq = sp.Matrix([sp.diff(lag, v) for v in dq])
    mass = dl_ddq.jacobian(dq).applyfunc(sp.trigsimp)
    rhs = jac.T * force - (dl_ddq.jacobian(q) * dq - dl_dq)  # Q - (dM/dt dq - dL/dq)
    m = mass[0, 0]
    if sp.simplify(mass[:3, :3] - m * sp.eye(3)) != sp.zeros(3):
        raise AssertionError("unexpected mass matrix structure")
    b_blk, d_blk = mass[:3, 3:], mass[3:, 3:]
    schur = (d_blk - b_blk.T * b_blk / m).applyfunc(lambda e: sp.factor(sp.trigsimp(e)))
    ang = schur.inv().applyfunc(sp.factor) * (rhs[3:, :] - b_blk.T * rhs[:3, :] / m)
    acc = sp.Matrix([*((rhs[:3, :] - b_blk * ang) / m), *ang])
    drift = sp.zeros(5, 1)
    gain = sp.zeros(5, 3)
    for i, e in enumerate(acc):
        e = sp.expand(e)
        drift[i] = _simplify(e.subs({fi: 0 for fi in force}))
        for j, fj in enumerate(force):
            gain[i, j] = _simplify(e.coeff(fj))
    return drift, gain


def euler_rate_matrix(phi: sp.Expr, theta: sp.Expr, psi: sp.Expr) -> sp.Matrix:
    """Build W(eta) with eta_dot = W omega, derived from S(omega) = R^T dR/dt (thesis 2.6).

    Parameters
    ----------
    phi, theta, psi : sympy.Expr
        ZYX Euler angles, rad.

    Returns
    -------
    sympy.Matrix, shape (3, 3)
        W, mapping FRD body rates (rad/s) to Euler-angle rates (rad/s).
    """
    s = _symbols()
    W = _cached("euler-rates", lambda: _derive_euler_rates(s["phi"], s["theta"], s["psi"]))
    return W.xreplace({s["phi"]: phi, s["theta"]: theta, s["psi"]: psi})


def _derive_euler_rates(phi: sp.Symbol, theta: sp.Symbol, psi: sp.Symbol) -> sp.Matrix:
    t = sp.Symbol("t")
    fs = [sp.Function(n)(t) for n in ("phi_", "theta_", "psi_")]
    rates = sp.symbols("dphi dtheta dpsi")
    R = rotation_zyx(*fs)
    skew = (R.T * R.diff(t)).subs({sp.Derivative(f, t): r for f, r in zip(fs, rates)})
    skew = skew.subs(dict(zip(fs, (phi, theta, psi)))).applyfunc(sp.trigsimp)
    omega = sp.Matrix([skew[2, 1], skew[0, 2], skew[1, 0]])
    E = omega.jacobian(sp.Matrix(rates))
    det = sp.trigsimp(E.det())
    return (E.adjugate() / det).applyfunc(lambda e: sp.factor(sp.trigsimp(e)))


@dataclass(frozen=True)
class _Symbolic:
    """The parameter-symbolic SLS model: xdot = f + g u + w d_q."""

    f: sp.Matrix
    g: sp.Matrix
    w: sp.Matrix


def _symbols() -> dict[str, sp.Symbol]:
    names = STATE_NAMES + INPUT_NAMES + PARAM_NAMES + ("d1", "d2", "d3")
    return {n: sp.Symbol(n, real=True) for n in names}


FORCE_SYMBOLS = sp.Matrix(sp.symbols("F1:4", real=True))


def pendulum_symbolic() -> tuple[sp.Matrix, sp.Matrix]:
    """Return (drift, B) of :func:`derive_pendulum` with symbolic parameters, cached on disk.

    Returns
    -------
    drift : sympy.Matrix, shape (5, 1)
        q_ddot at zero force.
    B : sympy.Matrix, shape (5, 3)
        The gain of the force :data:`FORCE_SYMBOLS`.
    """
    return _cached("pendulum", lambda: derive_pendulum(FORCE_SYMBOLS, _symbols()))


def _derive_symbolic() -> _Symbolic:
    s = _symbols()
    x = [s[n] for n in STATE_NAMES]
    phi, theta, psi = s["phi"], s["theta"], s["psi"]
    drift, gain = pendulum_symbolic()
    R = rotation_zyx(phi, theta, psi)
    thrust_dir = -R * sp.Matrix([0, 0, 1])  # force per unit ubar
    omega = sp.Matrix([s["omega1"], s["omega2"], s["omega3"]])
    J = sp.diag(s["J1"], s["J2"], s["J3"])
    f = sp.Matrix([
        *x[8:13],
        *(euler_rate_matrix(phi, theta, psi) * omega),
        *drift,
        *(-J.inv() * omega.cross(J * omega)),
    ])
    g = sp.zeros(16, 4)
    g[8:13, 0] = (gain * thrust_dir).applyfunc(_simplify)
    g[13:16, 1:4] = J.inv()
    w = sp.zeros(16, 3)
    w[8:13, :] = gain
    return _Symbolic(f=f, g=g, w=w)


def _cached(name: str, derive: Callable[[], T]) -> T:
    """``derive()``, memoized on disk under a key of this file's source and the sympy version."""
    key = hashlib.sha256(Path(__file__).read_bytes() + sp.__version__.encode()).hexdigest()[:16]
    path = cache_dir() / f"{name}-{key}.pkl"
    value = load_pickle(path)
    if value is None:
        print(f"deriving {name} (first start on this machine; cached in {cache_dir()})",
              file=sys.stderr, flush=True)
        value = derive()
        store_pickle(path, value)
    return value


def _symbolic_cached() -> _Symbolic:
    return _cached("sls-model", _derive_symbolic)


def parameter_symbols() -> list[sp.Symbol]:
    """Return the model's parameter symbols, in the order of :data:`PARAM_NAMES`.

    Returns
    -------
    list of sympy.Symbol
        m_q, m_p (kg), L (m), J1, J2, J3 (kg m^2), g (m/s^2).
    """
    s = _symbols()
    return [s[n] for n in PARAM_NAMES]


def parameter_vector(params: Body | Airframe | None = None) -> np.ndarray:
    """Return a vehicle's parameters in the order of :data:`PARAM_NAMES`.

    Parameters
    ----------
    params : airframe.Body or airframe.Airframe, optional
        The vehicle; default thesis Table 3.1.

    Returns
    -------
    ndarray, shape (7,)
        [m_q, m_p, L, J1, J2, J3, g] (kg, kg, m, kg m^2 x 3, m/s^2).
    """
    b = _body_of(params)
    return np.array([b.m_q, b.m_p, b.L, *b.J, b.g], dtype=float)


@dataclass(frozen=True)
class _Fields:
    """The control-affine fields every form of the SLS model has (see :class:`SLSModel`)."""

    f: sp.Matrix
    g: sp.Matrix
    w: sp.Matrix
    h: sp.Matrix
    x: list[sp.Symbol]
    u: list[sp.Symbol]


@dataclass(frozen=True)
class ParametricSLS(_Fields):
    """The SLS as a control-affine system whose parameters stay symbols.

    Attributes
    ----------
    f, g, w, h, x, u
        As for :class:`SLSModel`; f, g and w are expressions of the state and of ``p``.
    p : list of sympy.Symbol
        The parameters (:data:`PARAM_NAMES`).
    """

    p: list[sp.Symbol]


def slung_load_parametric() -> ParametricSLS:
    """Build the SLS model (2.17) with output (2.19), its parameters as symbols.

    The same derivation as :func:`slung_load` (cached on disk), before the values are put in:
    what a law generated once for any vehicle is built from.

    Returns
    -------
    ParametricSLS
        The model; f, g, w are expressions of the state and the parameters.
    """
    sym = _symbolic_cached()
    s = _symbols()
    return ParametricSLS(f=sym.f, g=sym.g, w=sym.w,
                         h=sp.Matrix([s["p1"], s["p2"], s["p3"], s["psi"]]),
                         x=[s[n] for n in STATE_NAMES], u=[s[n] for n in INPUT_NAMES],
                         p=parameter_symbols())


def _body_of(params: Body | Airframe | None) -> Body:
    if params is None:
        return Body()
    if isinstance(params, Airframe):
        return params.body
    if isinstance(params, Body):
        return params
    raise TypeError(f"params must be a Body or Airframe, got {type(params).__name__}")


@dataclass(frozen=True)
class SLSModel(_Fields):
    """The SLS as a control-affine system with numeric parameters.

    :meth:`xdot` evaluates the model numerically.

    Attributes
    ----------
    f : sympy.Matrix, shape (16, 1)
        Drift, in the symbols ``x``.
    g : sympy.Matrix, shape (16, 4)
        Input fields of u = [ubar, tau].
    w : sympy.Matrix, shape (16, 3)
        Disturbance field of the force d_q on the vehicle.
    h : sympy.Matrix, shape (4, 1)
        Output y = [p, psi].
    x : list of sympy.Symbol
        The state (:data:`STATE_NAMES`).
    u : list of sympy.Symbol
        The input (:data:`INPUT_NAMES`).
    params : airframe.Body
        The parameter values.
    """

    params: Body

    @cached_property
    def _numeric(self) -> se.Lambdify:
        fields = [*self.f, *self.g, *self.w]
        return se.Lambdify([se.sympify(v) for v in self.x], [se.sympify(e) for e in fields],
                           backend="llvm", cse=True)

    def fields(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Evaluate the fields at a state.

        Parameters
        ----------
        x : ndarray, shape (16,)
            Thesis state.

        Returns
        -------
        f : ndarray, shape (16,)
            Drift f(x).
        g : ndarray, shape (16, 4)
            Input fields g(x).
        w : ndarray, shape (16, 3)
            Disturbance field w(x).
        """
        out = np.asarray(self._numeric(np.asarray(x, dtype=float))).ravel()
        return out[:16], out[16:80].reshape(16, 4), out[80:].reshape(16, 3)

    def xdot(self, x: np.ndarray, u: np.ndarray, d_q: np.ndarray | None = None) -> np.ndarray:
        """Evaluate the state derivative.

        Parameters
        ----------
        x : ndarray, shape (16,)
            Thesis state.
        u : ndarray, shape (4,)
            Input [ubar (N), tau (N m)].
        d_q : ndarray, shape (3,), optional
            Disturbance force on the vehicle, N (world frame).

        Returns
        -------
        ndarray, shape (16,)
            dx/dt.
        """
        f, g, w = self.fields(x)
        out = f + g @ np.asarray(u, dtype=float)
        if d_q is not None:
            out = out + w @ np.asarray(d_q, dtype=float)
        return out


def slung_load(params: Body | Airframe | None = None) -> SLSModel:
    """Build the SLS model (2.17) with output (2.19).

    The first call on a machine derives the parameter-symbolic model (cached on disk).

    Parameters
    ----------
    params : airframe.Body or airframe.Airframe, optional
        The parameters; default thesis Table 3.1.

    Returns
    -------
    SLSModel
        The model with these parameters.

    Raises
    ------
    TypeError
        When ``params`` is neither a Body nor an Airframe.

    Examples
    --------
    >>> import numpy as np
    >>> model = slung_load()
    >>> body = model.params
    >>> hover = [(body.m_q + body.m_p) * body.g, 0.0, 0.0, 0.0]  # N, N m
    >>> bool(np.allclose(model.xdot(np.zeros(16), hover), 0.0))
    True
    """
    body = _body_of(params)
    model = slung_load_parametric()
    values = {k: sp.Float(v) if not v.is_integer() else sp.Integer(int(v))
              for k, v in zip(model.p, parameter_vector(body).tolist(), strict=True)}
    return SLSModel(f=model.f.xreplace(values), g=model.g.xreplace(values),
                    w=model.w.xreplace(values), h=model.h, x=model.x, u=model.u, params=body)


__all__ = [
    "PARAM_NAMES",
    "ParametricSLS",
    "SLSModel",
    "cable_direction",
    "derive_pendulum",
    "euler_rate_matrix",
    "parameter_symbols",
    "parameter_vector",
    "pendulum_symbolic",
    "rotation_zyx",
    "slung_load",
    "slung_load_parametric",
]
