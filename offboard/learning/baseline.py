"""The least-squares baseline: a correction linear in its parameters (thesis 4.30).

The thesis notes (§4.2, after [52]) that with corrections beta_theta = sum_k theta_k beta_k(x),
alpha_theta = sum_k theta_k alpha_k(x) of fixed basis functions the problem (4.29) is a convex
(quadratic) one. Here the basis is the monomials of the environment's scaled observation
(:func:`polynomial_features`: 1, the 24 entries and, for degree 2, their 300 products), and the
correction is the structured action with a_beta = W^T phi(obs) and a_alpha = 0 (see
``docs/learning.md``). The loss (4.28) is quadratic in the action: at a state,
ell(a) = |G (c(a) - c*)|^2 with c(a) = s a_beta + a_alpha v_r the correction of y^(r), c* that
of the exact correction (``env.ideal_action()``) and G = A_p alpha_n (:func:`output_correction`).
The fit minimizes sum |c - c*|^2 over logged states by least squares (one linear solve, a small
ridge term), output by output; G is within a few per cent of the identity for a mass error
(2.3 % at nominal m_q = 0.8 x true), so that is the minimizer of the logged states' mean loss
to that accuracy. The basis has v_r and its products with the state, which is what a_alpha v_r
of c* is made of. The states are logged from rollouts of the nominal law from random initial
conditions (:func:`fit_least_squares`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from offboard.learning.evaluate import run_episodes
from offboard.learning.problem import INPUTS


def polynomial_features(obs: np.ndarray, degree: int = 2) -> np.ndarray:
    """Return the monomials of the observation up to a degree.

    Parameters
    ----------
    obs : ndarray, shape (N, 24)
        Scaled observations of the environment.
    degree : {1, 2}
        1: [1, obs]; 2: also obs_i obs_j (i <= j).

    Returns
    -------
    ndarray, shape (N, 25) or (N, 325)
        The basis functions at each observation.

    Raises
    ------
    ValueError
        For another degree.
    """
    if degree not in (1, 2):
        raise ValueError(f"degree must be 1 or 2, got {degree!r}")
    o = np.atleast_2d(np.asarray(obs, dtype=float))
    parts = [np.ones((o.shape[0], 1)), o]
    if degree == 2:
        i, j = np.triu_indices(o.shape[1])
        parts.append(o[:, i] * o[:, j])
    return np.concatenate(parts, axis=1)


@dataclass
class LinearCorrection:
    """The correction a = W^T phi(obs), linear in W (thesis 4.30).

    Parameters
    ----------
    weights : ndarray, shape (K, 4)
        W (of a_beta).
    degree : int
        Of :func:`polynomial_features`.
    """

    weights: np.ndarray
    degree: int = 2

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Return the actions (N, 20) of observations (N, 24) (a_alpha zero), in [-1, 1]."""
        a_beta = np.clip(polynomial_features(obs, self.degree) @ self.weights, -1.0, 1.0)
        return np.concatenate([a_beta, np.zeros((a_beta.shape[0], 16))], axis=1)


def output_correction(env: Any) -> tuple[np.ndarray, np.ndarray]:
    """Return each environment's exact correction of y^(r) and the loss' metric.

    With vbar = beta_n + alpha_n (v_r + c) and y^(r) = b_p + A_p vbar, the error
    v_r - y^(r) of (4.28) is G (c* - c), G = A_p alpha_n, c* the correction of the exact action.

    Parameters
    ----------
    env : SlungLoadVectorEnv
        With the structured action, on the thesis' plant, after a reset.

    Returns
    -------
    c_star : ndarray, shape (N, 4)
        s a*_beta + a*_alpha v_r of ``env.ideal_action()`` (m/s^6, rad/s^2).
    G : ndarray, shape (N, 4, 4)
        A_p alpha_n.
    """
    rows, a = env.input_rows, env.ideal_action()
    n = rows.shape[0]
    A_p = rows[:, INPUTS["A"]].reshape(n, 4, 4)
    alpha_n = rows[:, INPUTS["alpha"]].reshape(n, 4, 4)
    v_r = rows[:, INPUTS["v_r"]]
    c_star = env.output_scale * a[:, :4] + np.einsum("nij,nj->ni", a[:, 4:].reshape(n, 4, 4), v_r)
    return c_star, A_p @ alpha_n


