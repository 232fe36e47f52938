"""Hyperparameter sweeps of PPO on Ray Tune, one parameter at a time (thesis §4.3.1, Table 4.1).

:data:`TABLE_4_1` holds the thesis' value sets; :func:`points` turns a choice of parameters
into trials, each the base preset with one parameter changed (:func:`hyper`); :func:`run`
runs them as Ray Tune trials (one CPU each), locally (``ray.init(num_cpus=...)``) or on an
existing cluster (``address``), and returns one row per trial: the validation figures of the
trained policy (:func:`~offboard.learning.evaluate.run_episodes`) and the end of its training
curve. Needs the ``sweep`` extra (Ray Tune) and the ``learn`` extra.
"""

from __future__ import annotations

import io
import math
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

#: Thesis Table 4.1, by the name of the :class:`~offboard.learning.train.Preset` field (or the
#: network shape) it sets. Both learning-rate subsets are in ``actor_lr`` and ``critic_lr``;
#: the advantage normalization "moving" has no counterpart in Stable-Baselines3 (it normalizes
#: per minibatch, "current", or not at all, "none").
TABLE_4_1: dict[str, tuple[Any, ...]] = {
    "gamma": (0.7, 0.8, 0.9, 0.92, 0.998),
    "batch_size": (10, 20, 40, 64, 100),
    "advantage": ("none", "current"),
    "n_epochs": (1, 3, 5, 7, 10),
    "actor_lr": (1e-5, 1e-4, 1e-3, 1e-2, 0.05, 0.08, 0.1, 0.3, 0.5, 0.8, 1.0),
    "critic_lr": (1e-5, 1e-4, 1e-3, 1e-2, 0.05, 0.08, 0.1, 0.3, 0.5, 0.8, 1.0),
    "gae_lambda": (0.3, 0.5, 0.7, 0.97, 0.99),
    "critic_nodes": (30, 64, 100, 128, 200),
    "actor_nodes": (30, 64, 100, 128, 200),
    "critic_layers": (2, 3, 4, 5),
    "actor_layers": (2, 3, 4, 5),
    "clip_range": (0.1, 0.3, 0.5, 0.7, 0.9),
    "ent_coef": (1e-3, 5e-3, 1e-2, 0.05, 0.1),
    "n_steps": (200, 300, 400, 500, 600),
}
#: The thesis' figures of the sweep: Fig. 4.5 (Set1, as its panels), Figs 4.6 and 4.7 (Set2,
#: Set3: the thesis does not list their panels; here the network and the rest).
SETS: dict[str, tuple[str, ...]] = {
    "1": ("gamma", "batch_size", "advantage", "n_epochs", "actor_lr", "critic_lr"),
    "2": ("gae_lambda", "critic_nodes", "actor_nodes", "critic_layers", "actor_layers"),
    "3": ("clip_range", "ent_coef", "n_steps"),
}
METRICS = ("ell_mean", "ell_median", "return_mean", "full_length", "reward_ma200")
COLUMNS = ("set", "param", "value", *METRICS, "train_s", "status")


def hyper(param: str, value: Any, base: Any) -> dict[str, Any]:
    """Return the preset fields one swept value sets.

    Parameters
    ----------
    param : str
        A key of :data:`TABLE_4_1`.
    value : float, int or str
        Its value.
    base : Preset
        The preset it changes (for the network's other dimension).

    Returns
    -------
    dict
        {Preset field: value}.

    Raises
    ------
    ValueError
        For an unknown parameter or a bad value.
    """
    critic = base.critic_net or base.net
    if param == "advantage":
        if value not in ("none", "current"):
            raise ValueError(f"advantage must be none or current, got {value!r}")
        return {"normalize_advantage": value == "current"}
    if param in ("actor_nodes", "critic_nodes", "actor_layers", "critic_layers"):
        n = int(value) if isinstance(value, (int, float)) else 0
        if n < 1 or n != value:
            raise ValueError(f"{param} must be a positive integer, got {value!r}")
        net = base.net if param.startswith("actor") else critic
        shape = (n,) * len(net) if param.endswith("nodes") else (net[0],) * n
        return {"net" if param.startswith("actor") else "critic_net": shape}
    if param not in TABLE_4_1:
        raise ValueError(f"unknown parameter {param!r} (known: {', '.join(TABLE_4_1)})")
    if param in ("batch_size", "n_epochs", "n_steps"):
        if not isinstance(value, (int, float)) or int(value) != value or value < 1:
            raise ValueError(f"{param} must be a positive integer, got {value!r}")
        return {param: int(value)}
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{param} must be a number, got {value!r}") from None
    if not (math.isfinite(v) and v >= 0):
        raise ValueError(f"{param} must be a finite number >= 0, got {value!r}")
    return {param: v}


