"""Per-call cost of the mixer on the packaged airframe.

Run:  .venv/bin/python benchmarks/bench_mixer.py [--calls 20000]

Prints the median wall time per call of ``Mixer.inverse`` and ``Mixer.commands`` (its W̃ and
saturation flag alone, what a flight calls each step), each for a request inside the envelope and
one that saturates, and of ``Mixer.forward``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable

import numpy as np

from airframe import load_airframe
from mixer.mixer import mixer_for


def median_us(fn: Callable[[], object], calls: int) -> float:
    """Median wall time of ``fn()`` in µs over ``calls`` calls."""
    times = []
    for _ in range(calls):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e6 * statistics.median(times)


def main(argv: list[str] | None = None) -> int:
    """Print the per-call figures."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--calls", type=int, default=20000)
    ns = ap.parse_args(argv)
    m = mixer_for(load_airframe(None).rotors)
    inside = np.array([15.7, 0.1, -0.2, 0.05])
    saturating = np.array([30.0, 2.0, -1.5, 0.4])
    W = m.inverse(inside).W
    for name, fn in (("inverse, inside the envelope", lambda: m.inverse(inside)),
                     ("inverse, saturating", lambda: m.inverse(saturating)),
                     ("commands, inside the envelope", lambda: m.commands(inside)),
                     ("commands, saturating", lambda: m.commands(saturating)),
                     ("forward", lambda: m.forward(W))):
        print(f"{name:<30} {median_us(fn, ns.calls):6.2f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
