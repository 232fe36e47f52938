"""A trained policy as a small numpy file: the actor's weights, its observation and metadata.

The file (``.npz``, no pickled objects) holds the mean of the actor, a multilayer perceptron
``w0, b0, w1, b1, ...`` (``w`` of shape (out, in)) with ``tanh`` between the layers and none
after the last, and ``meta``, a JSON text: ``format`` (:data:`FORMAT`), ``version``
(:data:`VERSION`), ``env`` (:data:`~offboard.learning.ENV_ID`), ``action`` (``structured``, or
``unstructured`` or ``inputs`` for the environment's other actions: :data:`ACTION_SIZES`),
``obs_scale`` (24 divisors), ``obs_bound``, ``output_scale`` (4), ``obs_low`` and ``obs_high``
(24 each: the trained domain, the scaled observations its episodes cover, :func:`observed_range`)
and how it was trained (``uncertainty``, ``reward``, ``preset``, ``steps``, ``seed``,
``command``). Flying it needs numpy only.
"""

from __future__ import annotations

import json
import math
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

FORMAT = "slung-load-policy"
VERSION = 1
#: The observation divisors and bound, and the output units of the action, of the environment
#: (``offboard.learning.env``: OBS_SCALE_LAW, OBS_BOUND, OUTPUT_SCALE), kept here so that a
#: controller needs neither Gymnasium nor torch.
OBS_SCALE = (3.0, 3.0, 3.0, 0.5, 0.5, 0.5, 0.5, 0.5, 2.0, 2.0, 2.0, 2.0, 2.0,
             2.0, 2.0, 2.0, 5.0, 10.0, 20.0, 50.0, 50.0, 50.0, 50.0, 2.0)
OBS_BOUND = 100.0
OUTPUT_SCALE = (10.0, 10.0, 10.0, 1.0)
N_OBS, N_ACT = 24, 20
#: Outputs of the actor per action of the environment (the controller flies ``structured``).
ACTION_SIZES = {"structured": N_ACT, "unstructured": 4, "inputs": 4}
#: The trained domain of a file without its own: the scaled observations that the environment's
#: episodes cover under the nominal law (the actor PPO starts from), from the initial
#: distribution until the termination bounds or 800 steps, nominal m_q = 0.8 x true
#: (``observed_range(None, {"m_q": 0.8}, episodes=1024, seed=1)``, rounded outward).
DEFAULT_OBS_LOW = (-0.217, -0.308, -1.714, -0.53, -0.292, -0.499, -0.266, -0.089, -0.702, -0.729,
                   -0.861, -0.294, -0.161, -0.544, -0.403, -0.075, -0.315, -0.184, -0.232, -0.614,
                   -47.992, -69.01, -20.574, -0.092)
DEFAULT_OBS_HIGH = (0.883, 0.31, -0.289, 0.541, 0.345, 0.515, 0.319, 0.253, 0.713, 0.73, 0.861,
                    0.267, 0.159, 0.604, 0.358, 0.062, 0.324, 0.187, 0.221, 0.611, 42.356, 68.1,
                    20.783, 0.106)
#: Beyond the trained domain the correction fades to zero over this share of each entry's span.
DOMAIN_FADE = 0.1


class PolicyError(ValueError):
    """A policy file that cannot be read or does not fit this controller (one line)."""


