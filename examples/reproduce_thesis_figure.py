#!/usr/bin/env python3
"""Reproduce one thesis figure in-process: the figure-8 tracking case (eq. 3.19), DEA vs geometric.

Each controller flies the thesis' tracking reference from rest at the origin against the
independent simulator plant (``sim_bridge.physics``, no MAVLink), 40 s at 500 Hz, as
``sls reproduce track`` does; the script prints the largest tracking error over the last 5 s
and writes the figure (position, errors, angles, thrust, torque, 3-D load path) as a PNG.
``--case`` picks another of the thesis' cases (stabilize-far, stabilize-near, disturbance).

Run:

    python examples/reproduce_thesis_figure.py [--case track] [--out CASE.png]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from airframe import load_airframe
from offboard.cli.args import ArgumentParser
from offboard.reproduce import CASES, plot_case, simulate

TAIL_S = 5.0  # the error is reported over the last seconds of the run


def main(argv: list[str] | None = None) -> int:
    """Simulate the case with both controllers, print their errors, write the PNG; exit status."""
    p = ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--case", choices=sorted(CASES), default="track",
                   help="thesis case (default track)")
    p.add_argument("--out", type=Path, help="PNG to write (default ./CASE.png)")
    args = p.parse_args(argv)
    case = CASES[args.case]
    out = args.out or Path(f"{case.name}.png")
    airframe = load_airframe()  # thesis Table 3.1
    logs = {}
    for kind in ("dea", "geometric"):
        log, margins = simulate(kind, case, airframe, rate_hz=500.0)
        t, err = log[:, 0], log[:, 13:16]  # columns e1, e2, e3: load position error, m
        tail = np.max(np.abs(err[t >= t[-1] - TAIL_S]))
        print(f"{kind:9s}: max |e| over the last {TAIL_S:g} s {1e3 * tail:.3f} mm, "
              f"min thrust {margins['min_thrust']:.2f} N")
        logs[kind] = log
    out.parent.mkdir(parents=True, exist_ok=True)
    plot_case(out, logs, case)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
