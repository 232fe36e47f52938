"""Measuring a correction of the nominal law: episodes, the figure-8, training runs.

:func:`run_episodes` runs validation episodes from random initial conditions (thesis Fig. 4.10)
with an actor (a policy, the least-squares fit of :mod:`offboard.learning.baseline`, ``None`` for
the nominal law or ``"ideal"`` for the exact correction) and keeps each episode's figures;
:func:`fly_figure8` flies the thesis' figure-8 from the reference's state on the thesis' plant
and keeps the path (Figs 4.11-4.13); :func:`fly_as_flown` flies a controller against the
independent plant of ``sim_bridge`` with its own (true) parameters, as ``sls fly`` would
(:func:`fly_controller`, any controller already built);
:func:`read_run` reads a training run's ``progress.csv`` (Figs 4.8, 4.9, 4.14).
Needs Gymnasium (the ``learn`` extra), not torch.
"""

from __future__ import annotations

import csv
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from offboard.control.trajectory import sample
from offboard.learning import make_vec_env

#: An actor: observations (N, 24) -> actions, ``None`` (the nominal law: zero correction) or
#: ``"ideal"`` (the exact correction, ``env.ideal_action()``).
Actor = Callable[[np.ndarray], np.ndarray] | str | None
#: Steps (0.1 s at 250 Hz) after which an episode's initial deviation has mostly decayed: the
#: loss is also averaged from there on (``ell_mean_settled``).
SETTLE = 25


def _action(actor: Actor, env: Any, obs: np.ndarray) -> np.ndarray:
    if actor is None:
        return np.zeros((env.num_envs, env.single_action_space.shape[0]))
    if isinstance(actor, str):
        if actor != "ideal":
            raise ValueError(f"actor must be a callable, None or 'ideal', got {actor!r}")
        return env.ideal_action()
    return np.clip(actor(obs), -1.0, 1.0)


@dataclass
class Episodes:
    """Validation episodes, one per environment (:func:`run_episodes`).

    Attributes
    ----------
    ell_mean, position_error_mean : ndarray, shape (E,)
        Per episode: mean loss (4.28) over its steps (NaN without a loss), mean |p - p_d| (m).
    returns : ndarray, shape (E,)
        Sum of the rewards.
    length : ndarray of int, shape (E,)
        Steps run.
    full : ndarray of bool, shape (E,)
        Ran its length (not terminated).
    ell_steps : ndarray
        The loss of every step of every episode (finite ones).
    ell_settled_steps : ndarray
        Those from step :data:`SETTLE` of each episode on (after the initial transient).
    position_error_steps : ndarray
        |p - p_d| of every step, m.
    seconds : float
        Wall time, s.
    """

    ell_mean: np.ndarray
    position_error_mean: np.ndarray
    returns: np.ndarray
    length: np.ndarray
    full: np.ndarray
    ell_steps: np.ndarray
    position_error_steps: np.ndarray
    seconds: float
    ell_settled_steps: np.ndarray

    def summary(self) -> dict[str, float]:
        """Return the figures over all episodes.

        Returns
        -------
        dict
            ``ell_mean``, ``ell_median``, ``ell_p90`` (over every step run),
            ``ell_mean_settled`` (over the steps from :data:`SETTLE` on), ``full_length``
            (fraction of episodes that ran their length), ``return_mean``,
            ``position_error_mean`` (m), ``seconds``.
        """
        ell = self.ell_steps
        has = ell.size > 0
        return {"ell_mean": float(ell.mean()) if has else math.nan,
                "ell_median": float(np.median(ell)) if has else math.nan,
                "ell_p90": float(np.percentile(ell, 90)) if has else math.nan,
                "ell_mean_settled": (float(self.ell_settled_steps.mean())
                                     if self.ell_settled_steps.size else math.nan),
                "full_length": float(self.full.mean()), "return_mean": float(self.returns.mean()),
                "position_error_mean": float(np.nanmean(self.position_error_steps)),
                "seconds": self.seconds}


