"""``sls evaluate``: a learned correction measured as the thesis' Figs 4.8-4.14 (Chapter 4).

Writes PNGs and ``evaluation.json`` to ``--out`` and prints the figures: the training curves of
``--runs`` folders (200-episode moving average of the return, steps per episode: Figs 4.8,
4.9); validation episodes from random initial conditions (Fig. 4.10) with the nominal law, the
least-squares correction (thesis 4.30, fitted here), the policy and the exact correction; the
figure-8 on the thesis' plant with and without learning (Figs 4.11, 4.12), with a constant
disturbance (Fig. 4.13) and, for the thesis' footnote 15, the nominal law with exact parameters
under it; the nominal and the learned law against the independent plant with the mismatch as
flown, each with and without the online mass estimate of the thrust; the conventional problem
(4.32) of a ``--conventional`` run folder (Fig. 4.14).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from offboard.cli.args import ArgumentParser, positive_float
from offboard.cli.train import parse_uncertainty_text

THESIS_DISTURBANCE = (1.0, -1.5, -1.0)
CONTROLLERS = ("nominal", "least squares", "learned", "ideal")
#: The flights against the independent plant: (name, actor, estimate_mass; None: the
#: controller's default, off for the nominal law, on for the learned one).
AS_FLOWN = (("nominal", "nominal", None), ("nominal, mass estimate", "nominal", True),
            ("learned", "learned", None), ("learned, no mass estimate", "learned", False))


def _disturbance(text: str) -> tuple[float, float, float]:
    try:
        d = tuple(float(v) for v in text.split(","))
    except ValueError:
        d = ()
    if len(d) != 3 or not all(math.isfinite(v) for v in d):
        raise argparse.ArgumentTypeError(f"expected three finite numbers D1,D2,D3, got {text!r}")
    return d  # type: ignore[return-value]


def _clean(value: Any) -> Any:
    """JSON-safe: NaN and infinities as null."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _training(runs: list[Path], out: Path, report: dict[str, Any]) -> dict[str, Any]:
    from offboard.learning import figures
    from offboard.learning.evaluate import read_run

    data = {str(r): read_run(r) for r in runs}
    report["training"] = {
        label: {"episodes": float(d["episodes"][-1]), "steps": float(d["steps"][-1]),
                "seconds": float(d["seconds"][-1]), "reward_ma200": float(d["reward"][-1]),
                "steps_per_episode": float(d["length"][-1]), "ell": float(d["ell"][-1]),
                "full_length": float(d["full"][-1])} for label, d in data.items()}
    figures.training_curves(data, "reward", "return, mean of the last 200 episodes",
                            "training (Fig. 4.8)", out / "fig4_8_training_reward.png")
    figures.training_curves(data, "length", "steps per episode, mean of the last 200",
                            "training (Fig. 4.9)", out / "fig4_9_steps_per_episode.png")
    return data


def _conventional(folder: Path, linear: dict[str, Any], uncertainty: Any, args: Any,
                  out: Path, report: dict[str, Any]) -> None:
    from offboard.learning import figures
    from offboard.learning.evaluate import fly_figure8, read_run, run_episodes
    from offboard.learning.policy import load_policy

    run = read_run(folder)
    kind = {"reward": "tracking", "action": "inputs"}
    entry: dict[str, Any] = {"episodes": float(run["episodes"][-1]),
                             "steps": float(run["steps"][-1]),
                             "seconds": float(run["seconds"][-1]),
                             "reward_ma200": float(run["reward"][-1]),
                             "steps_per_episode": float(run["length"][-1]),
                             "full_length": float(run["full"][-1])}
    if (folder / "policy.npz").is_file():
        policy = load_policy(folder / "policy.npz", action="inputs")
        entry["validation"] = run_episodes(policy, uncertainty, args.episodes, args.seed,
                                           **kind).summary()
        entry["figure8"] = fly_figure8(policy, uncertainty, args.seconds, **kind).summary()
    entry["validation_untrained"] = run_episodes(None, uncertainty, args.episodes, args.seed,
                                                 **kind).summary()  # hover thrust, no torque
    report["conventional"] = entry
    curves = {f"conventional (4.32): {folder}": run,
              **{f"linearization (4.29): {k}": v for k, v in linear.items()}}
    figures.training_curves(curves, "length", "steps per episode, mean of the last 200",
                            "sample efficiency, same agent and budget (Fig. 4.14)",
                            out / "fig4_14_conventional.png")
    figures.training_curves(curves, "reward", "return, mean of the last 200 episodes (each "
                            "problem's reward)", "average reward, same agent and budget "
                            "(Fig. 4.14)", out / "fig4_14_conventional_reward.png")


