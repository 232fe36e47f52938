"""PPO (Stable-Baselines3) on the thesis' learning problem (4.29), and its validation.

:func:`make_env` builds the training environments
(:class:`~offboard.learning.sb3.SB3VecEnv`, SB3's ``VecEnv`` interface: a finished environment
is reset at once, its last observation in ``info["terminal_observation"]``). :func:`make_model`
builds PPO from a preset (:data:`PRESETS`) with the actor's mean output zeroed, so that training
starts from the nominal law;
:func:`train` runs it with a progress line, CSV (and, where the ``tensorboard`` package is
installed, TensorBoard) logs, checkpoints, resumption and a clean stop on Ctrl-C;
:func:`export_policy` writes the actor as a :class:`~offboard.learning.policy.Policy` file and
:func:`validate` and :func:`track_figure8` measure a policy against the nominal law
(:mod:`offboard.learning.evaluate` has the per-episode figures and the paths).
"""

from __future__ import annotations

import importlib.util
import json
import math
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from offboard.learning import make_vec_env
from offboard.learning.evaluate import fly_figure8, run_episodes
from offboard.learning.policy import Policy, observed_range
from offboard.learning.sb3 import SB3VecEnv, ScaledLrPPO, SplitLrPolicy

#: Episodes of the exported policy whose observations make its trained domain (``obs_low``,
#: ``obs_high`` of the policy file).
DOMAIN_EPISODES = 128


@dataclass(frozen=True)
class Preset:
    """PPO's hyperparameters and the batch of environments.

    Attributes
    ----------
    envs : int
        Environments stepped together.
    n_steps : int
        Steps per environment per rollout (the thesis' horizon with one environment).
    batch_size : int
        Minibatch, samples.
    n_epochs : int
        Passes over a rollout (K).
    gamma, gae_lambda : float
        Discount and GAE parameter.
    clip_range : float
        PPO's clip epsilon.
    ent_coef : float
        Entropy coefficient.
    actor_lr, critic_lr : float
        Adam learning rates of the actor (mean and log std) and the critic.
    net : tuple of int
        Hidden layers of the actor (tanh), and of the critic unless ``critic_net`` is given.
    log_std_init : float
        Initial log standard deviation of the exploration noise, in action units.
    critic_net : tuple of int, optional
        Hidden layers of the critic (tanh); default ``net``.
    normalize_advantage : bool
        Normalize the advantages of each minibatch (the thesis' "current"; False: "none").
    """

    envs: int
    n_steps: int
    batch_size: int
    n_epochs: int
    gamma: float
    gae_lambda: float
    clip_range: float
    ent_coef: float
    actor_lr: float
    critic_lr: float
    net: tuple[int, ...] = (100, 100, 100)
    log_std_init: float = -3.0
    critic_net: tuple[int, ...] | None = None
    normalize_advantage: bool = True


#: ``thesis``: thesis (4.31), one environment with its horizon of 500 steps; ``default``: many
#: environments, short rollouts and large minibatches (what is fast on two cores).
PRESETS: dict[str, Preset] = {
    "thesis": Preset(envs=1, n_steps=500, batch_size=20, n_epochs=5, gamma=0.998,
                     gae_lambda=0.99, clip_range=0.5, ent_coef=0.005, actor_lr=1e-3,
                     critic_lr=1e-4),
    "default": Preset(envs=256, n_steps=32, batch_size=2048, n_epochs=5, gamma=0.99,
                      gae_lambda=0.95, clip_range=0.2, ent_coef=0.0, actor_lr=3e-4,
                      critic_lr=1e-3),
}


