"""``sls derive``: run the DEA on an example system and generate its linearizing law.

Prints every step as the thesis' Fig. 3.7 does (added state, decoupling matrix and its value
at x0, rank, pivot, relative degree) and where the generated code was written.
"""

from __future__ import annotations

import time

import numpy as np

from airframe import load_airframe
from offboard.cli.args import ArgumentParser
from offboard.control.systems import SYSTEMS, get_system, slung_load_system
from offboard.dea.algorithm import DEAError, DEAResult, DEAStep, dynamic_extension
from offboard.dea.codegen import BACKENDS, generate_law

_WIDTH = 60


def _entry(e: object) -> str:
    text = str(e)
    return text if len(text) <= _WIDTH else f"<{len(text)}-character expression>"


def format_step(step: DEAStep, m: int) -> str:
    """The report of one DEA step, as text.

    Entries of the decoupling matrix longer than 60 characters are shown by their length.

    Parameters
    ----------
    step : DEAStep
        The step to report.
    m : int
        Number of inputs (and outputs): the decoupling matrix is (m, m).

    Returns
    -------
    str
        Several lines: the step's head, decoupling matrix A(x), its value at x0, rank, relative
        degree and pivot (where the relative degree is not defined).
    """
    head = ("Step 0 (original system)" if step.step == 0
            else f"Step {step.step}: added controller state {step.added_state}")
    rows = [[_entry(step.decoupling[i, j]) for j in range(m)] for i in range(m)]
    widths = [max(len(rows[i][j]) for i in range(m)) for j in range(m)]
    lines = [head, "  decoupling matrix A(x):"]
    lines += ["    [ " + "  ".join(c.ljust(w) for c, w in zip(row, widths)) + " ]" for row in rows]
    with np.printoptions(precision=4, suppress=True):
        at_x0 = str(step.decoupling_x0).replace("\n", "\n    ")
    lines += ["  A at x0:", f"    {at_x0}", f"  rank at x0: {step.rank} of {m}",
              f"  r = {step.relative_degree}"]
    if step.pivot is not None:
        lines.append(f"  relative degree not defined at x0; pivot (i0, j0) = {step.pivot}")
    return "\n".join(lines)


def format_result(result: DEAResult) -> str:
    """Closing summary of a DEA run.

    Parameters
    ----------
    result : DEAResult
        The finished run.

    Returns
    -------
    str
        One line: steps, relative degree, its total against the extended state dimension, and
        whether the system is full state or input-output linearizable.
    """
    r = result.relative_degree
    total = sum(r)
    n = len(result.x)
    verdict = ("full state linearizable" if total == n
               else f"input-output linearizable with {n - total}-dimensional zero dynamics")
    relation = "=" if total == n else "<"
    return (f"Result: {result.steps} step(s), r = {r}, total relative degree {total} "
            f"{relation} extended state dimension {n}: {verdict}")


def main(argv: list[str]) -> int:
    """Entry point of ``sls derive``.

    Parameters
    ----------
    argv : list of str
        Command-line arguments after ``derive``.

    Returns
    -------
    int
        Exit status, 0 (bad arguments exit with status 2 through the parser; a failed DEA
        raises :class:`~offboard.dea.algorithm.DEAError` after printing its steps).
    """
    parser = ArgumentParser(prog="sls derive", description=__doc__.splitlines()[0])
    parser.add_argument("--system", default="sls", metavar="NAME",
                        help=f"example system ({', '.join(SYSTEMS)}; default sls, the "
                             "slung-load system) or FILE.py:FUNCTION returning a System")
    parser.add_argument("--airframe", help="airframe TOML for the sls system (default Table 3.1)")
    parser.add_argument("--backend", default="auto", choices=BACKENDS)
    parser.add_argument("--max-steps", type=int, default=10)
    parser.add_argument("--no-cache", action="store_true", help="regenerate even if cached")
    args = parser.parse_args(argv)
    if args.airframe and args.system != "sls":
        parser.error("--airframe applies to --system sls only")
    t0 = time.perf_counter()
    system = (slung_load_system(load_airframe(args.airframe).body) if args.airframe
              else get_system(args.system))
    print(f"System: {system.name} - {system.description}")
    nonzero = ", ".join(f"{k}={v:g}" for k, v in system.x0.items() if v)
    print(f"  n = {len(system.x)} states, m = {system.g.shape[1]} inputs, "
          f"x0 = {nonzero or 'origin'}")
    try:
        result = dynamic_extension(system.f, system.g, system.h, system.x, system.x0,
                                   max_steps=args.max_steps)
    except DEAError as exc:
        if exc.result is not None:
            for step in exc.result.history:
                print(format_step(step, exc.result.m))
        raise
    for step in result.history:
        print(format_step(step, result.m))
    print(format_result(result))
    t1 = time.perf_counter()
    law = generate_law(result, backend=args.backend, cache=not args.no_cache)
    t2 = time.perf_counter()
    print(f"DEA {t1 - t0:.2f} s, code generation {t2 - t1:.2f} s ({law.backend} backend)")
    print(f"Generated law: {law.path or '(not cached)'}")
    return 0