def _validation(actors: dict[str, Any], uncertainty: Any, args: Any, progress: Any,
                out: Path, report: dict[str, Any]) -> dict[str, Any]:
    from offboard.learning import figures
    from offboard.learning.evaluate import run_episodes

    episodes = {}
    for name, actor in actors.items():
        progress.advance(f"validation: {name}")
        episodes[name] = run_episodes(actor, uncertainty, args.episodes, args.seed)
    report["validation"] = {k: v.summary() for k, v in episodes.items()}
    figures.validation(episodes, out / "fig4_10_validation.png")
    return episodes


def _flights(actors: dict[str, Any], uncertainty: Any, args: Any, progress: Any, out: Path,
             report: dict[str, Any]) -> None:
    from offboard.learning import figures
    from offboard.learning.evaluate import fly_as_flown, fly_figure8

    flights = {}
    for name, actor in actors.items():
        progress.advance(f"figure-8: {name}")
        flights[name] = fly_figure8(actor, uncertainty, args.seconds)
    report["figure8"] = {k: v.summary() for k, v in flights.items()}
    shown = {k: flights[k] for k in ("nominal", "learned")}
    figures.path_3d(shown, "figure-8, thesis plant (Fig. 4.11)", out / "fig4_11_figure8_3d.png")
    figures.errors(shown, "figure-8, thesis plant (Fig. 4.12)", out / "fig4_12_figure8_errors.png")

    d, seconds = args.disturbance, args.disturbance_seconds
    disturbed = {}
    for name in ("nominal", "learned", "least squares"):
        progress.advance(f"disturbance: {name}")
        disturbed[name] = fly_figure8(actors[name], uncertainty, seconds, disturbance=d)
    progress.advance("footnote 15")
    disturbed["exact, nominal law"] = fly_figure8(None, None, seconds, disturbance=d)
    exact_flown = fly_as_flown(None, {}, seconds, d_q=d)
    report["disturbance"] = {"d_q": list(d), "seconds": seconds}
    for name, f in [*disturbed.items(), ("exact, nominal law, independent plant", exact_flown)]:
        windows = [float(f.error[(f.t > a) & (f.t <= a + 10.0)].max())
                   for a in np.arange(0.0, f.t[-1], 10.0)]
        report["disturbance"][name] = {**f.summary(), "max_per_10s": windows}
    figures.errors(disturbed, f"figure-8 with d_q = {list(d)} N (Fig. 4.13)",
                   out / "fig4_13_disturbance_errors.png")

    fixed = all(isinstance(v, (int, float)) for v in uncertainty.values())
    if fixed and set(uncertainty) <= {"m_q", "m_p", "L", "g"}:
        as_flown = {}
        for name, actor, estimate in AS_FLOWN:
            progress.advance(f"as flown: {name}")
            as_flown[name] = fly_as_flown(actors[actor], uncertainty, args.seconds,
                                          estimate_mass=estimate)
        report["as_flown"] = {k: v.summary() for k, v in as_flown.items()}
        figures.errors(as_flown, "figure-8 as flown: controllers of the nominal model, "
                       "independent plant", out / "figure8_as_flown_errors.png")
    else:
        progress.advance("as flown: skipped", len(AS_FLOWN))


def _goals(report: dict[str, Any]) -> dict[str, Any]:
    v, f = report["validation"], report["figure8"]
    ratio = v["nominal"]["ell_mean"] / v["learned"]["ell_mean"]
    goals = {"mean_ell_ratio": ratio, "mean_ell_10x": ratio >= 10.0,
             "full_length": v["learned"]["full_length"],
             "full_length_95": v["learned"]["full_length"] >= 0.95,
             "tracking_tail_m": f["learned"]["tail_error"],
             "tracking_10mm": f["learned"]["tail_error"] <= 0.010}
    if "as_flown" in report:
        flown = report["as_flown"]["learned"]
        goals["as_flown_tail_m"] = flown["tail_error"]
        goals["as_flown_ran_s"] = flown["ran"]
        goals["as_flown_10mm"] = flown["ran"] >= report["seconds"] - 1e-6 and (
            flown["tail_error"] <= 0.010)
    return goals