@dataclass
class TrainConfig:
    """What a run trains (kept as ``config.json`` in its folder, for ``--resume``).

    Attributes
    ----------
    uncertainty : dict
        {parameter: nominal / true factor} (see ``make_vec_env``).
    reward : str
        ``linearization`` or ``tracking``.
    preset : str
        A key of :data:`PRESETS`.
    action : str
        The environment's action: ``structured`` (the correction, what the controller flies) or
        ``inputs`` (the conventional problem 4.32, with ``reward="tracking"``).
    extension : str
        The plant's dynamic extension: ``true`` (the thesis' extended plant) or ``nominal``
        (as the controller flies it; with ``reward="tracking"``).
    output_scale : list of float, optional
        The environment's ``output_scale`` (4: y^(r) per unit of a_beta, m/s^6 on p, rad/s^2
        on psi), kept in the policy file; default the environment's.
    initial_action : list of float, optional
        The actor's mean action (20) at the start, the correction PPO starts from; default
        zero (the nominal law).
    alpha_scale : float
        The correction a_alpha per unit of PPO's action (``structured``): PPO's actions on
        a_alpha, its exploration included, are multiplied by it before they reach the
        environment, and the exported policy's output is in the environment's units.
    reward_shape : str
        The environment's ``reward_shape`` (``inverse`` or ``log``).
    hyper : dict
        {field of :class:`Preset`: value} replacing the preset's (a sweep's trial).
    envs : int
        Environments (default the preset's).
    steps : int
        Environment steps in all.
    seed : int
        Seed of torch, numpy and the environments.
    """

    uncertainty: dict[str, Any]
    reward: str = "linearization"
    preset: str = "default"
    envs: int | None = None
    steps: int = 2_000_000
    seed: int = 0
    action: str = "structured"
    hyper: dict[str, Any] = field(default_factory=dict)
    extension: str = "true"
    output_scale: list[float] | None = None
    initial_action: list[float] | None = None
    alpha_scale: float = 1.0
    reward_shape: str = "inverse"

    def action_scale(self) -> np.ndarray | None:
        """The environment's action per unit of PPO's, (20,); None where it is 1.

        Returns
        -------
        ndarray or None
            1 on a_beta, ``alpha_scale`` on a_alpha.
        """
        if self.alpha_scale == 1.0:
            return None
        return np.concatenate([np.ones(4), np.full(16, float(self.alpha_scale))])

    def preset_values(self) -> Preset:
        """Return the preset, with ``envs`` where given.

        Returns
        -------
        Preset
            The hyperparameters.

        Raises
        ------
        ValueError
            For an unknown preset or hyperparameter, or a bad count.
        """
        if self.preset not in PRESETS:
            raise ValueError(f"preset must be one of {', '.join(PRESETS)}, got {self.preset!r}")
        unknown = set(self.hyper) - set(asdict(PRESETS[self.preset]))
        if unknown:
            raise ValueError(f"unknown hyperparameter(s) {', '.join(sorted(unknown))} (known: "
                             f"{', '.join(asdict(PRESETS[self.preset]))})")
        p = Preset(**{**asdict(PRESETS[self.preset]), **self.hyper})
        envs = p.envs if self.envs is None else self.envs
        if not (isinstance(envs, int) and envs >= 1):
            raise ValueError(f"envs must be a positive integer, got {envs!r}")
        if not (isinstance(self.steps, int) and self.steps >= 1):
            raise ValueError(f"steps must be a positive integer, got {self.steps!r}")
        batch = min(p.batch_size, envs * p.n_steps)
        return Preset(**{**asdict(p), "envs": envs, "batch_size": batch})


def make_env(config: TrainConfig, num_envs: int | None = None, seed: int | None = None,
             **kwargs: Any) -> SB3VecEnv:
    """Build the training environments of a configuration.

    Parameters
    ----------
    config : TrainConfig
        What to train.
    num_envs : int, optional
        Default the configuration's.
    seed : int, optional
        Default the configuration's.
    **kwargs
        Other options of ``make_vec_env``.

    Returns
    -------
    SB3VecEnv
        The environments.
    """
    n = num_envs or config.preset_values().envs
    if config.output_scale is not None:
        kwargs.setdefault("output_scale", tuple(config.output_scale))
    if config.reward_shape != "inverse":
        kwargs.setdefault("reward_shape", config.reward_shape)
    return SB3VecEnv(make_vec_env(n, uncertainty=config.uncertainty, reward=config.reward,
                                  action=config.action, extension=config.extension,
                                  seed=config.seed if seed is None else seed, **kwargs),
                     action_scale=config.action_scale())