class Policy:
    """The deterministic correction of a trained actor: observation (24,) -> action (20,).

    (For ``meta["action"]`` ``unstructured`` or ``inputs``, the environment's other actions, the
    output has 4 entries: :data:`ACTION_SIZES`.)

    Parameters
    ----------
    layers : sequence of (ndarray, ndarray)
        (w (out, in), b (out,)) per layer, the first of input 24, the last of output 20 (the
        action's size).
    meta : dict
        The metadata (see the module); ``obs_scale``, ``obs_bound`` and ``output_scale`` default
        to the environment's.

    Raises
    ------
    PolicyError
        For shapes that do not chain from 24 to the action's size, an unknown action, or
        non-finite weights.
    """

    def __init__(self, layers: Sequence[tuple[np.ndarray, np.ndarray]],
                 meta: dict[str, Any] | None = None) -> None:
        self.layers = [(np.asarray(w, dtype=float), np.asarray(b, dtype=float))
                       for w, b in layers]
        meta = dict(meta or {})
        meta.setdefault("format", FORMAT)
        meta.setdefault("version", VERSION)
        meta.setdefault("action", "structured")
        meta.setdefault("obs_scale", list(OBS_SCALE))
        meta.setdefault("obs_bound", OBS_BOUND)
        meta.setdefault("output_scale", list(OUTPUT_SCALE))
        meta.setdefault("obs_low", list(DEFAULT_OBS_LOW))
        meta.setdefault("obs_high", list(DEFAULT_OBS_HIGH))
        self.meta = meta
        n_in = N_OBS
        for i, (w, b) in enumerate(self.layers):
            if w.ndim != 2 or w.shape[1] != n_in or b.shape != (w.shape[0],):
                raise PolicyError(f"policy layer {i}: weights {w.shape} and bias {b.shape} do "
                                  f"not take {n_in} inputs")
            if not (np.all(np.isfinite(w)) and np.all(np.isfinite(b))):
                raise PolicyError(f"policy layer {i} has non-finite weights")
            n_in = w.shape[0]
        action = meta["action"]
        if action not in ACTION_SIZES:
            raise PolicyError(f"policy action {action!r} is not one of {', '.join(ACTION_SIZES)}")
        if not self.layers or n_in != ACTION_SIZES[action]:
            raise PolicyError(f"policy gives {n_in if self.layers else 0} outputs, the "
                              f"{action} correction has {ACTION_SIZES[action]}")
        self.inv_scale = 1.0 / np.asarray(meta["obs_scale"], dtype=float)
        self.obs_bound = float(meta["obs_bound"])
        self.output_scale = np.asarray(meta["output_scale"], dtype=float)
        try:
            self.obs_low, self.obs_high = (np.asarray(meta[k], dtype=float)
                                           for k in ("obs_low", "obs_high"))
        except (TypeError, ValueError):
            self.obs_low = self.obs_high = np.empty(0)
        if not (self.obs_low.shape == self.obs_high.shape == (N_OBS,)
                and np.all(np.isfinite(self.obs_low)) and np.all(np.isfinite(self.obs_high))
                and np.all(self.obs_low < self.obs_high)):
            raise PolicyError(f"policy trained domain (obs_low, obs_high) must be {N_OBS} finite "
                              f"pairs, low < high")

    def observe(self, xbar: Sequence[float], v_r: Sequence[float]) -> np.ndarray:
        """Return the scaled observation [xbar, v_r] of the environment.

        Parameters
        ----------
        xbar : sequence of float, length 20
            Thesis state (2.17) and xi_1..xi_4.
        v_r : sequence of float, length 4
            The reference input (4.23c), m/s^6 and rad/s^2.

        Returns
        -------
        ndarray, shape (24,)
            Divided by the scales, clipped to the bound, NaN put to 0.
        """
        obs = np.concatenate([np.asarray(xbar, dtype=float), np.asarray(v_r, dtype=float)])
        obs = np.clip(obs * self.inv_scale, -self.obs_bound, self.obs_bound)
        return np.nan_to_num(obs, nan=0.0)

    def with_domain(self, low: Sequence[float], high: Sequence[float]) -> Policy:
        """Return this policy with another trained domain (``obs_low``, ``obs_high``).

        Parameters
        ----------
        low, high : sequence of float, length 24
            Bounds of the scaled observation entries (:func:`observed_range`).

        Returns
        -------
        Policy
            The same actor and metadata but for the domain.
        """
        return Policy(self.layers, {**self.meta, "obs_low": [float(v) for v in low],
                                    "obs_high": [float(v) for v in high]})

    def domain_weight(self, obs: np.ndarray) -> np.ndarray:
        """Return how far the correction applies at a scaled observation: 1 in the trained domain.

        1 while every entry is within [``obs_low``, ``obs_high``]; beyond, it falls smoothly
        (a smoothstep, continuous with its slope) to 0 at :data:`DOMAIN_FADE` of the entry's
        span past its bound, the entry farthest out deciding.

        Parameters
        ----------
        obs : ndarray, shape (24,) or (N, 24)
            Scaled observations (:meth:`observe`).

        Returns
        -------
        ndarray, shape () or (N,)
            Weights in [0, 1].
        """
        obs = np.asarray(obs, dtype=float)
        out = np.maximum(self.obs_low - obs, obs - self.obs_high)
        z = np.clip(1.0 - np.max(out / (DOMAIN_FADE * (self.obs_high - self.obs_low)), axis=-1),
                    0.0, 1.0)
        return z * z * (3.0 - 2.0 * z)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Return the actor's mean action, clipped to [-1, 1].

        Parameters
        ----------
        obs : ndarray, shape (24,) or (N, 24)
            Scaled observations.

        Returns
        -------
        ndarray, shape (20,) or (N, 20)
            (a_beta (4), a_alpha (4 x 4, row by row)).
        """
        h = np.asarray(obs, dtype=float)
        last = len(self.layers) - 1
        for i, (w, b) in enumerate(self.layers):
            h = h @ w.T + b
            if i < last:
                h = np.tanh(h)
        return np.clip(h, -1.0, 1.0)

    def save(self, path: str | Path) -> Path:
        """Write the policy file.

        Parameters
        ----------
        path : str or Path
            The ``.npz`` file.

        Returns
        -------
        Path
            The path written.
        """
        path = Path(path)
        arrays = {"meta": np.array(json.dumps(self.meta, sort_keys=True))}
        for i, (w, b) in enumerate(self.layers):
            arrays[f"w{i}"], arrays[f"b{i}"] = w.astype(np.float32), b.astype(np.float32)
        with path.open("wb") as f:
            np.savez_compressed(f, **arrays)
        return path


def load_policy(path: str | Path, action: str = "structured") -> Policy:
    """Read a policy file, checking that it fits the environment and this controller.

    Parameters
    ----------
    path : str or Path
        A ``.npz`` file written by :meth:`Policy.save`.
    action : str
        The action it must have been trained with (a key of :data:`ACTION_SIZES`; the
        controller flies ``structured``, whose observation scale is checked too, and its
        output scale is 4 numbers > 0).

    Returns
    -------
    Policy
        The policy.

    Raises
    ------
    PolicyError
        One line: the file is missing, not a policy file, corrupt, of another format version,
        action or observation.
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except FileNotFoundError:
        raise PolicyError(f"policy file {path}: not found") from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise PolicyError(f"policy file {path}: not a policy file ({exc})") from None
    if "meta" not in arrays:
        raise PolicyError(f"policy file {path}: not a policy file (no metadata)")
    try:
        meta = json.loads(str(arrays.pop("meta")))
    except json.JSONDecodeError:
        raise PolicyError(f"policy file {path}: corrupt metadata") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise PolicyError(f"policy file {path}: not a policy file (format "
                          f"{meta.get('format') if isinstance(meta, dict) else None!r})")
    if meta.get("version") != VERSION:
        raise PolicyError(f"policy file {path}: format version {meta.get('version')!r}, this "
                          f"controller reads version {VERSION}")
    if meta.get("action") != action:
        want = ("the controller corrects the law with the structured action"
                if action == "structured" else f"expected {action!r}")
        raise PolicyError(f"policy file {path}: action {meta.get('action')!r}, {want}")
    if action == "structured":
        # the observation must be this one; the output scale is the file's own (the
        # controller applies it)
        have = meta.get("obs_scale")
        if not (isinstance(have, list) and len(have) == len(OBS_SCALE)
                and all(isinstance(v, (int, float)) and math.isclose(v, w)
                        for v, w in zip(have, OBS_SCALE))):
            raise PolicyError(f"policy file {path}: trained with another obs_scale ({have!r})")
        have = meta.get("output_scale")
        if not (isinstance(have, list) and len(have) == len(OUTPUT_SCALE)
                and all(isinstance(v, (int, float)) and math.isfinite(v) and v > 0
                        for v in have)):
            raise PolicyError(f"policy file {path}: output_scale must be 4 numbers > 0 "
                              f"({have!r})")
    n = len(arrays) // 2
    if sorted(arrays) != sorted([f"w{i}" for i in range(n)] + [f"b{i}" for i in range(n)]):
        raise PolicyError(f"policy file {path}: unexpected arrays {sorted(arrays)}")
    try:
        return Policy([(arrays[f"w{i}"], arrays[f"b{i}"]) for i in range(n)], meta)
    except PolicyError as exc:
        raise PolicyError(f"policy file {path}: {exc}") from None