def points(params: Sequence[str], values: Sequence[Any] | None = None) -> list[dict[str, Any]]:
    """List the trials of a one-at-a-time sweep.

    Parameters
    ----------
    params : sequence of str
        Keys of :data:`TABLE_4_1`.
    values : sequence, optional
        The values (one parameter only); default the table's.

    Returns
    -------
    list of dict
        ``{"set", "param", "value"}`` per trial.

    Raises
    ------
    ValueError
        For an unknown parameter, or values with more than one parameter.
    """
    unknown = [p for p in params if p not in TABLE_4_1]
    if unknown or not params:
        raise ValueError(f"unknown parameter(s) {', '.join(unknown) or '(none given)'} (known: "
                         f"{', '.join(TABLE_4_1)})")
    if values is not None and len(params) != 1:
        raise ValueError("values go with one parameter")
    where = {p: s for s, names in SETS.items() for p in names}
    return [{"set": where[p], "param": p, "value": v}
            for p in params for v in (TABLE_4_1[p] if values is None else values)]


def trial(config: dict[str, Any]) -> dict[str, Any]:
    """Train and validate one trial (a Ray Tune function trainable; runs in a worker).

    Parameters
    ----------
    config : dict
        ``point`` (of :func:`points`), ``uncertainty``, ``preset``, ``envs``, ``steps``,
        ``seed``, ``episodes``, ``out`` (folder of the trials' runs).

    Returns
    -------
    dict
        The row (:data:`COLUMNS`); ``status`` ``ok`` or the error's first line (then the
        metrics are NaN).
    """
    from offboard.learning.evaluate import read_run, run_episodes
    from offboard.learning.train import PRESETS, TrainConfig, export_policy, train

    point = config["point"]
    row: dict[str, Any] = {**point, **dict.fromkeys(METRICS, math.nan), "train_s": math.nan}
    folder = Path(config["out"]) / f"{point['param']}={point['value']}"
    t0 = time.perf_counter()
    try:
        tc = TrainConfig(uncertainty=config["uncertainty"], preset=config["preset"],
                         envs=config["envs"], steps=config["steps"], seed=config["seed"],
                         hyper=hyper(point["param"], point["value"], PRESETS[config["preset"]]))
        model = train(tc, folder, stream=io.StringIO(), checkpoint_every=math.inf)
        row["train_s"] = time.perf_counter() - t0
        v = run_episodes(export_policy(model, tc), config["uncertainty"], config["episodes"],
                         seed=12345).summary()
        row.update({k: v[k] for k in METRICS if k in v})
        row["reward_ma200"] = float(read_run(folder)["reward"][-1])
        row["status"] = "ok"
    except Exception as exc:  # a diverging trial (NaN weights...) is a result, not a crash
        row["status"] = (str(exc).splitlines() or [type(exc).__name__])[0][:120]
    return row


def check(trials: list[dict[str, Any]], *, uncertainty: dict[str, Any], preset: str,
          envs: int | None, steps: int) -> None:
    """Check every trial's configuration (a bad one is one line before Ray starts).

    Parameters
    ----------
    trials : list of dict
        From :func:`points`.
    uncertainty, preset, envs, steps
        As :func:`run`.

    Raises
    ------
    ValueError
        For a bad preset, count or swept value.
    """
    from offboard.learning.train import PRESETS, TrainConfig

    if preset not in PRESETS:
        raise ValueError(f"preset must be one of {', '.join(PRESETS)}, got {preset!r}")
    for t in trials:
        TrainConfig(uncertainty=uncertainty, preset=preset, envs=envs, steps=steps,
                    hyper=hyper(t["param"], t["value"], PRESETS[preset])).preset_values()


