"""Monte Carlo robustness: seeded figure-8 flights over MAVLink, the true vehicle unlike the model.

Each flight draws a true airframe around the nominal one (the controller's), starts ``sls sim
--lockstep`` with it on its own instance, and flies ``sls fly --connect`` with the nominal
airframe. Drawn per flight (uniform, independently, seeded):

- vehicle mass m_q and load mass m_p: ±20 %;
- cable length L: ±10 %;
- each principal inertia J1, J2, J3: ±20 %;
- a steady horizontal wind force on the vehicle: magnitude 0–1 N, direction uniform.

A flight succeeds when it completes (exit status 0) with a maximum load error after the
transient (``max_error_m`` of its ``summary.json``) under ``--success-cm`` (5 cm). Prints, per
controller, the success rate, how many aborted, and the error distribution (median, 90th
percentile, max of the completed flights); writes ``results.json`` and a histogram PNG under
``--out``.

Usage::

    python benchmarks/bench_monte_carlo.py [--flights 24] [--controllers dea,geometric,cascaded]
        [--jobs 2] [--seed 0] [--duration 20] [--policy FILE] [--out runs/monte-carlo]

``--controllers`` may name any controller ``sls fly --controller`` accepts, each with options of
``sls fly`` after ``+`` (``dea+estimate-mass`` flies ``--controller dea --estimate-mass``);
``--policy`` is the policy file ``dea-learned`` flies (default the shipped one). About 15 s of wall
time per flight and job on a 2-core machine.
"""

from __future__ import annotations

import argparse
import json
import math
import queue
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from airframe import load_airframe

PORT_BASE = 14840  # job k: client 14840+k, simulator 14880+k (clear of PX4 SITL and tests)
SIM_START_S = 1.0  # wall s given to the simulator to bind its ports


@dataclass(frozen=True)
class Draw:
    """One flight's true vehicle, as factors of the nominal values, and its wind (N, NED)."""

    seed: int
    m_q: float
    m_p: float
    L: float
    J: tuple[float, float, float]
    wind: tuple[float, float, float]


def draw(seed: int) -> Draw:
    """The true vehicle of flight ``seed`` (see the module docstring for the ranges)."""
    rng = np.random.default_rng(seed)
    u = rng.uniform
    speed, heading = u(0.0, 1.0), u(0.0, 2.0 * math.pi)
    return Draw(seed, u(0.8, 1.2), u(0.8, 1.2), u(0.9, 1.1), tuple(u(0.8, 1.2, 3).tolist()),
                (speed * math.cos(heading), speed * math.sin(heading), 0.0))


def airframe_toml(d: Draw) -> str:
    """The true airframe file of a draw: the nominal (packaged) airframe with its body scaled."""
    af = load_airframe()
    b, r = af.body, af.rotors
    J = [j * f for j, f in zip(b.J, d.J)]
    return (f'name = "monte-carlo-{d.seed}"\n\n'
            f"[vehicle]\nmass = {b.m_q * d.m_q!r}\ninertia = {J!r}\n"
            f"linear_drag = {b.drag_q!r}\n\n"
            f"[load]\nmass = {b.m_p * d.m_p!r}\ncable_length = {b.L * d.L!r}\n"
            f"linear_drag = {b.drag_p!r}\n\n"
            f"[environment]\ngravity = {b.g!r}\n\n"
            f'[rotors]\nconfiguration = "{r.configuration}"\narm_length = {r.arm_length!r}\n'
            f"arm_angle_deg = {r.arm_angle_deg!r}\nk_u = {r.k_u!r}\nk_tau = {r.k_tau!r}\n"
            f"pwm_min = {r.pwm_min!r}\npwm_max = {r.pwm_max!r}\n"
            f"time_constant = {r.time_constant!r}\n\n"
            "[px4]\n" + "".join(f"{k} = {v!r}\n" for k, v in af.px4_params))


_RUNNING: set[subprocess.Popen] = set()  # every process started, until stopped
_STOPPING = threading.Event()  # set on Ctrl-C: no flight starts after it


def _start(args: list[str], **kwargs: Any) -> subprocess.Popen:
    """Start a flight's process and keep it in ``_RUNNING`` (refused once stopping)."""
    if _STOPPING.is_set():
        raise RuntimeError("interrupted")
    proc = subprocess.Popen(args, **kwargs)
    _RUNNING.add(proc)
    return proc