def make_model(config: TrainConfig, env: VecEnv, logdir: Path | None = None) -> PPO:
    """Build PPO for a configuration, its actor's mean output zero (the nominal law).

    SB3's ``rollout/ep_rew_mean`` and ``ep_len_mean`` are over the last 200 episodes (the
    moving average of the thesis' Figs 4.8, 4.9).

    Parameters
    ----------
    config : TrainConfig
        What to train.
    env : VecEnv
        The environments.
    logdir : Path, optional
        Where the logger writes.

    Returns
    -------
    PPO
        The model.
    """
    p = config.preset_values()
    torch.set_num_threads(1)
    model = ScaledLrPPO(
        SplitLrPolicy, env, learning_rate=p.actor_lr, n_steps=p.n_steps,
        batch_size=p.batch_size, n_epochs=p.n_epochs, gamma=p.gamma, gae_lambda=p.gae_lambda,
        clip_range=p.clip_range, ent_coef=p.ent_coef, seed=config.seed, device="cpu",
        normalize_advantage=p.normalize_advantage, stats_window_size=200,
        policy_kwargs={"net_arch": {"pi": list(p.net), "vf": list(p.critic_net or p.net)},
                       "activation_fn": torch.nn.Tanh, "log_std_init": p.log_std_init,
                       "critic_lr_scale": p.critic_lr / p.actor_lr})
    if config.initial_action is not None:
        scale = config.action_scale()
        bias = np.asarray(config.initial_action) / (1.0 if scale is None else scale)
        with torch.no_grad():
            model.policy.action_net.bias.copy_(torch.as_tensor(bias))
    if logdir is not None:
        model.set_logger(configure(str(logdir), log_formats()))
    return model


def log_formats() -> list[str]:
    """Return the logger's formats: stdout-free CSV, and TensorBoard where installed.

    Returns
    -------
    list of str
        ``["csv"]`` or ``["csv", "tensorboard"]``.
    """
    return ["csv", "tensorboard"] if importlib.util.find_spec("tensorboard") else ["csv"]


def export_policy(model: PPO, config: TrainConfig | None = None, **meta: Any) -> Policy:
    """Return the actor's mean of a PPO model as a :class:`Policy`.

    Parameters
    ----------
    model : PPO
        With an MLP actor (tanh).
    config : TrainConfig, optional
        Written into the metadata.
    **meta
        More metadata (e.g. ``command``).

    Returns
    -------
    Policy
        The policy.
    """
    from offboard.learning import ENV_ID

    linears = [m for m in model.policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)]
    linears.append(model.policy.action_net)
    layers = [(m.weight.detach().cpu().numpy().astype(float),
               m.bias.detach().cpu().numpy().astype(float)) for m in linears]
    scale = None if config is None else config.action_scale()
    if scale is not None:  # the output in the environment's units
        w, b = layers[-1]
        layers[-1] = (w * scale[:, None], b * scale)
    info: dict[str, Any] = {"env": ENV_ID, "steps": int(model.num_timesteps)}
    if config is not None:
        info.update(uncertainty=config.uncertainty, reward=config.reward, preset=config.preset,
                    seed=config.seed, action=config.action, extension=config.extension)
        if config.action == "inputs":
            from offboard.learning.env import OBS_SCALE_INPUTS
            info["obs_scale"] = OBS_SCALE_INPUTS.tolist()
        if config.output_scale is not None:
            info["output_scale"] = [float(v) for v in config.output_scale]
        if config.alpha_scale != 1.0 or config.reward_shape != "inverse":
            info.update(alpha_scale=float(config.alpha_scale), reward_shape=config.reward_shape)
    info.update(meta)
    return Policy(layers, info)


def validate(policy: Callable[[np.ndarray], np.ndarray] | None, uncertainty: Any,
             episodes: int = 100, seed: int = 12345, **kwargs: Any) -> dict[str, float]:
    """Run episodes from random initial conditions with a policy, or the nominal law.

    Parameters
    ----------
    policy : callable or None
        Observations (N, 24) -> actions (N, 20); None for the nominal law (zero correction),
        ``"ideal"`` for the exact correction.
    uncertainty : dict
        As ``make_vec_env``.
    episodes : int
        Environments, one episode each (800 steps at most).
    seed : int
        Seed of the initial conditions.
    **kwargs
        Other options of ``make_vec_env``.

    Returns
    -------
    dict
        ``ell_mean``, ``ell_median`` (over every step run), ``full_length`` (fraction of
        episodes that ran their length), ``return_mean``, ``position_error_mean`` (m).
    """
    summary = run_episodes(policy, uncertainty, episodes, seed, **kwargs).summary()
    return {k: summary[k] for k in ("ell_mean", "ell_median", "full_length", "return_mean",
                                    "position_error_mean")}


