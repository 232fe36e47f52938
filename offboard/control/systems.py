"""The vehicle examples for the DEA toolbox, and the registry ``sls derive`` picks from.

The translational pendulum with force input and the slung-load system are models shipped with
the thesis' Maple toolbox; the 12-state quadrotor has outputs (x, y, z, psi). With the textbook
examples of :mod:`offboard.dea.systems` each is a regression test of its relative-degree history.
"""

from __future__ import annotations

from collections.abc import Callable

import sympy as sp

from airframe import Body
from offboard.control.model import (
    euler_rate_matrix,
    parameter_vector,
    pendulum_symbolic,
    rotation_zyx,
    slung_load,
    slung_load_parametric,
)
from offboard.dea.systems import System, isidori_5_4_1, spacecraft, states, system_from_file


def translational_pendulum(body: Body | None = None) -> System:
    """Build the point-mass vehicle with a force input F (3) and a slung load.

    Derived from the same Lagrangian as the slung-load model, with the vehicle force as input;
    the outputs are the load position.

    Parameters
    ----------
    body : airframe.Body, optional
        Parameters (m_q, m_p, L, g are used); default thesis Table 3.1.

    Returns
    -------
    System
        10 states [p, alpha, beta, v, gamma_alpha, gamma_beta], 3 inputs (N), x0 = 0.
    """
    body = body or Body()
    names = "p1 p2 p3 alpha beta v1 v2 v3 gamma_alpha gamma_beta".split()
    x = states(" ".join(names))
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
    """Build the slung-load system (2.17) with output (2.19) for the DEA.

    Parameters
    ----------
    body : airframe.Body, optional
        Parameters; default thesis Table 3.1.

    Returns
    -------
    System
        16 states, inputs [ubar, tau], outputs (p, psi), x0 = 0; its monitors are
        :func:`sls_margins`.
    """
    model = slung_load(body)
    return System("sls", "quadrotor with a slung load (thesis 2.17), outputs (p, psi)",
                  model.f, model.g, model.h, model.x, dict.fromkeys(model.x, 0.0),
                  sls_margins(model.x))


def slung_load_parametric_system(body: Body | None = None
                                 ) -> tuple[System, dict[sp.Symbol, float]]:
    """Build the slung-load system (2.17) for the DEA with its parameters as symbols.

    Its law, generated once, takes the parameter values as inputs (``params=`` of
    :func:`~offboard.dea.algorithm.dynamic_extension`), so that any vehicle, a nominal and a
    true one, or a randomized one, needs no new derivation.

    Parameters
    ----------
    body : airframe.Body, optional
        The values at which the DEA makes its numeric decisions; default thesis Table 3.1.
        (Any vehicle with positive masses, length, inertia and gravity has the same structure.)

    Returns
    -------
    system : System
        As :func:`slung_load_system`, f and g in the state and the parameter symbols.
    params : dict of sympy.Symbol to float
        The parameter symbols (in the order of :data:`~offboard.control.model.PARAM_NAMES`)
        and the decision values.
    """
    model = slung_load_parametric()
    system = System("sls", "quadrotor with a slung load (thesis 2.17), outputs (p, psi), "
                    "parameters as inputs", model.f, model.g, model.h, model.x,
                    dict.fromkeys(model.x, 0.0), sls_margins(model.x))
    return system, dict(zip(model.p, parameter_vector(body).tolist(), strict=True))


def sls_margins(x: list[sp.Symbol]) -> tuple[sp.Expr, ...]:
    """Express how far the slung-load state (2.17) is from the law's singular points (3.18a, b).

    Parameters
    ----------
    x : list of sympy.Symbol
        The slung-load state (16 entries, :data:`~offboard.control.model.STATE_NAMES`).

    Returns
    -------
    tuple of sympy.Expr
        cos θ, cos β, cos φ (the Euler and pendulum angles' singularities at 90°) and q · R e3,
        the cosine between the cable direction q = [sβ, -sα cβ, cα cβ] and the thrust axis.
    """
    alpha, beta, phi, theta, psi = x[3:8]
    q = sp.Matrix([sp.sin(beta), -sp.sin(alpha) * sp.cos(beta), sp.cos(alpha) * sp.cos(beta)])
    return (sp.cos(theta), sp.cos(beta), sp.cos(phi), q.dot(rotation_zyx(phi, theta, psi)[:, 2]))


def quadrotor(body: Body | None = None) -> System:
    """Build the 12-state quadrotor x = [p, eta, v, omega] without a load.

    Parameters
    ----------
    body : airframe.Body, optional
        Parameters (m_q, J, g are used); default thesis Table 3.1.

    Returns
    -------
    System
        Inputs (thrust (N), tau (N m)), outputs (x, y, z, psi), x0 = 0.
    """
    body = body or Body()
    x = states("x y z phi theta psi u v w omega1 omega2 omega3")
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
    """Look up an example system by name, or load one from a file.

    Parameters
    ----------
    name : str
        A key of :data:`SYSTEMS`, or ``FILE.py:FUNCTION``: a function in your own file
        returning a :class:`~offboard.dea.System`.

    Returns
    -------
    System
        The system.

    Raises
    ------
    ValueError
        For an unknown name or a file that does not give a system.

    Examples
    --------
    >>> system = get_system("isidori")
    >>> system.name, len(system.x), system.g.shape
    ('isidori', 4, (4, 2))
    >>> get_system("rocket")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: unknown system 'rocket' (known: sls, isidori, ..., or FILE.py:FUNCTION)
    """
    if ":" in name:
        return system_from_file(name)
    try:
        return SYSTEMS[name]()
    except KeyError:
        raise ValueError(f"unknown system {name!r} (known: {', '.join(SYSTEMS)}, "
                         "or FILE.py:FUNCTION)") from None


__all__ = ["SYSTEMS", "get_system", "quadrotor", "slung_load_parametric_system",
           "slung_load_system", "sls_margins", "translational_pendulum"]
