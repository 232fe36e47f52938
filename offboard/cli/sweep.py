"""``sls sweep``: PPO's hyperparameters one at a time on Ray Tune (thesis §4.3.1, Table 4.1).

Each trial trains the base preset with one parameter changed and validates the policy; the
table goes to ``--out``/sweep.csv and stdout, the thesis-style figures (Figs 4.5-4.7, one per
set of parameters) to ``--out``/fig4_5_set1.png ... Local by default (``--num-cpus``),
``--address`` for an existing Ray cluster. Needs the ``sweep`` extra (Ray Tune).
"""

from __future__ import annotations

import csv
import importlib.util
import math
import sys
from pathlib import Path

from offboard.cli.args import ArgumentParser
from offboard.cli.train import PRESET_NAMES, parse_uncertainty_text


def have_ray() -> bool:
    """Return whether Ray Tune is installed (the ``sweep`` extra).

    Returns
    -------
    bool
        True when the ``ray`` package can be imported (it is not imported here).
    """
    return importlib.util.find_spec("ray") is not None


def _values(text: str) -> list[float | str]:
    out: list[float | str] = []
    for item in filter(None, (s.strip() for s in text.split(","))):
        try:
            v = float(item)
            out.append(int(v) if v.is_integer() and "." not in item and "e" not in item else v)
        except ValueError:
            out.append(item)
    return out


def main(argv: list[str]) -> int:
    """Run ``sls sweep``.

    Parameters
    ----------
    argv : list of str
        The arguments after ``sweep``.

    Returns
    -------
    int
        0 when every trial ran (a failed trial is a row with its status), 2 without Ray.
    """
    from offboard.learning.sweep import COLUMNS, SETS, TABLE_4_1

    parser = ArgumentParser(prog="sls sweep", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True, help="folder of the sweep")
    parser.add_argument("--params", default=None,
                        help=f"comma-separated, of: {', '.join(TABLE_4_1)} (default: --set's)")
    parser.add_argument("--set", choices=sorted(SETS), action="append", dest="sets",
                        help="the parameters of the thesis' Fig. 4.5 (1), 4.6 (2), 4.7 (3); "
                             "repeatable; default all")
    parser.add_argument("--values", default=None, help="comma-separated values (one --params)")
    parser.add_argument("--uncertainty", default="m_p=0.8",
                        help="nominal/true factors (the thesis sweeps at m_p=0.8)")
    parser.add_argument("--preset", choices=PRESET_NAMES, default="default")
    parser.add_argument("--envs", type=int, default=None, help="environments per trial")
    parser.add_argument("--steps", type=int, default=200_000, help="env-steps per trial")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episodes", type=int, default=32, help="validation episodes per trial")
    parser.add_argument("--metric", choices=("ell_mean", "ell_median", "return_mean"),
                        default="ell_median", help="plotted and ranked by")
    parser.add_argument("--num-cpus", type=int, default=2, help="CPUs of the local Ray")
    parser.add_argument("--address", default=None, help="an existing Ray cluster")
    args = parser.parse_args(argv)
    for name in ("steps", "episodes", "num_cpus"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1")
    if args.envs is not None and args.envs < 1:
        parser.error("--envs must be >= 1")
    if not have_ray():
        print("sls sweep needs Ray Tune: pip install -e '.[sweep]'", file=sys.stderr)
        return 2
    if importlib.util.find_spec("stable_baselines3") is None:
        raise ValueError("sls sweep needs the learn extra: pip install -e '.[learn]'")
    from offboard.learning import figures
    from offboard.learning.sweep import check, points, run
    from offboard.learning.uncertainty import parse_uncertainty

    uncertainty = parse_uncertainty_text(args.uncertainty)
    parse_uncertainty(uncertainty)
    if args.params:
        params = [p.strip() for p in args.params.split(",") if p.strip()]
    else:
        params = [p for s in (args.sets or sorted(SETS)) for p in SETS[s]]
    trials = points(params, _values(args.values) if args.values else None)
    check(trials, uncertainty=uncertainty, preset=args.preset, envs=args.envs, steps=args.steps)
    args.out.mkdir(parents=True, exist_ok=True)
    print(f"sls sweep: {len(trials)} trials of {args.steps:,} env-steps "
          f"({args.preset} preset), uncertainty {uncertainty}", file=sys.stderr, flush=True)
    rows = run(trials, args.out, uncertainty=uncertainty, preset=args.preset, envs=args.envs,
               steps=args.steps, seed=args.seed, episodes=args.episodes,
               num_cpus=args.num_cpus, address=args.address)
    with (args.out / "sweep.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        w.writerows(rows)
    print(f"{'set':<4}{'param':<15}{'value':>9}{'ell mean':>10}{'median':>10}{'return':>8}"
          f"{'full':>6}{'train s':>8}  status")
    for r in rows:
        print(f"{r['set']:<4}{r['param']:<15}{str(r['value']):>9}{r['ell_mean']:>10.3g}"
              f"{r['ell_median']:>10.3g}{r['return_mean']:>8.0f}"
              f"{100 * r['full_length']:>5.0f}%{r['train_s']:>8.1f}  {r['status']}")
    from offboard.learning.evaluate import run_episodes

    nominal = run_episodes(None, uncertainty, args.episodes, seed=12345).summary()
    print(f"{'':<4}{'nominal law':<24}{nominal['ell_mean']:>10.3g}{nominal['ell_median']:>10.3g}"
          f"{nominal['return_mean']:>8.0f}{100 * nominal['full_length']:>5.0f}%")
    ok = [r for r in rows if r["status"] == "ok" and math.isfinite(r[args.metric])]
    if ok:
        best = (max if args.metric == "return_mean" else min)(ok, key=lambda r: r[args.metric])
        print(f"best by {args.metric}: {best['param']} = {best['value']} "
              f"({best[args.metric]:.3g})")
    for s, names in SETS.items():
        mine = [p for p in names if p in params]
        if mine:
            fig = 5 + int(s) - 1
            figures.sweep_panels(rows, mine, args.metric, f"sweep, set {s} (Fig. 4.{fig})",
                                 args.out / f"fig4_{fig}_set{s}.png", nominal[args.metric])
    print(f"wrote {args.out / 'sweep.csv'} and the figures in {args.out}")
    return 0
