"""The figure-8 flown over an impaired link: load-tracking error and outcome per loss and delay.

For each loss probability and delay, ``sls sim --impair loss=P,delay=D,seed=S`` (both directions
of the link: each datagram lost with probability P, the others held D seconds) runs in its own
process on free loopback ports, and ``sls fly --connect`` flies the DEA figure-8 against it. The
table gives, per cell, the outcome (``complete``, or ``aborted`` and why), the RMS and maximum
load error after the transient, and the wall time of the whole flight. In real time (the
default) the delays are wall-clock seconds; ``--lockstep`` runs the simulator in lockstep, where
they are simulated seconds.

    .venv/bin/python benchmarks/bench_lossy_link.py                     # 4 x 3 cells, ~10 min
    .venv/bin/python benchmarks/bench_lossy_link.py --loss 0.2 --delay 0.05
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FLIGHT_TIMEOUT_S = 600.0


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def fly_once(loss: float, delay: float, ns: argparse.Namespace, out: Path) -> dict:
    """One flight against an impaired simulator.

    Parameters
    ----------
    loss : float
        Probability that a datagram is lost, each way.
    delay : float
        How long each datagram is held, s, each way.
    ns : argparse.Namespace
        The command line (seed, duration, controller, lockstep).
    out : Path
        The flight's output folder.

    Returns
    -------
    dict
        ``summary.json`` of the flight (``outcome`` ``none`` when it wrote none) and ``wall_s``.
    """
    client, sim_port = _free_port(), _free_port()
    spec = f"loss={loss:g},delay={delay:g},seed={ns.seed}"
    sim_cmd = [sys.executable, "-m", "sim_bridge", "--offboard-port", str(sim_port),
               "--offboard-remote", str(client), "--no-gcs", "--quiet", "--impair", spec]
    if ns.lockstep:
        sim_cmd.append("--lockstep")
    out.mkdir(parents=True, exist_ok=True)
    with (out / "sim.log").open("w") as log:
        sim = subprocess.Popen(sim_cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=log,
                               cwd=ROOT)
        try:
            start = time.monotonic()
            fly = subprocess.run(
                [sys.executable, "-m", "offboard", "fly", "--connect",
                 f"udpin://127.0.0.1:{client}", "--out", str(out), "--no-plots",
                 "--trajectory", "figure8", "--duration", str(ns.duration),
                 "--controller", ns.controller],
                capture_output=True, text=True, cwd=ROOT, timeout=FLIGHT_TIMEOUT_S)
            wall = time.monotonic() - start
        finally:
            sim.terminate()
            try:
                sim.wait(5.0)
            except subprocess.TimeoutExpired:
                sim.kill()
                sim.wait()
    path = out / "summary.json"
    s = json.loads(path.read_text()) if path.exists() else {"outcome": "none",
                                                             "reason": fly.stderr[-200:]}
    s["wall_s"] = wall
    return s


def _cm(v: float | None) -> str:
    return "n/a" if v is None else f"{100 * v:.2f}"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--loss", type=float, nargs="+", default=[0.0, 0.05, 0.1, 0.2],
                   help="loss probabilities, each way (default 0 0.05 0.1 0.2)")
    p.add_argument("--delay", type=float, nargs="+", default=[0.0, 0.02, 0.05],
                   help="delays, s, each way (default 0 0.02 0.05)")
    p.add_argument("--seed", type=int, default=1, help="the impairment's seed (default 1)")
    p.add_argument("--duration", type=float, default=20.0,
                   help="seconds of figure-8 after the transfer (default 20)")
    p.add_argument("--controller", choices=("dea", "geometric", "cascaded"), default="dea")
    p.add_argument("--lockstep", action="store_true",
                   help="the simulator in lockstep (delays in simulated time)")
    ns = p.parse_args()
    clock = "lockstep, simulated-time delays" if ns.lockstep else "real time"
    print(f"figure-8, {ns.controller}, {ns.duration:g} s, sls sim --impair (both ways, seed "
          f"{ns.seed}, {clock})\n")
    print("| loss each way | delay each way | outcome | RMS error (cm) | max error (cm) | "
          "max over OFFBOARD (cm) | wall (s) |")
    print("|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for loss in ns.loss:
            for delay in ns.delay:
                s = fly_once(loss, delay, ns, Path(tmp) / f"{loss:g}-{delay:g}")
                outcome = s["outcome"] + (f": {s['reason']}" if s.get("reason") else "")
                print(f"| {100 * loss:g} % | {1e3 * delay:g} ms | {outcome} | "
                      f"{_cm(s.get('rms_error_m'))} | {_cm(s.get('max_error_m'))} | "
                      f"{_cm(s.get('max_error_all_m'))} | {s['wall_s']:.0f} |", flush=True)


if __name__ == "__main__":
    main()
