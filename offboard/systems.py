"""Example systems for the DEA toolbox, each a regression test of its relative-degree history.

The first four are the models shipped with the thesis' Maple toolbox (Isidori Ex. 5.4.1, the
underactuated rigid spacecraft, the translational pendulum with force input, the slung-load
system); the fifth is the 12-state quadrotor with outputs (x, y, z, psi).
"""

from __future__ import annotations

import importlib.util
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import sympy as sp

from mixer.airframe import Body
from offboard.model import (
    euler_rate_matrix,
    pendulum_symbolic,
    rotation_zyx,
    slung_load,
)


@dataclass(frozen=True)
class System:
    """A square control-affine system x_dot = f + g u, y = h, with the point x0 for the DEA."""

    name: str
    description: str
    f: sp.Matrix
    g: sp.Matrix
    h: sp.Matrix
    x: list[sp.Symbol]
    x0: dict[sp.Symbol, float]
    #: expressions of the state a generated tracking step evaluates with the law
    monitors: tuple[sp.Expr, ...] = ()


def _states(names: str) -> list[sp.Symbol]:
    return list(sp.symbols(names, real=True))


def isidori_5_4_1(lam: float = 1.0) -> System:
    """Isidori (1995) Example 5.4.1: x2' = x4 + x3 u1, x3' = lam x3 + x4, x4' = u2; y = (x1, x2)."""
    x = _states("x1:5")
    f = sp.Matrix([0, x[3], sp.nsimplify(lam) * x[2] + x[3], 0])
    g = sp.Matrix([[1, 0], [x[2], 0], [0, 0], [0, 1]])
    h = sp.Matrix([x[0], x[1]])
    return System("isidori", "Isidori, Nonlinear Control Systems, Example 5.4.1", f, g, h, x,
                  dict.fromkeys(x, 0.0))


def spacecraft(spin: float = 0.5) -> System:
    """Underactuated rigid spacecraft (two torques), outputs two attitude angles (Aguilar 2005).

    ``spin`` is the body rate x3 about the unactuated axis at x0.
    """
    x = _states("x1:7")
    x1, x2, x3, x4, x5, _ = x
    f = sp.Matrix([
        0,
        0,
        -x1 * x2,
        x1 + x2 * sp.sin(x4) + x3 * sp.cos(x4) + x5,
        x2 * sp.cos(x4) - x3 * sp.sin(x4),
        (x2 * sp.sin(x4) + x3 * sp.cos(x4)) / sp.cos(x5),
    ])
    g = sp.zeros(6, 2)
    g[0, 0] = 1
    g[1, 1] = 1
    h = sp.Matrix([x[4], x[5]])
    # At the origin the extended decoupling matrix drops rank (singular x0); spinning about the
    # unactuated axis (x3 != 0) the DEA converges.
    x0 = dict.fromkeys(x, 0.0)
    x0[x3] = spin
    return System("spacecraft", "underactuated rigid spacecraft, outputs (x5, x6)", f, g, h, x, x0)


def translational_pendulum(body: Body | None = None) -> System:
    """Point-mass vehicle with a force input F (3) and a slung load; outputs: load position.

    Derived from the same Lagrangian as the slung-load model, with the vehicle force as input.
    """
    body = body or Body()
    names = "p1 p2 p3 alpha beta v1 v2 v3 gamma_alpha gamma_beta".split()
    x = _states(" ".join(names))
    s = dict(zip(names, x))
    drift, gain = pendulum_symbolic()
    sym = {str(v): v for v in drift.free_symbols | gain.free_symbols}
    values = {sym[k]: v for k, v in s.items() if k in sym}
    values.update({sym[k]: sp.Float(getattr(body, k)) for k in ("m_q", "m_p", "L", "g")})
    drift, gain = drift.xreplace(values), gain.xreplace(values)
    f = sp.Matrix([*x[5:10], *drift])
    g = sp.zeros(10, 3)
    g[5:10, :] = gain
    h = sp.Matrix(x[:3])
    return System("pendulum", "vehicle (force input) with a slung load, outputs load position",
                  f, g, h, x, dict.fromkeys(x, 0.0))