def track_figure8(policy: Callable[[np.ndarray], np.ndarray] | None, uncertainty: Any,
                  seconds: float = 40.0, tail: float = 5.0) -> dict[str, float]:
    """Fly the thesis' figure-8 from the reference's state on the thesis' plant.

    Parameters
    ----------
    policy : callable or None
        Observations (1, 24) -> actions (1, 20); None for the nominal law.
    uncertainty : dict
        As ``make_vec_env``.
    seconds : float
        Length, s.
    tail : float
        The error is also reported over the last ``tail`` s.

    Returns
    -------
    dict
        ``ran`` (s, until the end or a bound), ``max_error`` and ``tail_error`` (m, largest
        load position error over all and over the last ``tail`` s), ``ell_median``.
    """
    summary = fly_figure8(policy, uncertainty, seconds).summary(tail)
    return {k: summary[k] for k in ("ran", "max_error", "tail_error", "ell_median")}


class ProgressCallback(BaseCallback):
    """Print a progress line (at most every ``every`` s) and keep checkpoints.

    Parameters
    ----------
    total : int
        Environment steps of the whole run.
    out : Path
        The run's folder (``checkpoint.zip``, ``policy.npz``).
    config : TrainConfig
        Written with the checkpoints.
    every : float
        Seconds between progress lines.
    checkpoint_every : float
        Seconds between checkpoints.
    stream : file, optional
        Where the lines go (default stderr).
    """

    def __init__(self, total: int, out: Path, config: TrainConfig, every: float = 2.0,
                 checkpoint_every: float = 60.0, stream: Any = None) -> None:
        super().__init__()
        self.total, self.out, self.config = total, out, config
        self.every, self.checkpoint_every = every, checkpoint_every
        self.stream = stream or sys.stderr
        self._t0 = self._last = self._last_ckpt = time.monotonic()
        self._start_steps = 0

    def _on_training_start(self) -> None:
        self._t0 = self._last = self._last_ckpt = time.monotonic()
        self._start_steps = self.num_timesteps

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        env: SB3VecEnv = self.training_env
        ell = env.ell_sum / env.ell_count if env.ell_count else math.nan
        self.logger.record("rollout/ell_mean", ell)
        self.logger.record("rollout/full_length", env.full_episodes / max(env.episodes, 1))
        self.logger.record("rollout/episodes", env.episodes)
        now = time.monotonic()
        if now - self._last >= self.every:
            self._last = now
            done = self.num_timesteps - self._start_steps
            rate = done / max(now - self._t0, 1e-9)
            left = max(self.total - self.num_timesteps, 0) / max(rate, 1e-9)
            reward = float(np.mean(self.locals["rollout_buffer"].rewards))
            print(f"[{100 * self.num_timesteps / self.total:5.1f} %] steps "
                  f"{self.num_timesteps:,}  reward {reward:.3f}  ell {ell:.3g}  "
                  f"episodes {env.episodes} ({100 * env.full_episodes / max(env.episodes, 1):.0f}"
                  f" % full)  {rate:,.0f} steps/s  left {left / 60:.1f} min",
                  file=self.stream, flush=True)
        env.ell_sum, env.ell_count = 0.0, 0
        if now - self._last_ckpt >= self.checkpoint_every:
            self._last_ckpt = now
            save_run(self.model, self.out, self.config)


def save_run(model: PPO, out: Path, config: TrainConfig) -> None:
    """Write a run's checkpoint (``checkpoint.zip``), configuration and policy file.

    The policy file of the structured action holds its trained domain: the range of the
    observations of :data:`DOMAIN_EPISODES` of its episodes (``observed_range``).

    Parameters
    ----------
    model : PPO
        The model.
    out : Path
        The run's folder.
    config : TrainConfig
        What it trains.
    """
    out.mkdir(parents=True, exist_ok=True)
    model.save(out / "checkpoint.zip")
    (out / "config.json").write_text(json.dumps(asdict(config), indent=1) + "\n")
    policy = export_policy(model, config, command=command_line(config, out))
    if config.action == "structured":  # its trained domain, which LearnedController keeps to
        scale = {} if config.output_scale is None else {"output_scale": tuple(config.output_scale)}
        policy = policy.with_domain(*observed_range(
            policy, config.uncertainty, DOMAIN_EPISODES, reward=config.reward,
            extension=config.extension, **scale))
    policy.save(out / "policy.npz")