def run(trials: list[dict[str, Any]], out: Path, *, uncertainty: dict[str, Any],
        preset: str = "default", envs: int | None = None, steps: int = 200_000, seed: int = 0,
        episodes: int = 32, num_cpus: int = 2, address: str | None = None,
        stream: Any = None) -> list[dict[str, Any]]:
    """Run a sweep's trials on Ray Tune, one CPU each.

    Parameters
    ----------
    trials : list of dict
        From :func:`points`.
    out : Path
        Folder: the trials' runs (``runs/``) and Ray's results (``ray/``).
    uncertainty : dict
        As ``make_vec_env`` (the thesis sweeps at nominal m_p = 0.8 x true).
    preset : str
        The base preset (:data:`~offboard.learning.train.PRESETS`).
    envs : int, optional
        Environments per trial (default the preset's).
    steps : int
        Environment steps per trial.
    seed : int
        Seed of every trial.
    episodes : int
        Validation episodes per trial.
    num_cpus : int
        CPUs of the local Ray instance (ignored with ``address``).
    address : str, optional
        An existing Ray cluster (``ray.init(address=...)``).
    stream : file, optional
        Where a line per finished trial goes (its figures, trials done, time so far); default
        stderr.

    Returns
    -------
    list of dict
        One row per trial (:data:`COLUMNS`), in the order of ``trials``.

    Raises
    ------
    ValueError
        For a bad preset, count or swept value (before Ray starts).
    """
    os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")  # Tune's legacy output: silent at verbose 0
    import ray
    from ray import tune

    check(trials, uncertainty=uncertainty, preset=preset, envs=envs, steps=steps)
    out = Path(out).resolve()
    if address:
        ray.init(address=address, log_to_driver=False)
    else:
        ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False)
    try:
        space = {"point": tune.grid_search(trials), "uncertainty": uncertainty,
                 "preset": preset, "envs": envs, "steps": steps, "seed": seed,
                 "episodes": episodes, "out": str(out / "runs")}
        tuner = tune.Tuner(tune.with_resources(trial, {"cpu": 1}), param_space=space,
                           run_config=tune.RunConfig(name="sweep", storage_path=str(out / "ray"),
                                                     verbose=0,
                                                     callbacks=[_progress(len(trials), stream)]))
        results = tuner.fit()
        rows = []
        for r in results:
            if r.metrics and "param" in r.metrics:
                rows.append({k: r.metrics[k] for k in COLUMNS})
            else:
                rows.append({**r.config["point"], **dict.fromkeys(METRICS, math.nan),
                             "train_s": math.nan, "status": str(r.error).splitlines()[0][:120]})
    finally:
        ray.shutdown()
    order = {(t["param"], str(t["value"])): i for i, t in enumerate(trials)}
    return sorted(rows, key=lambda r: order.get((r["param"], str(r["value"])), len(order)))


def _progress(total: int, stream: Any) -> Any:
    """A Tune callback that prints a line as each trial ends."""
    from ray import tune

    class Progress(tune.Callback):
        def __init__(self) -> None:
            self.done, self.t0 = 0, time.monotonic()

        def _line(self, trial: Any, what: str) -> None:
            self.done += 1
            p = trial.config["point"]
            print(f"sls sweep: [{self.done}/{total}] set {p['set']} {p['param']} = {p['value']}: "
                  f"{what}  ({time.monotonic() - self.t0:.0f} s)", file=stream or sys.stderr,
                  flush=True)

        def on_trial_complete(self, iteration: int, trials: list, trial: Any, **info: Any) -> None:
            r = {k: (trial.last_result or {}).get(k, math.nan)
                 for k in ("ell_mean", "ell_median", "train_s")}
            self._line(trial, f"ell mean {r['ell_mean']:.3g}, median {r['ell_median']:.3g}, "
                              f"{r['train_s']:.0f} s of training")

        def on_trial_error(self, iteration: int, trials: list, trial: Any, **info: Any) -> None:
            self._line(trial, "failed")

    return Progress()


__all__ = ["COLUMNS", "METRICS", "SETS", "TABLE_4_1", "check", "hyper", "points", "run",
           "trial"]