def slung_load_system(body: Body | None = None) -> System:
    """The slung-load system (2.17) with output (2.19), Table 3.1 parameters by default; its
    monitors are :func:`sls_margins`."""
    model = slung_load(body)
    return System("sls", "quadrotor with a slung load (thesis 2.17), outputs (p, psi)",
                  model.f, model.g, model.h, model.x, dict.fromkeys(model.x, 0.0),
                  sls_margins(model.x))


def sls_margins(x: list[sp.Symbol]) -> tuple[sp.Expr, ...]:
    """How far the slung-load state (2.17) is from the law's singular points (3.18a, b):
    cos θ, cos β, cos φ (the Euler and pendulum angles' singularities at 90°) and q · R e3,
    the cosine between the cable direction q = [sβ, -sα cβ, cα cβ] and the thrust axis."""
    alpha, beta, phi, theta, psi = x[3:8]
    q = sp.Matrix([sp.sin(beta), -sp.sin(alpha) * sp.cos(beta), sp.cos(alpha) * sp.cos(beta)])
    return (sp.cos(theta), sp.cos(beta), sp.cos(phi), q.dot(rotation_zyx(phi, theta, psi)[:, 2]))


def quadrotor(body: Body | None = None) -> System:
    """12-state quadrotor x = [p, eta, v, omega], inputs (thrust, tau), outputs (x, y, z, psi)."""
    body = body or Body()
    x = _states("x y z phi theta psi u v w omega1 omega2 omega3")
    phi, theta, psi = x[3:6]
    omega = sp.Matrix(x[9:12])
    J = sp.diag(*[sp.Float(j) for j in body.J])
    mass = sp.Float(body.m_q)
    R = rotation_zyx(phi, theta, psi)
    f = sp.Matrix([*x[6:9], *(euler_rate_matrix(phi, theta, psi) * omega),
                   0, 0, sp.Float(body.g), *(-J.inv() * omega.cross(J * omega))])
    g = sp.zeros(12, 4)
    g[6:9, 0] = -R[:, 2] / mass
    g[9:12, 1:4] = J.inv()
    h = sp.Matrix([x[0], x[1], x[2], psi])
    return System("quadrotor", "12-state quadrotor, outputs (x, y, z, psi)", f, g, h, x,
                  dict.fromkeys(x, 0.0))


SYSTEMS: dict[str, Callable[[], System]] = {
    "sls": slung_load_system,
    "isidori": isidori_5_4_1,
    "spacecraft": spacecraft,
    "pendulum": translational_pendulum,
    "quadrotor": quadrotor,
}


def get_system(name: str) -> System:
    """The example system called ``name`` (see :data:`SYSTEMS`), or ``FILE.py:FUNCTION``: a
    function in your own file returning a :class:`System`."""
    if ":" in name:
        return _user_system(name)
    try:
        return SYSTEMS[name]()
    except KeyError:
        raise ValueError(f"unknown system {name!r} (known: {', '.join(SYSTEMS)}, "
                         "or FILE.py:FUNCTION)") from None


def _user_system(spec: str) -> System:
    path, _, func = spec.rpartition(":")
    file = Path(path)
    if not file.is_file():
        raise ValueError(f"{path}: no such file")
    loader = importlib.util.spec_from_file_location(file.stem, file)
    module = importlib.util.module_from_spec(loader)
    try:
        loader.loader.exec_module(module)
    except Exception as exc:  # a user's file: any error is reported in one line
        raise ValueError(f"{path}: cannot load ({type(exc).__name__}: {exc})") from None
    make = getattr(module, func, None)
    if not callable(make):
        raise ValueError(f"{path}: no function {func!r}")
    system = make()
    if not isinstance(system, System):
        raise ValueError(f"{spec} must return offboard.systems.System, got {type(system).__name__}")
    return system


__all__ = ["SYSTEMS", "System", "get_system"]
