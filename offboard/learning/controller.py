"""The DEA tracking law with a learned correction (thesis 4.26) as a flight controller.

With the structured action a = (a_beta, a_alpha) of the environment, the corrected law is

    vbar = (beta_n + beta_theta) + (alpha_n + alpha_theta) v_r
         = beta_n + alpha_n (v_r + s a_beta + a_alpha v_r),

the nominal law evaluated at the corrected reference input v_r' = v_r + s a_beta + a_alpha v_r
(s the output scale). :class:`LearnedController` is :class:`~offboard.control.tracking.
DEAController` (its compensator, error integrals, guards and hover fallback) with v_r replaced
by v_r' before the law is evaluated; the correction comes from a
:class:`~offboard.learning.policy.Policy` of the observation the policy was trained on. A
correction that is not finite is dropped (the nominal law's command, ``status`` says so), and
so is any correction where the load is farther off its reference than the training episodes
went (1 m, 2 m/s: the environment's termination bounds).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from offboard.control.tracking import DEAController, _all_finite
from offboard.learning.policy import Policy, load_policy, shipped_policy_path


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
    trained_error : (float, float)
        The load's position (m) and velocity (m/s) errors beyond which the policy was never
        trained (the environment's termination bounds): there the nominal law alone.

    Attributes
    ----------
    correction : ndarray, shape (20,)
        The last action (a_beta, a_alpha); zero when it was dropped.

    Raises
    ------
    PolicyError
        For a policy file that is missing, corrupt or does not fit (one line).
    """

    policy: Policy | str | Path | None = None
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

    def _corrected(self, xs: list[float], e: list[float],
                   v_r: list[float]) -> tuple[list[float], str]:
        """Return v_r' = v_r + s a_beta + a_alpha v_r, and a note when a correction is dropped.

        v_r itself (no note) where the load is farther off its reference than the policy was
        trained for, or v_r is not finite (the law's guards take that); v_r with a note when
        the correction is not finite. ``xs``: the state (16,); ``e``: the output errors and
        their derivatives (20,), output by output.
        """
        trained = (e[0] ** 2 + e[6] ** 2 + e[12] ** 2 <= self.trained_error[0] ** 2
                   and e[1] ** 2 + e[7] ** 2 + e[13] ** 2 <= self.trained_error[1] ** 2)
        if not (trained and _all_finite(v_r)):
            self.correction = np.zeros(20)
            return v_r, ""
        a = np.asarray(self.policy(self.policy.observe([*xs, *self.xi], v_r)), dtype=float)
        v = np.asarray(v_r)
        if a.shape == (20,):
            with np.errstate(all="ignore"):
                v_c = v + np.asarray(self._s) * a[:4] + a[4:20].reshape(4, 4) @ v
        if a.shape != (20,) or not np.all(np.isfinite(v_c)):
            self.correction = np.zeros(20)
            return v_r, "correction not finite: nominal law"
        self.correction = a
        return v_c.tolist(), ""


__all__ = ["LearnedController"]