def _stop(proc: subprocess.Popen) -> None:
    """Stop a flight's process (terminate, then kill after 10 s) and forget it."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    _RUNNING.discard(proc)


def fly(d: Draw, controller: str, slot: int, duration: float, root: Path,
        policy: Path | None = None) -> dict:
    """Fly one draw with one controller on the ports of job ``slot``; its result."""
    name, *flags = controller.split("+")
    out = root / f"{controller}-{d.seed:03d}"
    out.mkdir(parents=True, exist_ok=True)
    true_af = out / "true.toml"
    true_af.write_text(airframe_toml(d), "utf-8")
    client_port = PORT_BASE + slot
    flight = None
    sim = _start(
        [sys.executable, "-m", "sim_bridge", "--offboard-port", str(client_port + 40),
         "--offboard-remote", str(client_port), "--lockstep", "--no-gcs",
         "--quiet", "--airframe", str(true_af), "--wind=" + ",".join(f"{w:.6f}" for w in d.wind)],
        stdout=subprocess.DEVNULL, stderr=(out / "sim.log").open("w"))
    try:
        time.sleep(SIM_START_S)
        t0 = time.monotonic()
        flight = _start(
            [sys.executable, "-m", "offboard", "fly", "--connect",
             f"udpin://127.0.0.1:{client_port}", "--controller", name, *(f"--{f}" for f in flags),
             "--trajectory", "figure8", "--duration", str(duration), "--out", str(out / "flight"),
             "--no-plots", *(["--policy", str(policy)] if policy and name == "dea-learned"
                             else [])], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
            text=True)
        _, stderr = flight.communicate(timeout=600)
        wall = time.monotonic() - t0
    finally:
        _stop(sim)
        if flight is not None:
            _stop(flight)
    summary_file = out / "flight" / "summary.json"
    summary = json.loads(summary_file.read_text("utf-8")) if summary_file.exists() else {}
    err = summary.get("max_error_m")
    return {"controller": controller, "draw": asdict(d), "exit": flight.returncode,
            "max_error_m": err if isinstance(err, (int, float)) else None,
            "rms_error_m": summary.get("rms_error_m"), "wall_s": wall,
            "reason": stderr.strip().splitlines()[-1] if flight.returncode else ""}


def report(results: list[dict], success_m: float) -> dict:
    """Per controller: flights, successes, aborts and the completed flights' error quantiles."""
    table = {}
    for c in dict.fromkeys(r["controller"] for r in results):
        rs = [r for r in results if r["controller"] == c]
        done = [r["max_error_m"] for r in rs if r["exit"] == 0 and r["max_error_m"] is not None]
        ok = sum(e < success_m for e in done)
        q = np.percentile(done, [50, 90, 100]) if done else [math.nan] * 3
        table[c] = {"flights": len(rs), "success": ok, "aborted": len(rs) - len(done),
                    "median_m": float(q[0]), "p90_m": float(q[1]), "max_m": float(q[2])}
    return table


def histogram(results: list[dict], path: Path, success_m: float) -> None:
    """The completed flights' maximum load errors (log scale), one series per controller."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    errs = [r["max_error_m"] for r in results if r["exit"] == 0 and r["max_error_m"]]
    lo, hi = (min(errs), max(errs)) if errs else (1e-3, 1.0)
    bins = np.geomspace(min(lo, success_m / 10), max(hi, success_m * 10), 30)
    for c in dict.fromkeys(r["controller"] for r in results):
        e = [r["max_error_m"] for r in results
             if r["controller"] == c and r["exit"] == 0 and r["max_error_m"]]
        aborted = sum(r["controller"] == c and r["exit"] != 0 for r in results)
        ax.hist(e, bins=bins, alpha=0.5, label=f"{c} ({aborted} aborted)")
    ax.axvline(success_m, color="k", ls="--", lw=1, label=f"success < {success_m * 100:g} cm")
    ax.set_xscale("log")
    ax.set_xlabel("max load error after the transient (m)")
    ax.set_ylabel("flights")
    ax.set_title("figure-8, true vehicle drawn around the nominal one")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--flights", type=int, default=24)
    ap.add_argument("--controllers", default="dea,geometric,cascaded")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0, help="first draw's seed")
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--success-cm", type=float, default=5.0)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--policy", type=Path, default=None,
                    help="policy file of dea-learned (default the shipped one)")
    ns = ap.parse_args(argv)
    root = ns.out or Path(tempfile.mkdtemp(prefix="monte-carlo-"))
    root.mkdir(parents=True, exist_ok=True)
    jobs = [(draw(ns.seed + i), c) for c in ns.controllers.split(",") for i in range(ns.flights)]
    results: list[dict] = []
    free_slots: queue.Queue[int] = queue.Queue()
    for slot in range(ns.jobs):
        free_slots.put(slot)

    def fly_on_a_free_slot(d: Draw, controller: str) -> dict:
        slot = free_slots.get()
        try:
            return fly(d, controller, slot, ns.duration, root, ns.policy)
        finally:
            free_slots.put(slot)

    pool = ThreadPoolExecutor(ns.jobs)
    futures = [pool.submit(fly_on_a_free_slot, d, c) for d, c in jobs]
    try:
        for k, f in enumerate(futures, 1):
            r = f.result()
            results.append(r)
            e = r["max_error_m"]
            print(f"[{k}/{len(jobs)}] {r['controller']:11s} seed {r['draw']['seed']:3d}: "
                  + (f"max error {e * 100:7.2f} cm" if r["exit"] == 0 and e is not None
                     else f"aborted ({r['reason']})"), flush=True)
    except KeyboardInterrupt:  # stop the flights in the air: their ports are freed
        _STOPPING.set()
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in list(_RUNNING):
            _stop(proc)
        print(f"interrupted after {len(results)} of {len(jobs)} flights", file=sys.stderr)
        return 130
    pool.shutdown()
    success_m = ns.success_cm / 100.0
    table = report(results, success_m)
    w = max(10, *(len(c) for c in table))
    print(f"\n{'controller':{w}s} {'success':>9s} {'aborted':>8s} {'median':>9s} {'p90':>9s} "
          f"{'max':>9s}   (completed flights' max load error, cm)")
    for c, t in table.items():
        print(f"{c:{w}s} {t['success']:4d}/{t['flights']:<4d} {t['aborted']:8d} "
              f"{t['median_m'] * 100:9.2f} {t['p90_m'] * 100:9.2f} {t['max_m'] * 100:9.2f}")
    (root / "results.json").write_text(json.dumps({"table": table, "flights": results},
                                                  indent=1), "utf-8")
    histogram(results, root / "histogram.png", success_m)
    print(f"\nresults: {root / 'results.json'}, histogram: {root / 'histogram.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