def collect(uncertainty: Any, episodes: int = 64, seed: int = 0, every: int = 2,
            **kwargs: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Log states of nominal-law rollouts with their exact correction and loss metric.

    Parameters
    ----------
    uncertainty : dict
        As ``make_vec_env``.
    episodes : int
        Rollouts from random initial conditions.
    seed : int
        Their seed (take another than the validation's).
    every : int
        Keep every ``every``-th step.
    **kwargs
        Other options of ``make_vec_env``.

    Returns
    -------
    obs : ndarray, shape (M, 24)
        The observations.
    c_star, G : ndarray, shapes (M, 4), (M, 4, 4)
        :func:`output_correction` at them.
    """
    logged: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    step = [0]

    def log(env: Any, obs: np.ndarray, alive: np.ndarray) -> None:
        step[0] += 1
        if step[0] % every:
            return
        c, G = output_correction(env)
        keep = alive & np.isfinite(c).all(axis=1) & np.isfinite(G).all(axis=(1, 2))
        logged.append((obs[keep].astype(float), c[keep], G[keep]))

    run_episodes(None, uncertainty, episodes, seed, on_step=log, **kwargs)
    obs, c_star, G = (np.concatenate(parts) for parts in zip(*logged))
    return obs, c_star, G


def fit(obs: np.ndarray, c_star: np.ndarray, output_scale: np.ndarray, degree: int = 2,
        ridge: float = 1e-8) -> LinearCorrection:
    """Fit a_beta = W^T phi(obs) to c* / s by least squares (one solve).

    Parameters
    ----------
    obs, c_star : ndarray, shapes (M, 24), (M, 4)
        As :func:`collect` returns them.
    output_scale : ndarray, shape (4,)
        s of the environment.
    degree : int
        Of :func:`polynomial_features`.
    ridge : float
        Tikhonov weight, relative to the mean diagonal of the normal matrix.

    Returns
    -------
    LinearCorrection
        The fit.
    """
    K = polynomial_features(obs[:1], degree).shape[1]
    H, g = np.zeros((K, K)), np.zeros((K, 4))
    target = c_star / np.asarray(output_scale, dtype=float)
    for lo in range(0, obs.shape[0], 4096):  # normal equations, chunk by chunk
        phi = polynomial_features(obs[lo:lo + 4096], degree)
        H += phi.T @ phi
        g += phi.T @ target[lo:lo + 4096]
    H[np.diag_indices_from(H)] += ridge * np.trace(H) / K
    return LinearCorrection(np.linalg.solve(H, g), degree)


def fit_least_squares(uncertainty: Any, episodes: int = 64, seed: int = 0, degree: int = 2,
                      ridge: float = 1e-8, **kwargs: Any) -> tuple[LinearCorrection,
                                                                   dict[str, float]]:
    """Log nominal-law rollouts and fit the least-squares correction to them.

    Parameters
    ----------
    uncertainty : dict
        As ``make_vec_env``.
    episodes : int
        Rollouts (see :func:`collect`).
    seed : int
        Their seed.
    degree, ridge
        As :func:`fit`.
    **kwargs
        Other options of ``make_vec_env``.

    Returns
    -------
    LinearCorrection
        The fit.
    dict
        ``samples`` (states), ``features`` (K), ``collect_s`` and ``fit_s`` (wall time, s),
        ``ell_train_nominal`` and ``ell_train`` (mean loss (4.28) of the logged states without
        and with the fit, exact: with G), ``metric_deviation`` (largest entry of |G - I|).
    """
    from offboard.learning.env import OUTPUT_SCALE

    s = np.asarray(kwargs.get("output_scale", OUTPUT_SCALE), dtype=float)
    t0 = time.perf_counter()
    obs, c_star, G = collect(uncertainty, episodes, seed, **kwargs)
    t1 = time.perf_counter()
    model = fit(obs, c_star, s, degree, ridge)
    t2 = time.perf_counter()

    def mean_loss(c: np.ndarray) -> float:
        return float(np.mean(np.sum(np.einsum("nij,nj->ni", G, c - c_star) ** 2, axis=1)))

    return model, {"samples": int(obs.shape[0]), "features": int(model.weights.shape[0]),
                   "collect_s": t1 - t0, "fit_s": t2 - t1,
                   "ell_train_nominal": mean_loss(np.zeros_like(c_star)),
                   "ell_train": mean_loss(s * model(obs)[:, :4]),
                   "metric_deviation": float(np.abs(G - np.eye(4)).max())}


__all__ = ["LinearCorrection", "collect", "fit", "fit_least_squares", "output_correction",
           "polynomial_features"]