def _print(report: dict[str, Any]) -> None:
    v = report["validation"]
    print(f"validation, {report['episodes']} episodes (seed {report['seed']}), "
          f"uncertainty {report['uncertainty']}:")
    print(f"  {'':<14}{'ell mean':>10}{'>0.1 s':>10}{'median':>10}{'p90':>10}{'return':>8}"
          f"{'full':>6}{'err mm':>8}{'cost s':>8}")
    for name, s in v.items():
        cost = report["cost_s"].get(name)
        print(f"  {name:<14}{s['ell_mean']:>10.3g}{s['ell_mean_settled']:>10.3g}"
              f"{s['ell_median']:>10.3g}{s['ell_p90']:>10.3g}"
              f"{s['return_mean']:>8.0f}{100 * s['full_length']:>5.0f}%"
              f"{1e3 * s['position_error_mean']:>8.1f}"
              f"{'' if cost is None else f'{cost:.1f}':>8}")
    q = report["least_squares"]
    print(f"least squares: {q['features']} basis functions, {q['samples']:,} logged states, "
          f"{q['collect_s']:.1f} s logging + {q['fit_s']:.2f} s fit; logged mean loss "
          f"{q['ell_train_nominal']:.3g} -> {q['ell_train']:.3g}; |A_p alpha_n - I| <= "
          f"{q['metric_deviation']:.3g}")
    groups = [("figure8", f"figure-8 {report['seconds']:g} s, thesis plant"),
              ("disturbance", f"figure-8 with d_q = {report['disturbance']['d_q']} N"),
              ("as_flown", "figure-8 as flown (controllers of the nominal model, independent "
               "plant)")]
    for key, title in groups:
        if key not in report:
            continue
        print(f"{title}: ran s, max error mm, last 5 s max / rms mm, ell median")
        for name, s in report[key].items():
            if isinstance(s, dict):
                print(f"  {name:<40}{s['ran']:>7.2f}{1e3 * s['max_error']:>9.1f}"
                      f"{1e3 * s['tail_error']:>9.1f}{1e3 * s['tail_rms']:>8.1f}"
                      f"{s['ell_median']:>10.3g}")
                if "max_per_10s" in s:
                    print(f"  {'':<40}largest error per 10 s, mm: "
                          + " ".join(f"{1e3 * v:.0f}" for v in s["max_per_10s"]))
    for label, t in report.get("training", {}).items():
        print(f"training {label}: {t['episodes']:.0f} episodes, {t['steps']:.0f} steps, "
              f"{t['seconds']:.0f} s; return (200-episode mean) {t['reward_ma200']:.0f}, "
              f"{t['steps_per_episode']:.0f} steps per episode")
    if "conventional" in report:
        c = report["conventional"]
        u = c["validation_untrained"]
        print(f"conventional (4.32): {c['episodes']:.0f} episodes, {c['steps']:.0f} steps; "
              f"return {c['reward_ma200']:.1f}, {c['steps_per_episode']:.0f} steps per episode"
              + (f"; validation return {c['validation']['return_mean']:.0f} (untrained "
                 f"{u['return_mean']:.0f}), {100 * c['validation']['full_length']:.0f} % full "
                 f"(untrained {100 * u['full_length']:.0f} %), figure-8 ran "
                 f"{c['figure8']['ran']:.2f} s" if "validation" in c else ""))
    g = report["goals"]
    print(f"goals: mean ell {g['mean_ell_ratio']:.3g}x below nominal (10x: "
          f"{'met' if g['mean_ell_10x'] else 'not met'}); {100 * g['full_length']:.0f} % full "
          f"length (95 %: {'met' if g['full_length_95'] else 'not met'}); figure-8 last 5 s "
          f"{1e3 * g['tracking_tail_m']:.1f} mm (10 mm: "
          f"{'met' if g['tracking_10mm'] else 'not met'})"
          + (f"; as flown, last 5 s {1e3 * g['as_flown_tail_m']:.1f} mm, ran "
             f"{g['as_flown_ran_s']:.2f} s (10 mm: {'met' if g['as_flown_10mm'] else 'not met'})"
             if "as_flown_tail_m" in g else ""))


