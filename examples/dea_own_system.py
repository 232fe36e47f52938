#!/usr/bin/env python3
"""Run the Dynamic Extension Algorithm on a system of your own: the unicycle (kinematic car).

The unicycle moves at forward speed ``v`` along its heading ``theta`` and turns at rate ``w``:

    p_x' = v cos(theta),   p_y' = v sin(theta),   theta' = w,      outputs y = (p_x, p_y).

Both outputs have relative degree 1, but the decoupling matrix [[cos, 0], [sin, 0]] has rank 1:
no static feedback decouples them. The DEA delays the speed input by one integrator (xi1) and
then the extended system has vector relative degree (2, 2) = its 4 states: it is full-state
linearizable. At rest (v = 0) the unicycle cannot be linearized, so step 1 is given k = 1
(see docs/dea.md): the extended system's x-velocity is then 1 + xi1, and x0 is a cruise at
1 m/s along x.

Run:

    python examples/dea_own_system.py

It prints the relative-degree history and the pivots, generates the linearizing law (compiled,
LLVM where symengine has it) and evaluates it once.
"""

from __future__ import annotations

import sys

import numpy as np
import sympy as sp

from offboard.dea import DEAError, DEAResult, dynamic_extension, generate_law


def unicycle() -> tuple[sp.Matrix, sp.Matrix, sp.Matrix, list[sp.Symbol]]:
    """The unicycle as a control-affine system x' = f(x) + g(x) u, y = h(x).

    Returns
    -------
    tuple of (sympy.Matrix, sympy.Matrix, sympy.Matrix, list of sympy.Symbol)
        f (3 x 1), g (3 x 2: columns for u = [v (m/s), w (rad/s)]), h (2 x 1: p_x, p_y in m)
        and the states [p_x, p_y, theta].
    """
    px, py, theta = sp.symbols("p_x p_y theta", real=True)
    f = sp.zeros(3, 1)
    g = sp.Matrix([[sp.cos(theta), 0], [sp.sin(theta), 0], [0, 1]])
    h = sp.Matrix([px, py])
    return f, g, h, [px, py, theta]


def run_dea() -> DEAResult:
    """The DEA on :func:`unicycle` about the origin, with k = 1 at step 1 (cruise at 1 m/s).

    Returns
    -------
    DEAResult
        The extended system, its relative-degree history and the pivots.
    """
    f, g, h, x = unicycle()
    return dynamic_extension(f, g, h, x, x0=dict.fromkeys(x, 0.0), k={1: 1.0})


def main() -> int:
    """Run the DEA, print its history, generate the law and evaluate it once; exit status."""
    try:
        result = run_dea()
    except DEAError as exc:
        print(f"dea_own_system: the DEA did not finish: {exc}", file=sys.stderr)
        return 1
    print("relative-degree history (step 0 = the unicycle):")
    for step in result.history:
        added = f"added {step.added_state}" if step.added_state is not None else "original"
        print(f"  step {step.step} ({added}): r = {step.relative_degree}, "
              f"rank of A at x0 = {step.rank}")
    print(f"relative degrees: {result.relative_degrees}")
    print(f"pivots (i0, j0): {result.pivots}")
    print(f"extended state: {[str(s) for s in result.x]}")
    print(f"full-state linearizable: {result.full_state_linearizable}")
    print(f"extended drift f: {list(result.f)}")

    law = generate_law(result)  # compiled once, then loaded from the cache
    # heading 0.3 rad, speed state xi1 = 0.2; desired second derivatives of (p_x, p_y)
    xbar = np.array([0.0, 0.0, 0.3, 0.2])
    v_r = np.array([0.1, -0.2])
    out = law.evaluate(xbar, v_r)
    print(f"law ({law.backend}) at theta = 0.3 rad, xi1 = 0.2, v_r = {v_r.tolist()}:")
    print(f"  det A = {out.det:.6f}")
    print(f"  u = [v, w] = [{out.u[0]:.6f}, {out.u[1]:.6f}]  (v = (1 + xi1) / cos(theta) "
          f"= {(1 + xbar[3]) / np.cos(xbar[2]):.6f})")
    print(f"  xi1' = {out.xi_dot[0]:.6f}")
    return 0 if np.all(np.isfinite(out.u)) else 1


if __name__ == "__main__":
    sys.exit(main())