def command_line(config: TrainConfig, out: Path) -> str:
    """Return the ``sls train`` command of a configuration.

    Parameters
    ----------
    config : TrainConfig
        What to train.
    out : Path
        The run's folder.

    Returns
    -------
    str
        The command.
    """
    unc = ",".join(f"{k}={v}" for k, v in config.uncertainty.items())
    envs = f" --envs {config.envs}" if config.envs is not None else ""
    action = f" --action {config.action}" if config.action != "structured" else ""
    action += f" --extension {config.extension}" if config.extension != "true" else ""
    if config.output_scale is not None:
        action += " --output-scale " + ",".join(f"{v:g}" for v in config.output_scale)
    if config.initial_action is not None:
        action += " --initial-action " + ",".join(
            f"{i}={v:g}" for i, v in enumerate(config.initial_action) if v)
    if config.alpha_scale != 1.0:
        action += f" --alpha-scale {config.alpha_scale:g}"
    if config.reward_shape != "inverse":
        action += f" --reward-shape {config.reward_shape}"
    return (f"sls train --uncertainty {unc} --reward {config.reward}{action} --preset "
            f"{config.preset}{envs} --steps {config.steps} --seed {config.seed} --out {out}")


def train(config: TrainConfig, out: Path, resume: bool = False, stream: Any = None,
          checkpoint_every: float = 60.0) -> PPO:
    """Train, or go on training, a run; on Ctrl-C save it and say how to resume.

    Parameters
    ----------
    config : TrainConfig
        What to train (ignored when resuming: the folder's ``config.json`` is used).
    out : Path
        The run's folder: ``checkpoint.zip``, ``config.json``, ``policy.npz``, ``progress.csv``
        (and TensorBoard events where installed).
    resume : bool
        Go on from ``out``'s checkpoint up to its ``steps``.
    stream : file, optional
        Where progress goes (default stderr).
    checkpoint_every : float
        Seconds between checkpoints.

    Returns
    -------
    PPO
        The model at the end.

    Raises
    ------
    ValueError
        For a bad configuration, or a folder without a run to resume.
    KeyboardInterrupt
        After saving, on Ctrl-C.
    """
    stream = stream or sys.stderr
    out = Path(out)
    if resume:
        try:
            config = TrainConfig(**json.loads((out / "config.json").read_text()))
        except (OSError, ValueError, TypeError) as exc:
            raise ValueError(f"{out}: no run to resume ({exc})") from None
        if not (out / "checkpoint.zip").is_file():
            raise ValueError(f"{out}: no checkpoint.zip to resume")
    config.preset_values()
    env = make_env(config)
    out.mkdir(parents=True, exist_ok=True)
    if resume:
        model = ScaledLrPPO.load(out / "checkpoint.zip", env=env, device="cpu")
        model.set_logger(configure(str(out), log_formats()))
        torch.set_num_threads(1)
    else:
        model = make_model(config, env, out)
    remaining = config.steps - model.num_timesteps
    callback = ProgressCallback(config.steps, out, config, stream=stream,
                                checkpoint_every=checkpoint_every)
    try:
        if remaining > 0:
            model.learn(remaining, callback=callback, reset_num_timesteps=not resume)
    except KeyboardInterrupt:
        save_run(model, out, config)
        print(f"interrupted at {model.num_timesteps:,} steps; saved to {out}; resume with: "
              f"sls train --resume {out}", file=stream, flush=True)
        raise
    save_run(model, out, config)
    return model


__all__ = ["PRESETS", "Preset", "ProgressCallback", "TrainConfig", "command_line",
           "export_policy", "log_formats", "make_env", "make_model", "save_run", "track_figure8",
           "train", "validate"]
