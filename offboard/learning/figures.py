"""PNG figures of the learning part, as the thesis' Figs 4.5-4.14 (matplotlib, Agg).

Each function writes one file and returns its path; the data come from
:mod:`offboard.learning.evaluate` (training runs, episodes, flights) and
:mod:`offboard.learning.sweep` (trials).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from offboard.learning.evaluate import Episodes, Flight  # noqa: E402

_COLORS = {"nominal": "tab:red", "least squares": "tab:green", "learned": "tab:blue",
           "ideal": "k", "exact, nominal law": "tab:purple",
           "nominal, mass estimate": "tab:orange", "learned, no mass estimate": "tab:gray"}


def _save(fig: Any, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _x(run: Mapping[str, np.ndarray]) -> tuple[np.ndarray, str]:
    if np.all(np.isfinite(run["episodes"])):
        return run["episodes"], "episodes"
    return run["steps"], "env-steps"


def training_curves(runs: Mapping[str, Mapping[str, np.ndarray]], key: str, ylabel: str,
                    title: str, path: Path) -> Path:
    """Plot one column of training runs against episodes (Figs 4.8, 4.9, 4.14).

    Parameters
    ----------
    runs : mapping of str to dict
        {label: :func:`~offboard.learning.evaluate.read_run` result}.
    key : str
        The column (``reward``, ``length``...).
    ylabel, title : str
        Labels.
    path : Path
        The PNG.

    Returns
    -------
    Path
        ``path``.
    """
    fig, ax = plt.subplots(figsize=(7, 4))
    xlabel = "episodes"
    for label, run in runs.items():
        x, xlabel = _x(run)
        ax.plot(x, run[key], label=label, lw=1.2)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def validation(episodes: Mapping[str, Episodes], path: Path) -> Path:
    """Plot per-episode loss and position error of validation episodes (Fig. 4.10).

    Parameters
    ----------
    episodes : mapping of str to Episodes
        {controller: its episodes}.
    path : Path
        The PNG.

    Returns
    -------
    Path
        ``path``.
    """
    fig, (a, b) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for label, ep in episodes.items():
        n = np.arange(1, ep.ell_mean.size + 1)
        c = _COLORS.get(label)
        a.semilogy(n, np.maximum(ep.ell_mean, 1e-30), ".-", lw=0.8, ms=3, label=label, color=c)
        b.plot(n, 1e3 * ep.position_error_mean, ".-", lw=0.8, ms=3, label=label, color=c)
    a.set_ylabel("mean loss ell per episode")
    a.set_title("validation: episodes from random initial conditions")
    b.set_ylabel("mean |p - p_d| per episode, mm")
    b.set_xlabel("episode")
    for ax in (a, b):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return _save(fig, path)


def path_3d(flights: Mapping[str, Flight], title: str, path: Path) -> Path:
    """Plot the load's 3-D path and the reference (Fig. 4.11).

    Parameters
    ----------
    flights : mapping of str to Flight
        {controller: its flight}; the reference is the first one's.
    title : str
        Title.
    path : Path
        The PNG.

    Returns
    -------
    Path
        ``path``.
    """
    fig = plt.figure(figsize=(6.5, 5.5))
    ax = fig.add_subplot(projection="3d")
    first = next(iter(flights.values()))
    ax.plot(first.p_d[:, 0], first.p_d[:, 1], -first.p_d[:, 2], "k--", lw=1, label="reference")
    for label, f in flights.items():
        ax.plot(f.p[:, 0], f.p[:, 1], -f.p[:, 2], lw=1, label=label, color=_COLORS.get(label))
    ax.set_xlabel("north, m")
    ax.set_ylabel("east, m")
    ax.set_zlabel("up, m")
    ax.set_title(title)
    ax.legend(fontsize=8)
    return _save(fig, path)


def errors(flights: Mapping[str, Flight], title: str, path: Path) -> Path:
    """Plot the load's position error per axis (Figs 4.12, 4.13).

    Parameters
    ----------
    flights : mapping of str to Flight
        {controller: its flight}.
    title : str
        Title.
    path : Path
        The PNG.

    Returns
    -------
    Path
        ``path``.
    """
    fig, axes = plt.subplots(3, 1, figsize=(7, 6.5), sharex=True)
    for label, f in flights.items():
        for i, ax in enumerate(axes):
            ax.plot(f.t, 1e3 * (f.p[:, i] - f.p_d[:, i]), lw=1, label=label,
                    color=_COLORS.get(label), ls="--" if label.startswith("learned") else "-")
    for i, ax in enumerate(axes):
        ax.set_ylabel(f"p{i + 1} - p{i + 1},d, mm")
        ax.grid(alpha=0.3)
    axes[0].set_title(title)
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("t, s")
    return _save(fig, path)


def sweep_panels(trials: Sequence[Mapping[str, Any]], params: Sequence[str], metric: str,
                 title: str, path: Path, nominal: float | None = None) -> Path:
    """Plot a one-at-a-time sweep: the metric against each parameter's values (Figs 4.5-4.7).

    Parameters
    ----------
    trials : sequence of dict
        Rows with ``param``, ``value`` and ``metric`` (see :func:`offboard.learning.sweep.run`).
    params : sequence of str
        The parameters of this figure, one panel each.
    metric : str
        The column plotted.
    title : str
        Title.
    path : Path
        The PNG.
    nominal : float, optional
        The nominal law's value of the metric, drawn as a dashed line.

    Returns
    -------
    Path
        ``path``.

    Notes
    -----
    A panel whose positive values span more than two decades has a log scale (a diverged
    trial's loss would flatten the others).
    """
    n = max(len(params), 1)
    cols = min(n, 3)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3 * rows), squeeze=False)
    for ax, name in zip(axes.flat, params):
        mine = [t for t in trials if t["param"] == name]
        labels = [str(t["value"]) for t in mine]
        y = np.array([float(t[metric]) for t in mine])
        ax.plot(range(len(mine)), y, "o-")
        if nominal is not None and math.isfinite(nominal):
            ax.axhline(nominal, color="tab:red", ls="--", lw=1, label="nominal law")
            ax.legend(fontsize=7)
        pos = y[np.isfinite(y) & (y > 0)]
        if pos.size and pos.max() > 100 * pos.min():
            ax.set_yscale("log")
        ax.set_xticks(range(len(mine)), labels, fontsize=7, rotation=30)
        ax.set_title(name, fontsize=9)
        ax.set_ylabel(metric, fontsize=8)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    fig.suptitle(title, fontsize=10)
    return _save(fig, path)


__all__ = ["errors", "path_3d", "sweep_panels", "training_curves", "validation"]