def run_episodes(actor: Actor, uncertainty: Any, episodes: int = 100, seed: int = 12345,
                 reward: str = "linearization",
                 on_step: Callable[[Any, np.ndarray, np.ndarray], None] | None = None,
                 **kwargs: Any) -> Episodes:
    """Run one episode per environment from random initial conditions with an actor.

    Parameters
    ----------
    actor : callable, None or "ideal"
        See :data:`Actor`.
    uncertainty : dict
        As ``make_vec_env``.
    episodes : int
        Environments, one episode each (``max_steps`` at most).
    seed : int
        Seed of the initial conditions.
    reward : str
        As ``make_vec_env``.
    on_step : callable, optional
        ``on_step(env, obs, alive)`` before each step (alive: bool (E,), episodes still running).
    **kwargs
        Other options of ``make_vec_env``.

    Returns
    -------
    Episodes
        Per-episode figures.
    """
    t0 = time.perf_counter()
    env = make_vec_env(episodes, uncertainty=uncertainty, reward=reward, seed=seed, **kwargs)
    obs, _ = env.reset(seed=seed)
    alive = np.ones(episodes, bool)
    ells, errs = [], []
    ret = np.zeros(episodes)
    ell_sum, err_sum = np.zeros(episodes), np.zeros(episodes)
    length = np.zeros(episodes, dtype=np.int64)
    full = np.zeros(episodes, bool)
    while alive.any():
        if on_step is not None:
            on_step(env, obs, alive)
        obs, r, term, trunc, info = env.step(_action(actor, env, obs))
        ell = info.get("ell", np.full(episodes, np.nan))
        ells.append(ell[alive])
        errs.append(info["position_error"][alive])
        ret += np.where(alive, r, 0.0)
        ell_sum += np.where(alive & np.isfinite(ell), ell, 0.0)
        err_sum += np.where(alive, info["position_error"], 0.0)
        length += alive
        full |= alive & trunc
        alive &= ~(term | trunc)
    ell = np.concatenate(ells)
    settled = np.concatenate(ells[SETTLE:]) if len(ells) > SETTLE else np.empty(0)
    has_loss = "ell" in info
    return Episodes(ell_mean=ell_sum / length if has_loss else np.full(episodes, np.nan),
                    position_error_mean=err_sum / length, returns=ret, length=length,
                    full=full, ell_steps=ell[np.isfinite(ell)],
                    position_error_steps=np.concatenate(errs),
                    seconds=time.perf_counter() - t0,
                    ell_settled_steps=settled[np.isfinite(settled)])


@dataclass
class Flight:
    """A figure-8 on the thesis' plant (:func:`fly_figure8`).

    Attributes
    ----------
    t : ndarray, shape (K,)
        Time since the start, s.
    p, p_d : ndarray, shape (K, 3)
        Load position and its reference, m (NED).
    ell : ndarray, shape (K,)
        Loss (4.28) of each step (NaN without one).
    """

    t: np.ndarray
    p: np.ndarray
    p_d: np.ndarray
    ell: np.ndarray

    @property
    def error(self) -> np.ndarray:
        """|p - p_d| (K,), m."""
        return np.linalg.norm(self.p - self.p_d, axis=1)

    def summary(self, tail: float = 5.0) -> dict[str, float]:
        """Return the flight's figures.

        Parameters
        ----------
        tail : float
            The error is also reported over the last ``tail`` s.

        Returns
        -------
        dict
            ``ran`` (s, until the end or a bound), ``max_error`` and ``tail_error`` (m, largest
            load position error over all and over the last ``tail`` s), ``tail_rms`` (m),
            ``ell_median``.
        """
        e = self.error
        last = e[-max(1, round(tail * 250.0)):]
        ell = self.ell[np.isfinite(self.ell)]
        return {"ran": float(self.t[-1]), "max_error": float(e.max()),
                "tail_error": float(last.max()), "tail_rms": float(np.sqrt(np.mean(last ** 2))),
                "ell_median": float(np.median(ell)) if ell.size else math.nan}


