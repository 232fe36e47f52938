"""Table and figures of docs/comparison.md's flight results, from six ``sls fly`` runs.

    .venv/bin/python docs/figures/comparison.py [RUNS_DIR] [--no-fly]

flies the figure-8 and the step with each controller (dea, geometric, cascaded) against the
embedded lockstep simulator into RUNS_DIR/fig8-<controller>/ and RUNS_DIR/step-<controller>/
(default runs/cmp; about a minute on two cores), prints the Markdown table of the results and
redraws docs/figures/comparison-figure8.png and comparison-step.png. ``--no-fly`` makes the
table and figures from flights already in RUNS_DIR.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from offboard.control.interface import step_metrics  # noqa: E402
from offboard.flight.log import read_log  # noqa: E402

CONTROLLERS = ("dea", "geometric", "cascaded")
# case: (its name in the table, the trajectory's ``sls fly`` arguments, plot title)
CASES = {
    "fig8": ("figure-8", ["--trajectory", "figure8", "--duration", "20"],
             "figure-8 (3.19 shape), 20 s"),
    "step": ("step", ["--trajectory", "setpoint", "1", "1", "-2.5", "--duration", "10"],
             "step (1, 1, -2.5) m"),
}
HEADER = ("| case | controller | RMS (cm) | max (cm) | max, whole OFFBOARD (cm) | "
          "max cable angle (deg) | saturated (% steps) | min ū (N) | degraded steps | "
          "settling 10 % (s) | overshoot (%) |\n"
          "|---|---|---|---|---|---|---|---|---|---|---|")


def fly(out: Path, controller: str, trajectory: list[str]) -> None:
    """Fly one flight with ``sls fly`` into ``out``.

    Parameters
    ----------
    out : pathlib.Path
        Output folder of the flight (log, summary, plots).
    controller : str
        ``dea``, ``geometric`` or ``cascaded``.
    trajectory : list of str
        The trajectory's ``sls fly`` arguments.
    """
    cmd = [sys.executable, "-m", "offboard", "fly", "--controller", controller, *trajectory,
           "--out", str(out)]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        tail = res.stderr.strip().splitlines()[-1:] or ["no message"]
        raise SystemExit(f"comparison.py: error: {' '.join(cmd[2:])} failed: {tail[0]}")


def _offboard(records: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    steps = [r for r in records if r["kind"] == "step" and r["phase"] == "offboard"]
    return np.array([r["tau"] for r in steps]), np.array([r["err"] for r in steps])


def step_response(records: list[dict]) -> tuple[float, float]:
    """Settling and overshoot of the load along the step's direction.

    Parameters
    ----------
    records : list of dict
        A step flight's log records (``offboard.flight.log.read_log``).

    Returns
    -------
    tuple of float
        (10 % settling time after the step, s; overshoot as a fraction of the step).
    """
    steps = [r for r in records if r["kind"] == "step" and r["phase"] == "offboard"]
    target = np.array(steps[-1]["ref"][:3])
    after = [r for r in steps if np.allclose(r["ref"][:3], target)]
    t = np.array([r["tau"] for r in after])
    p = np.array([r["x"][:3] for r in after])
    d = target - p[0]
    e = (target - p) @ (d / np.linalg.norm(d))
    return step_metrics(t - t[0], e, band=0.1)


def table_row(case: str, controller: str, records: list[dict]) -> str:
    """One row of the results table from a flight's log.

    Parameters
    ----------
    case : str
        ``fig8`` or ``step``.
    controller : str
        The controller flown.
    records : list of dict
        The flight's log records; the last one is the summary.

    Returns
    -------
    str
        The Markdown row, figures rounded as the table prints them.
    """
    s = records[-1]
    thrust = "n/a" if s["min_thrust_n"] is None else f"{s['min_thrust_n']:.2f}"
    if case == "step":
        settle, over = step_response(records)
        extra = f" {settle:.2f} | {100 * over:.0f} |"
    else:
        extra = " – | – |"
    return (f"| {CASES[case][0]} | {controller} | {100 * s['rms_error_m']:.2f} | "
            f"{100 * s['max_error_m']:.2f} | {100 * s['max_error_all_m']:.2f} | "
            f"{s['max_cable_angle_deg']:.1f} | {s['saturated_pct']:.1f} | {thrust} | "
            f"{s['degraded_steps']} |{extra}")


def main(argv: list[str]) -> int:
    """Fly (unless ``--no-fly``), print the table, draw the figures; the exit status."""
    parser = argparse.ArgumentParser(prog="comparison.py", description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="?", default="runs/cmp", type=Path,
                        help="folder of the flights (default runs/cmp)")
    parser.add_argument("--no-fly", action="store_true",
                        help="use the flights already in RUNS_DIR")
    args = parser.parse_args(argv)
    here = Path(__file__).parent
    rows = []
    for case, (_, trajectory, title) in CASES.items():
        fig, ax = plt.subplots(figsize=(8, 3.6))
        for c in CONTROLLERS:
            d = args.runs / f"{case}-{c}"
            if not args.no_fly:
                fly(d, c, trajectory)
            if not (d / "flight.jsonl").exists():
                parser.error(f"no flight in {d} (run without --no-fly)")
            recs = read_log(d / "flight.jsonl")
            tau, err = _offboard(recs)
            ax.semilogy(tau, np.maximum(100 * err, 1e-3), lw=0.9, label=c)
            rows.append(table_row(case, c, recs))
        ax.set_title(title)
        ax.set_xlabel("time since OFFBOARD (s)")
        ax.set_ylabel("load error (cm)")
        ax.grid(alpha=0.3, which="both")
        ax.legend()
        fig.tight_layout()
        fig.savefig(here / f"comparison-{'figure8' if case == 'fig8' else 'step'}.png", dpi=110)
        plt.close(fig)
    print(HEADER)
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