def observed_range(actor: Any, uncertainty: Any, episodes: int = 256, seed: int = 1,
                   **kwargs: Any) -> tuple[list[float], list[float]]:
    """Measure the scaled observations that an actor's episodes in the environment cover.

    The episodes start from the environment's initial distribution and run until its
    termination bounds or ``max_steps``; a policy's trained domain is this range of its own
    episodes (``obs_low``, ``obs_high``). Needs the ``learn`` extra (the environment).

    Parameters
    ----------
    actor : callable, None or "ideal"
        As :func:`offboard.learning.evaluate.run_episodes` (None: the nominal law).
    uncertainty : dict
        As ``make_vec_env``.
    episodes : int
        Environments, one episode each.
    seed : int
        Seed of the initial conditions (keep it apart from the validation's, 12345).
    **kwargs
        Other options of ``make_vec_env``.

    Returns
    -------
    low, high : list of float, length 24
        The smallest and largest value of each scaled observation entry.
    """
    from offboard.learning.evaluate import run_episodes

    low, high = np.full(N_OBS, np.inf), np.full(N_OBS, -np.inf)

    def widen(env: Any, obs: np.ndarray, alive: np.ndarray) -> None:
        seen = obs[alive]
        low[:] = np.minimum(low, seen.min(axis=0))
        high[:] = np.maximum(high, seen.max(axis=0))

    run_episodes(actor, uncertainty, episodes, seed, on_step=widen, **kwargs)
    return low.tolist(), high.tolist()


def shipped_policy_path() -> Path:
    """Return the path of the policy that ships with the package.

    Returns
    -------
    Path
        ``offboard/learning/policies/m_q-0.8.npz``.
    """
    return Path(__file__).with_name("policies") / "m_q-0.8.npz"


__all__ = ["ACTION_SIZES", "DEFAULT_OBS_HIGH", "DEFAULT_OBS_LOW", "DOMAIN_FADE", "FORMAT", "N_ACT",
           "N_OBS", "OBS_BOUND", "OBS_SCALE", "OUTPUT_SCALE", "Policy", "PolicyError", "VERSION",
           "load_policy", "observed_range", "shipped_policy_path"]
