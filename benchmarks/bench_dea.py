"""DEA toolbox benchmark on the slung-load system: cold derivation, warm start, per-call cost.

Run:  .venv/bin/python benchmarks/bench_dea.py [--calls N] [--skip-sympy]

Prints cold DEA + code generation time (empty cache), the same with the parameters (m_q, m_p, L,
J1..3, g) as inputs of the law, warm load time (cache hit, in-process and as a fresh process),
and the median time per call of the whole generated law (state + v_r -> vbar, plus every other
output), with numeric and with input parameters, and per row of a batch of 1024 calls, beside
sympy.lambdify(cse=True) on the same expressions.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np


def _median_call_us(fn, calls: int, batch: int = 100) -> float:
    samples = []
    for _ in range(max(1, calls // batch)):
        t = time.perf_counter()
        for _ in range(batch):
            fn()
        samples.append((time.perf_counter() - t) / batch)
    return statistics.median(samples) * 1e6


WARM = """
import time
t = time.perf_counter()
from airframe import Body
from offboard.control.tracking import sls_law
law = sls_law(Body())
print(time.perf_counter() - t)
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=20000)
    parser.add_argument("--skip-sympy", action="store_true", help="skip the sympy comparison")
    args = parser.parse_args()
    cache = tempfile.mkdtemp(prefix="sls-bench-")
    os.environ["SLS_CACHE_DIR"] = cache

    t = time.perf_counter()
    from offboard.control.systems import slung_load_system
    system = slung_load_system()
    t_model = time.perf_counter() - t
    print(f"model derivation from the Lagrangian (empty cache, once per machine): {t_model:.2f} s")

    from offboard.dea.algorithm import dynamic_extension
    from offboard.dea.codegen import compile_system, generate_law, law_expressions

    t = time.perf_counter()
    result = dynamic_extension(system.f, system.g, system.h, system.x, system.x0)
    t_dea = time.perf_counter() - t
    t = time.perf_counter()
    law = generate_law(result, cache=False)
    t_gen = time.perf_counter() - t
    print(f"cold DEA: {t_dea:.2f} s, code generation ({law.backend}): {t_gen:.2f} s, "
          f"total {t_dea + t_gen:.2f} s  [target <= 5 s]")

    from offboard.control.systems import slung_load_parametric_system

    system_p, params = slung_load_parametric_system()
    t = time.perf_counter()
    result_p = dynamic_extension(system_p.f, system_p.g, system_p.h, system_p.x, system_p.x0,
                                 params=params)
    t_dea_p = time.perf_counter() - t
    t = time.perf_counter()
    law_p = generate_law(result_p, cache=False)
    t_gen_p = time.perf_counter() - t
    print(f"parameters as inputs ({', '.join(law_p.param_names)}): DEA {t_dea_p:.2f} s, code "
          f"generation {t_gen_p:.2f} s, total {t_dea_p + t_gen_p:.2f} s  [target <= 5 s]")

    from airframe import Body
    from offboard.control.tracking import sls_law

    compile_system(system.f, system.g, system.h, system.x, system.x0)  # populate the caches
    sls_law(Body())
    t = time.perf_counter()
    compile_system(system.f, system.g, system.h, system.x, system.x0)
    t_warm = time.perf_counter() - t
    proc = subprocess.run([sys.executable, "-c", WARM], capture_output=True, text=True,
                          env=os.environ, check=True)
    print(f"warm load (cache hit): compile_system {t_warm * 1e3:.0f} ms in-process (system "
          f"hashed); second start of the SLS law in a fresh process, imports included: "
          f"{float(proc.stdout.strip()):.2f} s  [target <= 0.5 s]")

    rng = np.random.default_rng(0)
    x = result.x0 + rng.uniform(-0.2, 0.2, len(result.x))
    v_r = rng.normal(size=4)
    out = np.empty(law.layout.size)
    us = _median_call_us(lambda: law.into(x, v_r, out), args.calls)
    print(f"generated law, {args.calls} calls: median {us:.2f} us per call "
          "(extended state + v_r -> Lie derivatives, b, A, det, vbar, u, xi_dot)  "
          "[target <= 10 us]")
    us_p = _median_call_us(lambda: law_p.into(x, v_r, out), args.calls)
    print(f"the same with the parameters as inputs: median {us_p:.2f} us per call  "
          "[target <= 10 us]")
    rows = np.tile(np.concatenate([x, v_r, law_p.params]), (1024, 1))
    rows[:, :len(x)] += rng.uniform(-0.05, 0.05, (1024, len(x)))
    flat = np.empty((1024, law_p.layout.size))
    row_us = _median_call_us(lambda: law_p.batch(rows, flat), 200, batch=10) / 1024
    print(f"batched, 1024 rows per call: {row_us:.2f} us per row")

    if not args.skip_sympy:
        import sympy as sp
        inputs, outputs, _ = law_expressions(result)
        t = time.perf_counter()
        ref = sp.lambdify([sp.sympify(v) for v in inputs], [sp.sympify(e) for e in outputs],
                          modules="numpy", cse=True)
        t_ref = time.perf_counter() - t
        args_ = [*x, *v_r]
        ref_us = _median_call_us(lambda: ref(*args_), min(args.calls, 2000), batch=20)
        print(f"sympy.lambdify(cse=True), same expressions: build {t_ref:.1f} s, "
              f"median {ref_us:.1f} us per call ({ref_us / us:.0f}x slower)")


if __name__ == "__main__":
    main()
