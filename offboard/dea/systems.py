"""Control-affine systems for the DEA: the record, two textbook examples, a user's own file.

The :class:`System` record, two textbook examples and a user's own system loaded from a Python
file.

Isidori Ex. 5.4.1 and the underactuated rigid spacecraft are two of the models shipped with the
thesis' Maple toolbox; each is a regression test of its relative-degree history. The vehicle
examples (translational pendulum, slung load, quadrotor) are in :mod:`offboard.control.systems`.
"""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass
from pathlib import Path

import sympy as sp


@dataclass(frozen=True)
class System:
    """A square control-affine system x_dot = f + g u, y = h, with the point x0 for the DEA.

    Parameters
    ----------
    name : str
        Short name (as ``sls derive`` takes it).
    description : str
        One line.
    f : sympy.Matrix, shape (n, 1)
        Drift.
    g : sympy.Matrix, shape (n, m)
        Input fields.
    h : sympy.Matrix, shape (m, 1)
        Outputs.
    x : list of sympy.Symbol, length n
        The states.
    x0 : dict of sympy.Symbol to float
        The point of the DEA's decisions.
    monitors : tuple of sympy.Expr
        Expressions of the state a generated tracking step evaluates with the law.
    """

    name: str
    description: str
    f: sp.Matrix
    g: sp.Matrix
    h: sp.Matrix
    x: list[sp.Symbol]
    x0: dict[sp.Symbol, float]
    #: expressions of the state a generated tracking step evaluates with the law
    monitors: tuple[sp.Expr, ...] = ()


def states(names: str) -> list[sp.Symbol]:
    """Make real sympy symbols for a list of state names.

    Parameters
    ----------
    names : str
        Space-separated names, or a range such as ``x1:5``.

    Returns
    -------
    list of sympy.Symbol
        One real symbol per name.
    """
    return list(sp.symbols(names, real=True))


def isidori_5_4_1(lam: float = 1.0) -> System:
    """Build Isidori (1995) Example 5.4.1.

    x1' = u1, x2' = x4 + x3 u1, x3' = lam x3 + x4, x4' = u2; y = (x1, x2); x0 = 0.

    Parameters
    ----------
    lam : float
        The coefficient lam.

    Returns
    -------
    System
        The example.
    """
    x = states("x1:5")
    f = sp.Matrix([0, x[3], sp.nsimplify(lam) * x[2] + x[3], 0])
    g = sp.Matrix([[1, 0], [x[2], 0], [0, 0], [0, 1]])
    h = sp.Matrix([x[0], x[1]])
    return System("isidori", "Isidori, Nonlinear Control Systems, Example 5.4.1", f, g, h, x,
                  dict.fromkeys(x, 0.0))


def spacecraft(spin: float = 0.5) -> System:
    """Build the underactuated rigid spacecraft (two torques), outputs two attitude angles.

    After Aguilar (2005). At the origin the extended decoupling matrix drops rank (singular
    x0); spinning about the unactuated axis (x3 != 0) the DEA converges.

    Parameters
    ----------
    spin : float
        The body rate x3 about the unactuated axis at x0, rad/s.

    Returns
    -------
    System
        The example, outputs (x5, x6).
    """
    x = states("x1:7")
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


def system_from_file(spec: str) -> System:
    """Load a :class:`System` from a user's Python file.

    Parameters
    ----------
    spec : str
        ``FILE.py:FUNCTION``; ``FUNCTION()`` must return a :class:`System`.

    Returns
    -------
    System
        What ``FUNCTION()`` returned.

    Raises
    ------
    ValueError
        For any problem with the file (missing, failing to load, no such function, a wrong
        return type), in one line.
    """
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
        raise ValueError(f"{spec} must return offboard.dea.System, got {type(system).__name__}")
    return system