def fly_figure8(actor: Actor, uncertainty: Any, seconds: float = 40.0, **kwargs: Any) -> Flight:
    """Fly the thesis' figure-8 from the reference's state on the thesis' plant.

    Parameters
    ----------
    actor : callable, None or "ideal"
        See :data:`Actor`; it sees (1, 24) observations.
    uncertainty : dict
        As ``make_vec_env``.
    seconds : float
        Length, s (until a termination bound if sooner).
    **kwargs
        Other options of ``make_vec_env`` (``reward``, ``action``, a disturbance...).

    Returns
    -------
    Flight
        The path, one row per control step (after it).
    """
    steps = round(seconds * 250.0)
    env = make_vec_env(1, uncertainty=uncertainty, seed=0, init_noise=0.0, max_steps=steps,
                       **kwargs)
    obs, _ = env.reset()
    ts, ps, ells = [], [], []
    for _ in range(steps):
        obs, _, term, trunc, info = env.step(_action(actor, env, obs))
        ts.append(float(env.times[0]))
        ps.append(env.thesis_states[0, :3])
        ells.append(float(info.get("ell", [math.nan])[0]))
        if term[0] or trunc[0]:
            break
    p_d = sample(env.trajectory, np.asarray(ts))[:, :3, 0]
    return Flight(t=env.period * np.arange(1, len(ts) + 1), p=np.asarray(ps), p_d=p_d,
                  ell=np.asarray(ells))


def fly_as_flown(policy: Any, uncertainty: dict[str, float], seconds: float = 40.0,
                 d_q: tuple[float, float, float] | None = None,
                 rate_hz: float = 250.0, estimate_mass: bool | None = None) -> Flight:
    """Fly the figure-8 with a controller of nominal parameters against the independent plant.

    The DEA controller (``policy`` None) or :class:`~offboard.learning.controller.
    LearnedController` with the nominal vehicle (true x factor per parameter) against
    ``sim_bridge``'s plant with the true one (thesis Table 3.1), from the reference's state at
    t = 0: the mismatch as ``sls fly`` meets it, which the thesis' plant does not have (its
    extension is exact).

    Parameters
    ----------
    policy : Policy or None
        The correction; None for the nominal law.
    uncertainty : dict
        {m_q, m_p, L or g: nominal / true factor} (fixed factors).
    seconds : float
        Length, s (until the load is 1 m or 2 m/s off the reference if sooner).
    d_q : tuple of float, optional
        Constant force on the vehicle, N (NED).
    rate_hz : float
        Control rate, Hz.
    estimate_mass : bool, optional
        The controller's ``estimate_mass`` (default the controller's: off for the DEA law, on
        for the learned one).

    Returns
    -------
    Flight
        The path (``ell`` NaN: no loss is defined there).
    """
    from airframe import load_airframe
    from offboard.control.tracking import DEAController
    from offboard.control.trajectory import thesis_tracking

    true = load_airframe(None)
    bad = set(uncertainty) - {"m_q", "m_p", "L", "g"}
    if bad:
        raise ValueError(f"as-flown uncertainty: only m_q, m_p, L, g, got {sorted(bad)}")
    nominal = replace(true.body, **{k: float(v) * getattr(true.body, k)
                                    for k, v in uncertainty.items()})
    traj = thesis_tracking()
    extra = {} if estimate_mass is None else {"estimate_mass": estimate_mass}
    if policy is None:
        ctrl = DEAController(nominal, traj, rate_hz=rate_hz, **extra)
    else:
        from offboard.learning.controller import LearnedController
        ctrl = LearnedController(nominal, traj, policy=policy, rate_hz=rate_hz, **extra)
    return fly_controller(ctrl, true, seconds, d_q)


def fly_controller(ctrl: Any, vehicle: Any, seconds: float = 40.0,
                   d_q: tuple[float, float, float] | None = None) -> Flight:
    """Fly a controller against ``sim_bridge``'s plant with a vehicle of its own.

    From the state of the controller's reference at t = 0, at the controller's rate, until
    ``seconds`` or until the load is 1 m or 2 m/s off the reference (or the state is not
    finite).

    Parameters
    ----------
    ctrl : DEAController or LearnedController
        Built on the model's vehicle, with its trajectory; reset here.
    vehicle : airframe.Airframe
        The vehicle flown.
    seconds : float
        Length, s.
    d_q : tuple of float, optional
        Constant force on the vehicle, N (NED).

    Returns
    -------
    Flight
        The path, one row per control step (``ell`` NaN: no loss is defined there).
    """
    from offboard.learning.plant import reference_states
    from sim_bridge.physics import SlungLoadPlant  # in-process composition point

    traj = ctrl.trajectory
    plant = SlungLoadPlant(vehicle, ground_z=None)
    x = reference_states(traj(0.0)[None], vehicle.body.g)[0, :16]
    plant.set_thesis_state(x)
    ctrl.reset(0.0, x)
    dt = 1.0 / ctrl.rate_hz
    ts, ps = [], []
    for k in range(round(seconds * ctrl.rate_hz)):
        plant.step(dt, wrench=ctrl(k * dt, plant.thesis_state()).u, d_q=d_q)
        x = plant.thesis_state()
        ts.append((k + 1) * dt)
        ps.append(x[:3])
        ref = traj((k + 1) * dt)
        if (np.linalg.norm(x[:3] - ref[:3, 0]) > 1.0 or np.linalg.norm(x[8:11] - ref[:3, 1]) > 2.0
                or not np.all(np.isfinite(x))):
            break
    t = np.asarray(ts)
    return Flight(t=t, p=np.asarray(ps), p_d=sample(traj, t)[:, :3, 0],
                  ell=np.full(t.size, math.nan))


