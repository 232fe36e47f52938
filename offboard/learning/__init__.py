"""Learning a correction to the nominal linearizing law (thesis Chapter 4).

``make_vec_env(num_envs, ...)`` builds the thesis' learning problem (4.21-4.29) as a batched
Gymnasium environment (:class:`~offboard.learning.env.SlungLoadVectorEnv`); one environment is
registered with Gymnasium as ``SlungLoad-v0`` (``gymnasium.make("SlungLoad-v0", ...)``, and
``gymnasium.make_vec("SlungLoad-v0", num_envs, vectorization_mode="vector_entry_point")``). Needs
the ``learn`` extra (Gymnasium); ``docs/learning.md`` describes the problem.
"""

from __future__ import annotations

from typing import Any

ENV_ID = "SlungLoad-v0"


def make_vec_env(num_envs: int, *, uncertainty: Any = None, reward: str = "linearization",
                 trajectory: Any = "figure8", seed: int | None = None, **kwargs: Any) -> Any:
    """Build N environments of the thesis' learning problem as one Gymnasium ``VectorEnv``.

    Parameters
    ----------
    num_envs : int
        N.
    uncertainty : dict, optional
        {parameter: nominal/true factor or (low, high)}, e.g. ``{"m_q": 0.8}``; default the
        exact model.
    reward : {"linearization", "tracking"}
        The loss (4.28) or the output error (4.32).
    trajectory : {"figure8", "hover"} or Figure8
        The reference.
    seed : int, optional
        Seed of the first reset.
    **kwargs
        The other options of :class:`~offboard.learning.env.SlungLoadVectorEnv` (``action``,
        ``extension``, ``derivatives``, ``loss``, ``loss_window``, ``disturbance``,
        ``vehicle``, ``max_steps``, rates, scales, ``gains``, ``limits``).

    Returns
    -------
    SlungLoadVectorEnv
        The environments.

    Raises
    ------
    ValueError
        For a bad option.
    ImportError
        Without Gymnasium (install the ``learn`` extra).
    """
    from offboard.learning.env import SlungLoadVectorEnv

    return SlungLoadVectorEnv(num_envs, uncertainty=uncertainty, reward=reward,
                              trajectory=trajectory, seed=seed, **kwargs)


def _register() -> None:
    try:
        import gymnasium
    except ImportError:  # the learn extra is not installed: nothing to register
        return
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(ENV_ID, entry_point="offboard.learning.env:SlungLoadEnv",
                           vector_entry_point="offboard.learning.env:SlungLoadVectorEnv")


def __getattr__(name: str) -> Any:
    """``LearnedController`` (:mod:`offboard.learning.controller`), imported when first used."""
    if name == "LearnedController":
        from offboard.learning.controller import LearnedController

        return LearnedController
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


_register()

__all__ = ["ENV_ID", "LearnedController", "make_vec_env"]
