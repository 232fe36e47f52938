"""The DEA tracking law with a learned correction (thesis 4.26) as a flight controller.

With the structured action a = (a_beta, a_alpha) of the environment, the corrected law is

    vbar = (beta_n + beta_theta) + (alpha_n + alpha_theta) v_r
         = beta_n + alpha_n (v_r + s a_beta + a_alpha v_r),

the nominal law evaluated at the corrected reference input v_r' = v_r + s a_beta + a_alpha v_r
(s the output scale). :class:`LearnedController` is :class:`~offboard.control.tracking.
DEAController` (its compensator, error integrals, guards and hover fallback) with v_r replaced
by v_r' before the law is evaluated; the correction comes from a
:class:`~offboard.learning.policy.Policy` of the observation the policy was trained on. A
correction that is not finite is dropped (the nominal law's command, ``status`` says so).

The correction applies only in the domain the policy was trained on: it is weighted by
:meth:`~offboard.learning.policy.Policy.domain_weight` of the observation (1 while every scaled
entry is within the range its episodes covered, falling smoothly to 0 beyond it) and by the same
fade of the load's position and velocity errors past the environment's termination bounds
(1 m, 2 m/s). Outside, the law is the nominal one, and ``status`` says so on the step it leaves
the domain. The action itself is the policy's, within the action box [-1, 1] it was trained in.

A policy trained for one vehicle-mass error (``uncertainty`` {"m_q": f} in its file: the true
mass 1/f times the model's) corrects that error. With the mass estimate on, the correction is
also scaled by the estimated mass error over that one, (m_hat / m_q - 1) / (1/f - 1), clipped to
[-1, 1]: the ideal correction is, to first order, proportional to the mass error, so the
scaled one serves other masses, and none at all is applied to a vehicle of the model's mass.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from offboard.control.tracking import DEAController, _all_finite
from offboard.learning.policy import DOMAIN_FADE, Policy, load_policy, shipped_policy_path


@dataclass
class LearnedController(DEAController):
    """DEA tracking controller with a learned correction of the linearizing law (4.26).

    ``ctrl(t, x)`` takes the thesis state (16,) and returns a :class:`ControlOutput`, as
    :class:`DEAController`.

    Parameters
    ----------
    body : airframe.Body or airframe.Airframe
        The nominal vehicle (the law's parameters).
    trajectory : Trajectory
        y_d(t) as a (4, 7) array.
    policy : Policy, str, Path or None
        The correction: a policy, a policy file, or None for the shipped one
        (:func:`~offboard.learning.policy.shipped_policy_path`).
    rate_hz : float
        Calls per second, Hz (as DEAController; the policy was trained at 250 Hz).
    gains : DEAGains, optional
        As DEAController (the policy was trained with the default).
    min_thrust : float
        As DEAController, N.
    estimate_mass : bool
        As DEAController, but on by default: the policies of ``sls train`` are trained on the
        thesis' plant, whose extension has the vehicle's true parameters (its footnote 6); the
        mass estimate is what gives the controller that extension as flown.
    trained_error : (float, float)
        The load's position (m) and velocity (m/s) errors beyond which the policy was never
        trained (the environment's termination bounds): the correction fades out past them
        (to zero at 1 + DOMAIN_FADE times the bound), and there the nominal law alone.

    Attributes
    ----------
    correction : ndarray, shape (20,)
        The last action (a_beta, a_alpha) as applied, times ``weight``; zero when dropped.
    weight : float
        The last step's share of the correction, in [-1, 1]: the trained domain's weight (1 in
        it, 0 outside) times ``schedule``.
    schedule : float
        The last step's scale of the correction by the estimated mass error (1 where the policy
        was not trained for one vehicle-mass error or the mass is not estimated).

    Raises
    ------
    PolicyError
        For a policy file that is missing, corrupt or does not fit (one line).
    """

    policy: Policy | str | Path | None = None
    estimate_mass: bool = True
    trained_error: tuple[float, float] = (1.0, 2.0)
    compiled_step: bool = field(default=False, init=False)

    def __post_init__(self) -> None:
        """Load the policy, then build the DEA controller (its Python step)."""
        if not isinstance(self.policy, Policy):
            self.policy = load_policy(shipped_policy_path() if self.policy is None
                                      else self.policy)
        self.compiled_step = False
        super().__post_init__()
        self._s = self.policy.output_scale.tolist()
        self.correction = np.zeros(20)
        factor = self.policy.meta.get("uncertainty", {})
        factor = factor.get("m_q") if isinstance(factor, dict) and len(factor) == 1 else None
        self._trained_ratio = (1.0 / float(factor) if isinstance(factor, (int, float))
                               and factor > 0 and factor != 1 and self.mass is not None
                               else None)  # true / model mass the correction is for

    def reset(self, t: float, x: np.ndarray, xi: np.ndarray | None = None) -> None:
        """Start at a time and state, as :meth:`DEAController.reset`, in the trained domain.

        Parameters
        ----------
        t : float
            Time, s.
        x : ndarray, shape (16,)
            Thesis state.
        xi : ndarray, shape (4,), optional
            Compensator states.
        """
        super().reset(t, x, xi)
        self.weight = 1.0
        self.schedule = 1.0
        self._outside = False

    def _error_weight(self, e: list[float]) -> float:
        """The fade of the load's position and velocity errors past ``trained_error``."""
        past = max(math.sqrt(e[0] ** 2 + e[6] ** 2 + e[12] ** 2) / self.trained_error[0],
                   math.sqrt(e[1] ** 2 + e[7] ** 2 + e[13] ** 2) / self.trained_error[1]) - 1.0
        z = min(max(1.0 - past / DOMAIN_FADE, 0.0), 1.0)
        return z * z * (3.0 - 2.0 * z)

    def _corrected(self, xs: list[float], e: list[float],
                   v_r: list[float]) -> tuple[list[float], str]:
        """Return v_r' = v_r + w (s a_beta + a_alpha v_r), and a note for ``status``.

        w: the share of the correction in the trained domain (``weight``). v_r itself where w
        is 0 (with a note on the step the state leaves the domain), or v_r is not finite (the
        law's guards take that); v_r with a note when the correction is not finite. ``xs``: the
        state (16,); ``e``: the output errors and their derivatives (20,), output by output.
        """
        self.correction = np.zeros(20)
        if not _all_finite(v_r):
            return v_r, ""
        obs = self.policy.observe([*xs, *self.xi], v_r)
        w = (self._error_weight(e) if all(map(math.isfinite, e)) else 0.0)
        w = min(w, float(self.policy.domain_weight(obs)))
        if self._trained_ratio is not None:
            error = self.mass.m_hat / self.body.m_q - 1.0
            self.schedule = min(max(error / (self._trained_ratio - 1.0), -1.0), 1.0)
            w *= self.schedule
        self.weight = w
        if w == 0.0:
            if self.schedule == 0.0:  # the estimate finds no mass error: nothing to correct
                return v_r, ""
            note = "" if self._outside else "outside the trained domain: nominal law"
            self._outside = True
            return v_r, note
        self._outside = False
        a = np.asarray(self.policy(obs), dtype=float)
        v = np.asarray(v_r)
        if a.shape == (20,):
            with np.errstate(all="ignore"):
                v_c = v + w * (np.asarray(self._s) * a[:4] + a[4:20].reshape(4, 4) @ v)
        if a.shape != (20,) or not np.all(np.isfinite(v_c)):
            return v_r, "correction not finite: nominal law"
        self.correction = w * a
        return v_c.tolist(), ""


__all__ = ["LearnedController"]