def read_run(folder: str | Path) -> dict[str, np.ndarray]:
    """Read a training run's ``progress.csv`` (written by ``sls train``).

    Parameters
    ----------
    folder : str or Path
        The run's folder.

    Returns
    -------
    dict of str to ndarray
        Per rollout: ``steps`` (env-steps so far), ``episodes`` (finished so far; NaN in runs
        that did not log it), ``reward`` (mean return of the last 200 episodes, SB3's
        ``rollout/ep_rew_mean``; 100 in runs before that), ``length`` (their mean steps),
        ``ell`` (mean loss of the rollout), ``full`` (share of episodes that ran their
        length), ``seconds`` (wall time).

    Raises
    ------
    ValueError
        For a folder without a readable ``progress.csv`` with rows.
    """
    path = Path(folder) / "progress.csv"
    try:
        with path.open(newline="") as f:
            rows = list(csv.DictReader(f))
    except OSError as exc:
        raise ValueError(f"{folder}: no training run ({exc.strerror}: {path})") from None
    keys = {"steps": "time/total_timesteps", "episodes": "rollout/episodes",
            "reward": "rollout/ep_rew_mean", "length": "rollout/ep_len_mean",
            "ell": "rollout/ell_mean", "full": "rollout/full_length",
            "seconds": "time/time_elapsed"}

    def column(name: str) -> np.ndarray:
        def value(text: str | None) -> float:
            try:
                return float(text) if text not in (None, "") else math.nan
            except ValueError:
                return math.nan
        return np.array([value(r.get(name)) for r in rows])

    rows = [r for r in rows if r.get("time/total_timesteps")]
    if not rows:
        raise ValueError(f"{folder}: progress.csv has no rollout rows")
    return {k: column(v) for k, v in keys.items()}


class Progress:
    """A one-line progress bar on a terminal (for the long parts of an evaluation); on another
    stream (a log file), one line per part.

    Parameters
    ----------
    total : int
        Units of work.
    label : str
        Printed before the bar.
    stream : file, optional
        Default stderr.
    """

    def __init__(self, total: int, label: str, stream: Any = None) -> None:
        self.total, self.label, self.done = max(total, 1), label, 0
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._t0 = time.monotonic()
        self._draw()

    def advance(self, what: str = "", n: int = 1) -> None:
        """Count ``n`` units done; ``what`` names the part now running.

        Parameters
        ----------
        what : str
            Name of the part now running, shown beside the bar (on another stream, a line is
            printed only when it is given).
        n : int
            Units of work just done; the count stops at ``total``.
        """
        self.done = min(self.done + n, self.total)
        self._draw(what)

    def _draw(self, what: str = "") -> None:
        share, took = 100 * self.done / self.total, time.monotonic() - self._t0
        if not self.tty:
            if what:
                print(f"{self.label}: {share:3.0f} % {took:5.0f} s {what}", file=self.stream,
                      flush=True)
            return
        k = round(30 * self.done / self.total)
        end = "\n" if self.done >= self.total else ""
        print(f"\r{self.label} [{'#' * k}{'.' * (30 - k)}] {share:3.0f} % {took:5.0f} s "
              f"{what:<32.32}", end=end, file=self.stream, flush=True)


__all__ = ["SETTLE", "Actor", "Episodes", "Flight", "Progress", "fly_as_flown", "fly_controller",
           "fly_figure8", "read_run", "run_episodes"]
