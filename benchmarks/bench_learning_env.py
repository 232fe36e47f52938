"""Speed of the batched learning environment: env-steps per second, and where the time goes.

Run:  .venv/bin/python benchmarks/bench_learning_env.py [--seconds 2] [--repeat 3] [--numpy]
      [--variants]

For the linearization reward (the correction of the nominal law, 20 numbers), the conventional
problem (4.32: the inputs themselves, the tracking reward), the tracking reward with the
correction, and the linearization reward with the loss estimated from the output (a window of
16 control periods), at N = 1, 64, 1024, 4096 environments: env-steps per second of wall time
and per second of this process' CPU time (on a shared machine the second drifts less; each the
best of ``--repeat`` runs), at 250 Hz control with 1 kHz RK4 physics (4 substeps per step),
nominal m_q = 0.8 x true. Then, at N = 1024, the CPU time per environment of each compiled
function of a step, and of the whole step. ``--numpy`` also times the decoupling quantities
(b, A at the true parameters) as numpy code generated from the same expressions (sympy's
lambdify on arrays) against the LLVM batch call; ``--variants`` two alternatives left out (the
substep without the disturbance input, the kinematics and the nominal law in one function).
(Instruction counts under valgrind are not possible here: the cached LLVM code uses
instructions of the host CPU that valgrind does not emulate.)
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

PROBLEMS = {
    "linearization (structured)": {"reward": "linearization"},
    "tracking, inputs (4.32)": {"reward": "tracking", "action": "inputs"},
    "tracking (structured)": {"reward": "tracking"},
    "linearization, estimated loss": {"reward": "linearization", "loss": "estimated"},
}
SIZES = (1, 64, 1024, 4096)


def _env(n: int, **kw):
    from offboard.learning import make_vec_env

    env = make_vec_env(n, uncertainty={"m_q": 0.8}, seed=0, **kw)
    env.reset()
    return env


def steps_per_second(n: int, seconds: float, **kw) -> tuple[float, float]:
    """Env-steps per second of wall time and of CPU time, zero actions."""
    env = _env(n, **kw)
    a = np.zeros(env.action_space.shape, np.float32)
    for _ in range(5):
        env.step(a)
    steps, t0, c0 = 0, time.perf_counter(), time.process_time()
    while time.perf_counter() - t0 < seconds:
        for _ in range(10):
            env.step(a)
        steps += 10
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return n * steps / wall, n * steps / cpu


def _cpu_us(call, n: int, reps: int) -> float:
    """CPU time per call and environment, us."""
    call()
    c0 = time.process_time()
    for _ in range(reps):
        call()
    return (time.process_time() - c0) / reps / n * 1e6


def split(n: int = 1024, reps: int = 50) -> tuple[list[tuple[str, float]], float]:
    """CPU time per environment (us) of each compiled call of a linearization step, and of the
    whole step."""
    from offboard.learning.problem import compiled_problem

    fn = compiled_problem()
    env = _env(n)
    rows = env.input_rows
    out = []
    for name, calls in (("kinematics", 1), ("nominal", 1), ("decoupling", 1),
                        ("act_structured", 1), ("substep_extended", 4)):
        f = getattr(fn, name)
        buf = np.empty((n, f.n_out))
        out.append((f"{name} x{calls}", calls * _cpu_us(lambda f=f, b=buf: f(rows, b), n, reps)))
    a = np.zeros(env.action_space.shape, np.float32)
    return out, _cpu_us(lambda: env.step(a), n, reps)


def variants(n: int = 1024, reps: int = 100) -> list[tuple[str, float, float]]:
    """CPU time per environment (us) of two alternatives left out, each against what the
    environment does: the RK4 substep without the disturbance input, and the kinematics and the
    nominal law in one compiled function."""
    import symengine as se

    from offboard.learning import plant
    from offboard.learning.problem import (
        compiled_problem,
        kinematics_expressions,
        nominal_expressions,
        symbols,
    )

    y, fn = symbols(), compiled_problem()
    rows = _env(n).input_rows

    def build(outputs):
        return se.Lambdify(y.flat(), outputs, backend="llvm", cse=True, opt_level=3)

    no_d = build(plant.substep_expressions(y.state, y.input, y.true, y.h, True))
    merged = build([*kinematics_expressions()[0], *nominal_expressions()[0]])
    sub, kin, nom = (np.empty((n, f.n_out)) for f in (fn.substep_extended, fn.kinematics,
                                                      fn.nominal))
    both = np.empty((n, kin.shape[1] + nom.shape[1]))
    return [("substep without d_q x4", 4 * _cpu_us(lambda: no_d(rows, out=sub), n, reps),
             4 * _cpu_us(lambda: fn.substep_extended(rows, sub), n, reps)),
            ("kinematics + nominal in one",
             _cpu_us(lambda: merged(rows, out=both), n, reps),
             _cpu_us(lambda: (fn.kinematics(rows, kin), fn.nominal(rows, nom)), n, reps))]


def numpy_against_llvm(n: int = 1024) -> tuple[float, float, float]:
    """Build time (s) and per-call times (ms) of the decoupling quantities as numpy code and as
    the LLVM batch call."""
    import symengine as se
    import sympy as sp

    from offboard.learning.problem import compiled_problem, decoupling_expressions, symbols

    outputs, _ = decoupling_expressions()
    t = time.perf_counter()
    reps, reduced = se.cse(outputs)
    pairs = [(sp.Symbol(str(a)), sp.sympify(b)) for a, b in reps]
    fn = sp.lambdify([sp.Symbol(str(s)) for s in symbols().flat()],
                     [sp.sympify(e) for e in reduced], modules="numpy",
                     cse=lambda exprs: (pairs, exprs))
    build = time.perf_counter() - t
    rows = _env(n).input_rows
    cols = list(rows.T)
    fn(*cols)
    c0 = time.process_time()
    for _ in range(5):
        fn(*cols)
    t_numpy = (time.process_time() - c0) / 5
    dec = compiled_problem().decoupling
    buf = np.empty((n, dec.n_out))
    dec(rows, buf)
    c0 = time.process_time()
    for _ in range(50):
        dec(rows, buf)
    return build, t_numpy * 1e3, (time.process_time() - c0) / 50 * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="per figure")
    parser.add_argument("--repeat", type=int, default=3, help="runs per figure (best kept)")
    parser.add_argument("--numpy", action="store_true", help="numpy code against LLVM")
    parser.add_argument("--variants", action="store_true", help="alternatives left out")
    args = parser.parse_args()
    _env(1)  # compile (or load) the problem first
    load = os.getloadavg()
    print(f"{os.cpu_count()} cores, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; "
          "250 Hz control, 1 kHz RK4, nominal m_q = 0.8 x true")
    print(f"{'problem':30} {'N':>5} {'env-steps/s':>12} {'per CPU s':>12}")
    for name, kw in PROBLEMS.items():
        for n in SIZES:
            runs = [steps_per_second(n, args.seconds, **kw) for _ in range(args.repeat)]
            wall, cpu = max(r[0] for r in runs), max(r[1] for r in runs)
            print(f"{name:30} {n:5d} {wall:12.3g} {cpu:12.3g}")
    print("per environment and step at N = 1024 (CPU us), linearization:")
    parts, whole = split()
    for name, us in parts:
        print(f"  {name:22} {us:6.3f}")
    compiled = sum(us for _, us in parts)
    print(f"  {'compiled, in all':22} {compiled:6.3f}")
    print(f"  {'a step':22} {whole:6.3f}  (numpy between the calls {whole - compiled:.3f})")
    if args.variants:
        for name, alt, now in variants():
            print(f"  {name:28} {alt:6.3f} against {now:6.3f} "
                  f"({100 * (now - alt) / whole:+.1f} % of a step)")
    if args.numpy:
        build, t_np, t_llvm = numpy_against_llvm()
        print(f"b, A at N = 1024: numpy code from the same expressions {t_np:.2f} ms per call "
              f"(built in {build:.1f} s), LLVM batch call {t_llvm:.3f} ms ({t_np / t_llvm:.0f}x)")
    print("  [goal: >= 5e5 env-steps/s at N = 1024, linearization]")


if __name__ == "__main__":
    main()
