"""Stable-Baselines3 adaptation: split actor/critic learning rates, the batched env as a VecEnv."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.vec_env.base_vec_env import VecEnv


class SplitLrPolicy(ActorCriticPolicy):
    """SB3's actor-critic with separate learning rates: the critic's is ``critic_lr_scale``
    times the actor's (the optimizer's parameter groups carry ``lr_scale``).

    Parameters
    ----------
    *args, **kwargs
        As :class:`stable_baselines3.common.policies.ActorCriticPolicy`.
    critic_lr_scale : float
        Critic learning rate / actor learning rate.
    """

    def __init__(self, *args: Any, critic_lr_scale: float = 1.0, **kwargs: Any) -> None:
        self.critic_lr_scale = critic_lr_scale
        super().__init__(*args, **kwargs)

    def _build(self, lr_schedule: Callable[[float], float]) -> None:
        super()._build(lr_schedule)
        with torch.no_grad():  # start from the nominal law: zero mean correction
            self.action_net.weight.zero_()
            self.action_net.bias.zero_()
        critic = [*self.mlp_extractor.value_net.parameters(), *self.value_net.parameters()]
        ids = {id(p) for p in critic}
        actor = [p for p in self.parameters() if id(p) not in ids]
        lr = lr_schedule(1)
        self.optimizer = self.optimizer_class(
            [{"params": actor, "lr": lr, "lr_scale": 1.0},
             {"params": critic, "lr": lr * self.critic_lr_scale,
              "lr_scale": self.critic_lr_scale}], lr=lr, **self.optimizer_kwargs)


class ScaledLrPPO(PPO):
    """PPO whose learning-rate schedule keeps each parameter group's ``lr_scale``."""

    def _update_learning_rate(self, optimizers: Any) -> None:
        lr = self.lr_schedule(self._current_progress_remaining)
        self.logger.record("train/learning_rate", lr)
        for group in self.policy.optimizer.param_groups:
            group["lr"] = lr * group.get("lr_scale", 1.0)


class SB3VecEnv(VecEnv):
    """Stable-Baselines3's ``VecEnv`` over a :class:`~offboard.learning.env.SlungLoadVectorEnv`.

    A finished environment starts its next episode in the same step (SB3's convention), with
    ``terminal_observation``, ``TimeLimit.truncated`` and ``episode`` (return ``r``, length
    ``l``) in its info. :attr:`ell_sum` and :attr:`ell_count` accumulate the loss (4.28),
    :attr:`episodes` and :attr:`full_episodes` count the episodes finished and those that ran
    their length. The first episode of each environment after :meth:`reset` is cut at a
    random length (uniform in 1..max_steps, a truncation), so that the environments do not
    all start and end their episodes together (a rollout then holds every phase of an
    episode).

    Parameters
    ----------
    env : SlungLoadVectorEnv
        The environments.
    action_scale : array_like, optional
        PPO's actions are multiplied by it (per entry, (A,)) before they reach ``env``: the
        environment's action per unit of PPO's (default 1).
    """

    def __init__(self, env: Any, action_scale: Any = None) -> None:
        self.env = env
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)
        self.action_scale = (None if action_scale is None
                             else np.asarray(action_scale, dtype=float))
        self._actions: np.ndarray | None = None
        self._return = np.zeros(env.num_envs)
        self._length = np.zeros(env.num_envs, dtype=np.int64)
        self._limit = np.full(env.num_envs, env.max_steps, dtype=np.int64)
        self.ell_sum = 0.0
        self.ell_count = 0
        self.episodes = 0
        self.full_episodes = 0

    def reset(self) -> np.ndarray:
        """Start every environment (seeded by :meth:`seed` when it was called).

        Returns
        -------
        ndarray, shape (N, 24)
            The observations.
        """
        seed = self._seeds[0] if self._seeds and self._seeds[0] is not None else None
        obs, _ = self.env.reset(seed=seed)
        self._reset_seeds()
        self._return[:] = 0.0
        self._length[:] = 0
        self._limit = self.env.np_random.integers(1, self.env.max_steps + 1, self.num_envs)
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        """Keep the actions for :meth:`step_wait`.

        Parameters
        ----------
        actions : ndarray, shape (N, A)
            One action per environment (A = 20 for the structured correction).
        """
        self._actions = actions

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        """Step every environment; reset the finished ones.

        Returns
        -------
        obs : ndarray, shape (N, 24)
        rewards : ndarray, shape (N,), float32
        dones : ndarray of bool, shape (N,)
        infos : list of dict
        """
        actions = (self._actions if self.action_scale is None
                   else np.asarray(self._actions, dtype=float) * self.action_scale)
        obs, rew, term, trunc, info = self.env.step(actions)
        if "ell" in info:
            ell = info["ell"]
            ok = np.isfinite(ell)
            self.ell_sum += float(ell[ok].sum())
            self.ell_count += int(ok.sum())
        self._return += rew
        self._length += 1
        full = trunc
        trunc = trunc | ((self._length >= self._limit) & ~term)
        done = term | trunc
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if done.any():
            for i in np.flatnonzero(done):
                infos[i] = {"terminal_observation": obs[i].copy(),
                            "TimeLimit.truncated": bool(trunc[i]),
                            "episode": {"r": float(self._return[i]),
                                        "l": int(self._length[i]), "t": 0.0}}
            self.episodes += int(done.sum())
            self.full_episodes += int(full.sum())
            self._return[done] = 0.0
            self._length[done] = 0
            self._limit[done] = self.env.max_steps
            obs, _ = self.env.reset(options={"reset_mask": done})
        return obs, rew.astype(np.float32), done, infos

    def close(self) -> None:
        """Close the environments."""
        self.env.close()

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        """Return the attribute of the vector environment, once per environment.

        Parameters
        ----------
        attr_name : str
            Attribute of the Gymnasium vector environment.
        indices : None, int or sequence of int
            Environments asked (SB3's convention; None: all).

        Returns
        -------
        list
            The attribute, repeated once per environment asked.
        """
        return [getattr(self.env, attr_name)] * len(self._get_indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        """Set an attribute of the vector environment (all environments share it).

        Parameters
        ----------
        attr_name : str
            Attribute of the Gymnasium vector environment.
        value : object
            Its new value.
        indices : None, int or sequence of int
            Ignored: the environments are one array program.
        """
        setattr(self.env, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: Any = None,
                   **method_kwargs: Any) -> list[Any]:
        """Call a method of the vector environment, once for all environments.

        Parameters
        ----------
        method_name : str
            Method of the Gymnasium vector environment.
        *method_args, **method_kwargs
            Passed on to it.
        indices : None, int or sequence of int
            Ignored: the environments are one array program.

        Returns
        -------
        list
            One element: what the method returned.
        """
        return [getattr(self.env, method_name)(*method_args, **method_kwargs)]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        """Say that no environment is wrapped.

        Parameters
        ----------
        wrapper_class : type
            Gymnasium wrapper class asked about.
        indices : None, int or sequence of int
            Environments asked (None: all).

        Returns
        -------
        list of bool
            False for each environment asked.
        """
        return [False] * len(self._get_indices(indices))


__all__ = ["SB3VecEnv", "ScaledLrPPO", "SplitLrPolicy"]
