"""Figures and table of docs/comparison.md from six ``sls fly`` runs.

Run the flights (see docs/comparison.md), then:
    .venv/bin/python docs/figures/comparison.py RUNS_DIR
where RUNS_DIR holds fig8-<controller>/ and step-<controller>/ output folders. Writes
docs/figures/comparison-figure8.png and comparison-step.png and prints the Markdown table.
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from offboard.control.interface import step_metrics  # noqa: E402
from offboard.flight.log import read_log  # noqa: E402

CONTROLLERS = ("dea", "geometric", "cascaded")


def _offboard(records: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    steps = [r for r in records if r["kind"] == "step" and r["phase"] == "offboard"]
    return np.array([r["tau"] for r in steps]), np.array([r["err"] for r in steps])


def step_response(records: list[dict]) -> tuple[float, float]:
    """(10 % settling time s, overshoot fraction) of the load along the step's direction."""
    steps = [r for r in records if r["kind"] == "step" and r["phase"] == "offboard"]
    target = np.array(steps[-1]["ref"][:3])
    after = [r for r in steps if np.allclose(r["ref"][:3], target)]
    t = np.array([r["tau"] for r in after])
    p = np.array([r["x"][:3] for r in after])
    d = target - p[0]
    e = (target - p) @ (d / np.linalg.norm(d))
    return step_metrics(t - t[0], e, band=0.1)


def main(runs: Path) -> None:
    here = Path(__file__).parent
    rows = []
    for case, title in (("fig8", "figure-8 (3.19 shape), 20 s"), ("step", "step (1, 1, -2.5) m")):
        fig, ax = plt.subplots(figsize=(8, 3.6))
        for c in CONTROLLERS:
            d = runs / f"{case}-{c}"
            if not (d / "flight.jsonl").exists():
                continue
            recs = read_log(d / "flight.jsonl")
            tau, err = _offboard(recs)
            ax.semilogy(tau, np.maximum(100 * err, 1e-3), lw=0.9, label=c)
            s = recs[-1]
            thrust = "n/a" if s["min_thrust_n"] is None else f"{s['min_thrust_n']:.2f}"
            extra = ""
            if case == "step":
                settle, over = step_response(recs)
                extra = f" {settle:.2f} | {100 * over:.0f} |"
            else:
                extra = " – | – |"
            rows.append(f"| {case} | {c} | {100 * s['rms_error_m']:.2f} | "
                        f"{100 * s['max_error_m']:.2f} | {100 * s['max_error_all_m']:.2f} | "
                        f"{s['max_cable_angle_deg']:.1f} | {s['saturated_pct']:.1f} | {thrust} | "
                        f"{s['degraded_steps']} |{extra}")
        ax.set_title(title)
        ax.set_xlabel("time since OFFBOARD (s)")
        ax.set_ylabel("load error (cm)")
        ax.grid(alpha=0.3, which="both")
        ax.legend()
        fig.tight_layout()
        fig.savefig(here / f"comparison-{'figure8' if case == 'fig8' else 'step'}.png", dpi=110)
        plt.close(fig)
    print("| case | controller | RMS (cm) | max (cm) | max, whole OFFBOARD (cm) | "
          "max cable angle (deg) | saturated (% steps) | min ū (N) | degraded steps | "
          "settling 10 % (s) | overshoot (%) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    print("\n".join(rows))


if __name__ == "__main__":
    main(Path(sys.argv[1]))