def main(argv: list[str]) -> int:
    """Run ``sls evaluate``.

    Parameters
    ----------
    argv : list of str
        The arguments after ``evaluate``.

    Returns
    -------
    int
        0 when written.
    """
    parser = ArgumentParser(prog="sls evaluate", description=__doc__.split("\n\n")[0])
    parser.add_argument("--policy", type=Path, required=True, help="policy file (policy.npz)")
    parser.add_argument("--out", type=Path, required=True, help="folder for PNGs and JSON")
    parser.add_argument("--uncertainty", default="m_q=0.8",
                        help="nominal/true factors, e.g. m_q=0.8")
    parser.add_argument("--episodes", type=int, default=100, help="validation episodes")
    parser.add_argument("--seed", type=int, default=12345, help="seed of the validation")
    parser.add_argument("--seconds", type=positive_float, default=40.0,
                        help="length of the figure-8 flights, s")
    parser.add_argument("--disturbance", type=_disturbance, default=THESIS_DISTURBANCE,
                        metavar="D1,D2,D3", help="constant force on the vehicle, N (NED)")
    parser.add_argument("--disturbance-seconds", type=positive_float, default=120.0,
                        help="length of the flights with the disturbance, s")
    parser.add_argument("--lsq-episodes", type=int, default=64,
                        help="nominal-law rollouts the least-squares fit is made from")
    parser.add_argument("--runs", type=Path, nargs="+", default=[], metavar="DIR",
                        help="training run folders (their progress.csv)")
    parser.add_argument("--conventional", type=Path, metavar="DIR",
                        help="a run of the conventional problem (--reward tracking "
                             "--action inputs)")
    args = parser.parse_args(argv)
    if args.episodes < 1 or args.lsq_episodes < 1:
        parser.error("--episodes and --lsq-episodes must be >= 1")
    if importlib.util.find_spec("gymnasium") is None:
        raise ValueError("sls evaluate needs the learn extra: pip install -e '.[learn]'")
    uncertainty = parse_uncertainty_text(args.uncertainty)
    from offboard.learning.baseline import fit_least_squares
    from offboard.learning.evaluate import Progress, read_run
    from offboard.learning.policy import load_policy
    from offboard.learning.uncertainty import parse_uncertainty

    parse_uncertainty(uncertainty)  # a bad one is one line before any work
    policy = load_policy(args.policy)
    runs = [r for r in args.runs]
    for folder in [*runs, *([args.conventional] if args.conventional else [])]:
        if not (folder / "progress.csv").is_file():
            raise ValueError(f"{folder}: no progress.csv (not a training run folder)")
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    report: dict[str, Any] = {"policy": str(args.policy), "uncertainty": uncertainty,
                              "episodes": args.episodes, "seed": args.seed,
                              "seconds": args.seconds}
    linear = _training(runs, out, report) if runs else {}
    progress = Progress(1 + len(CONTROLLERS) * 2 + 4 + len(AS_FLOWN)
                        + (1 if args.conventional else 0),
                        "sls evaluate")
    progress.advance("least-squares fit")
    lsq, fit = fit_least_squares(uncertainty, episodes=args.lsq_episodes, seed=args.seed + 1)
    report["least_squares"] = fit
    actors = {"nominal": None, "least squares": lsq, "learned": policy, "ideal": "ideal"}
    t0 = time.perf_counter()
    _validation(actors, uncertainty, args, progress, out, report)
    report["validation_s"] = time.perf_counter() - t0
    _flights(actors, uncertainty, args, progress, out, report)
    if args.conventional:
        progress.advance("conventional")
        _conventional(args.conventional, linear, uncertainty, args, out, report)
    progress.advance("done", progress.total)
    own = args.policy.parent / "progress.csv"  # the policy's own run, where it is in one
    report["cost_s"] = {"nominal": 0.0, "least squares": fit["collect_s"] + fit["fit_s"],
                        "learned": (float(read_run(own.parent)["seconds"][-1])
                                    if own.is_file() else None), "ideal": None}
    report["goals"] = _goals(report)
    (out / "evaluation.json").write_text(json.dumps(_clean(report), indent=1) + "\n")
    _print(report)
    print(f"wrote {out / 'evaluation.json'} and the figures in {out}")
    return 0
