"""The thesis' Chapter 4 problem as a batched Gymnasium environment (see ``docs/learning.md``).

:class:`SlungLoadVectorEnv` runs N environments as one array program: per step a few compiled
calls on (N, ...) arrays (:mod:`offboard.learning.problem`) and numpy between them, no Python
loop over environments. :class:`SlungLoadEnv` is one environment (Gymnasium's ``Env``).

Per control period (1/250 s, as ``sls fly``): the action is composed with the nominal law into
the plant's input, the loss (4.28) is evaluated at the state it is applied in, the true plant is
integrated (RK4 substeps at >= 1 kHz, the input held), and the nominal law is evaluated at the
new state for the next observation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from airframe import Airframe, Body
from offboard.control.model import parameter_vector
from offboard.control.tracking import DEAGains, spec_gains
from offboard.control.trajectory import Figure8, figure8, thesis_tracking
from offboard.learning import plant
from offboard.learning.output_derivatives import OutputDerivatives
from offboard.learning.problem import INPUTS, N_INPUTS, compiled_problem, ideal_correction
from offboard.learning.uncertainty import (
    Disturbance,
    Spec,
    Uncertainty,
    parse_disturbance,
    parse_uncertainty,
)

REWARDS = ("linearization", "tracking")
REWARD_SHAPES = ("inverse", "log")
#: Decades of the cost over which the log reward falls from 1 to 0.
LOG_REWARD_DECADES = 5.0
ACTIONS = ("structured", "unstructured", "inputs")
TRAJECTORIES = ("figure8", "hover")
EXTENSIONS = ("true", "nominal")
DERIVATIVES = ("nominal", "true")
LOSSES = ("exact", "estimated")

#: Divisors of the observation [xbar, v_r] (24): p (m), alpha, beta, phi, theta, psi (rad),
#: v (m/s), gamma_alpha, gamma_beta (rad/s), omega (rad/s), xi_1..xi_4 (m/s^2..m/s^5), v_r.
OBS_SCALE_LAW = np.array([3.0, 3.0, 3.0, 0.5, 0.5, 0.5, 0.5, 0.5, 2.0, 2.0, 2.0, 2.0, 2.0,
                          2.0, 2.0, 2.0, 5.0, 10.0, 20.0, 50.0, 50.0, 50.0, 50.0, 2.0])
#: Bound of the scaled observation (an entry beyond it is clipped; NaN is put to 0).
OBS_BOUND = 100.0
#: Divisors of the observation of the direct problem [x (16), p - p_d, psi - psi_d,
#: v - v_d, psi_dot - psi_dot_d].
OBS_SCALE_INPUTS = np.concatenate([OBS_SCALE_LAW[:16], [1.0, 1.0, 1.0, 0.5, 2.0, 2.0, 2.0,
                                                        2.0]])
#: Output units of the corrections: the action a = (a_beta (4), a_alpha (4 x 4)) gives
#: beta_theta = alpha_n (s a_beta) and alpha_theta = alpha_n a_alpha (4.26), a correction of
#: y^(r) per unit action of s (``output_scale``, default OUTPUT_SCALE: m/s^6 on p, rad/s^2 on
#: psi), and a relative one of the gain from v_r.
OUTPUT_SCALE = np.array([10.0, 10.0, 10.0, 1.0])
#: Half-widths of the uniform deviation of the initial thesis state from the reference's
#: (init_noise = 1): p 0.1 m, angles 0.05 rad, v 0.1 m/s, angle rates and omega 0.05 rad/s.
INIT_SPREAD = np.array([0.1] * 3 + [0.05] * 5 + [0.1] * 3 + [0.05] * 5)
#: Reward scale of the loss (4.28), the units of y^(r) squared.
ELL_SCALE = 1.0
#: Torque per unit action of the direct problem, per unit of the nominal inertia (rad/s^2).
TORQUE_PER_INERTIA = 10.0


@dataclass(frozen=True)
class Limits:
    """When an episode terminates (thesis §4.3.1: positions and velocities off the reference).

    Attributes
    ----------
    position : float
        Largest load position error |p - p_d|, m.
    velocity : float
        Largest load velocity error |v - v_d|, m/s.
    cos_angle : float
        Smallest cos theta, cos beta, cos phi (the Euler and pendulum singularities, 3.18a).
    cable_thrust : float
        Smallest q . R e3 where a law is used (3.18b).
    """

    position: float = 1.0
    velocity: float = 2.0
    cos_angle: float = 0.2
    cable_thrust: float = 0.1


def _trajectory(trajectory: str | Figure8) -> Figure8:
    if isinstance(trajectory, Figure8):
        if trajectory.ramp != 0.0:
            raise ValueError("a figure-8 for the environment must have no ramp")
        return trajectory
    if trajectory == "figure8":
        return thesis_tracking()
    if trajectory == "hover":
        ref = thesis_tracking()
        return figure8(ref.center, (0.0, 0.0, 0.0), ref.period)
    raise ValueError(f"trajectory must be one of {', '.join(TRAJECTORIES)} or a Figure8, "
                     f"got {trajectory!r}")


def _choice(name: str, value: str, options: tuple[str, ...]) -> str:
    if value not in options:
        raise ValueError(f"{name} must be one of {', '.join(options)}, got {value!r}")
    return value


class SlungLoadVectorEnv(VectorEnv):
    """N slung-load environments of the thesis' learning problem (4.29), in one array program.

    Parameters
    ----------
    num_envs : int
        N.
    uncertainty : dict or Uncertainty, optional
        Nominal / true factors, fixed or drawn per episode
        (:func:`~offboard.learning.uncertainty.parse_uncertainty`); default the exact model.
    reward : {"linearization", "tracking"}
        The loss (4.28) of the true vehicle, or the output error of (4.32).
    action : {"structured", "unstructured", "inputs"}
        The correction (beta_theta, alpha_theta) of (4.26), 20 numbers; a 4-number correction
        of vbar; or the inputs u = [ubar, tau] themselves with no nominal law (4.32).
    extension : {"true", "nominal"}
        The thrust of the plant's dynamic extension from xi_1 with the true parameters (the
        thesis' extended plant, 4.27), or with the nominal ones, as the controller flies it
        (then the plant's relative degree need not be the model's: the tracking reward only).
    derivatives : {"nominal", "true"}
        The output derivatives of z-tilde in v_r (4.23c): the nominal model's Lie derivatives
        (what the controller computes), or the true vehicle's (as if measured).
    loss : {"exact", "estimated"}
        The loss (4.28) with b_p, A_p of the true vehicle (the thesis' exact analysis), or
        |v_r - y^(r)_hat|^2 with y^(r) estimated from the output alone
        (:mod:`offboard.learning.output_derivatives`; defined with either extension).
    loss_window : int
        Control periods of the estimate's window (``loss="estimated"``); the loss is undefined
        (NaN, reward 0) until an episode has run that long.
    disturbance : sequence of 3 floats, or a pair (low, high) of them, optional
        The constant force d_q on the vehicle (N, NED), fixed or drawn per episode; default
        none. The exact loss does not see it (b_p, A_p are the undisturbed vehicle's).
    trajectory : {"figure8", "hover"} or Figure8
        The reference: the thesis' figure-8 (3.19), or holding its centre.
    vehicle : airframe.Body or airframe.Airframe, optional
        The true vehicle; default thesis Table 3.1.
    seed : int, optional
        Seed of the first :meth:`reset` when it is given none.
    max_steps : int
        Steps per episode before truncation (the thesis' 800).
    control_rate_hz : float
        Steps per second (the control rate of ``sls fly``).
    physics_rate_hz : float
        RK4 rate of the plant, >= 1000 (rounded up to a whole number of substeps per step).
    init_noise : float
        Scale of the random initial deviation from the reference (0: on it).
    output_scale : sequence of float, length 4
        The correction of y^(r) per unit of a_beta (m/s^6 on p, rad/s^2 on psi).
    ell_scale : float
        The loss at which the linearization reward is 1/2 (``reward_shape="inverse"``).
    error_scale : float
        The output error (m, rad) at which the tracking reward is 1/2.
    reward_shape : {"inverse", "log"}
        The reward of a step's cost c (ell / ``ell_scale``, or the squared output error over
        ``error_scale``^2): 1 / (1 + c), or 1 - log10(1 + c) / 5 clipped to [0, 1] (0 from
        c = 1e5 on), which still tells a cost of 1e3 from one of 1e2.
    gains : DEAGains, optional
        Gains of v_r (4.23c); default those of the DEA controller.
    limits : Limits, optional
        Termination bounds.
    autoreset : bool
        Reset finished environments on the next step (Gymnasium's next-step mode); False for
        one environment driven by :class:`SlungLoadEnv`.

    Raises
    ------
    ValueError
        For an unknown option, a bad uncertainty, or rates and counts out of range.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 1, *, uncertainty: Spec | Uncertainty | None = None,
                 reward: str = "linearization", action: str = "structured",
                 extension: str = "true", derivatives: str = "nominal",
                 loss: str = "exact", loss_window: int = 16,
                 disturbance: Any = None, trajectory: str | Figure8 = "figure8",
                 vehicle: Body | Airframe | None = None, seed: int | None = None,
                 max_steps: int = 800, control_rate_hz: float = 250.0,
                 physics_rate_hz: float = 1000.0, init_noise: float = 1.0,
                 output_scale: tuple[float, ...] = tuple(OUTPUT_SCALE),
                 ell_scale: float = ELL_SCALE, error_scale: float = 0.1,
                 reward_shape: str = "inverse",
                 gains: DEAGains | None = None, limits: Limits | None = None,
                 autoreset: bool = True) -> None:
        if not (isinstance(num_envs, int) and num_envs >= 1):
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        self.reward_kind = _choice("reward", reward, REWARDS)
        self.reward_shape = _choice("reward_shape", reward_shape, REWARD_SHAPES)
        self.action_kind = _choice("action", action, ACTIONS)
        self.extension = _choice("extension", extension, EXTENSIONS)
        self.derivatives = _choice("derivatives", derivatives, DERIVATIVES)
        self.loss_kind = _choice("loss", loss, LOSSES)
        if self.action_kind == "inputs" and (self.reward_kind == "linearization"
                                             or self.loss_kind == "estimated"):
            raise ValueError("the linearization loss needs a law: action='inputs' goes with "
                             "reward='tracking' and loss='exact' (thesis 4.32)")
        if (self.extension == "nominal" and self.reward_kind == "linearization"
                and self.loss_kind == "exact"):
            raise ValueError("with extension='nominal' the plant's y^(r) = b + A vbar does not "
                             "hold (an m_q or L error puts tau in p^(5)): loss='estimated' or "
                             "reward='tracking' only")
        if not (isinstance(max_steps, int) and max_steps >= 1):
            raise ValueError(f"max_steps must be a positive integer, got {max_steps!r}")
        if not (math.isfinite(control_rate_hz) and control_rate_hz > 0):
            raise ValueError(f"control_rate_hz must be > 0, got {control_rate_hz}")
        if not physics_rate_hz >= 1000.0:
            raise ValueError(f"physics_rate_hz must be >= 1000, got {physics_rate_hz}")
        if not (math.isfinite(init_noise) and init_noise >= 0):
            raise ValueError(f"init_noise must be >= 0, got {init_noise}")
        for name, v in (("ell_scale", ell_scale), ("error_scale", error_scale)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be > 0, got {v}")
        self.output_scale = np.asarray(output_scale, dtype=float)
        if not (self.output_scale.shape == (4,) and np.all(self.output_scale > 0)
                and np.all(np.isfinite(self.output_scale))):
            raise ValueError(f"output_scale must be 4 numbers > 0, got {output_scale!r}")
        self.num_envs = num_envs
        self.uncertainty = parse_uncertainty(uncertainty)
        self.disturbance: Disturbance = parse_disturbance(disturbance)
        self.trajectory = _trajectory(trajectory)
        self.true_params = parameter_vector(vehicle)
        self.max_steps = max_steps
        self.period = 1.0 / control_rate_hz
        self.substeps = max(1, math.ceil(physics_rate_hz * self.period - 1e-9))
        self.init_noise = float(init_noise)
        self.ell_scale, self.error_scale = float(ell_scale), float(error_scale)
        self.limits = limits or Limits()
        self.autoreset = autoreset
        self._seed = seed
        self._fn = compiled_problem()
        self._law = self._fn.nominal_measured if derivatives == "true" else self._fn.nominal
        law_based = self.action_kind != "inputs"
        self._substep = (self._fn.substep_direct if not law_based else
                         self._fn.substep_flown if self.extension == "nominal" else
                         self._fn.substep_extended)
        self._act = (self._fn.act_structured if self.action_kind == "structured" else
                     self._fn.act_unstructured)
        self._with_loss = (law_based and self.extension == "true"
                           and self.loss_kind == "exact")  # b_p, A_p each step
        self._has_loss = law_based and (self.extension == "true" or self.loss_kind == "estimated")
        #: The estimate of y^(r) from the output (``loss="estimated"``), else None.
        self.output_derivatives = (
            OutputDerivatives(num_envs, loss_window, self.substeps, self.period / self.substeps)
            if self.loss_kind == "estimated" else None)
        self._ell_valid = np.ones(num_envs, bool)
        n_act = {"structured": 20, "unstructured": 4, "inputs": 4}[self.action_kind]
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (n_act,), np.float32)
        self.single_observation_space = gym.spaces.Box(-OBS_BOUND, OBS_BOUND, (24,), np.float32)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self._inv_scale = 1.0 / (OBS_SCALE_LAW if law_based else OBS_SCALE_INPUTS)
        # the input row of every compiled function (problem.INPUTS), one per environment
        N = num_envs
        self._in = np.zeros((N, N_INPUTS))
        tr = self.trajectory
        self._in[:, INPUTS["trajectory"]] = [*tr.center, *tr.amplitude, 2 * math.pi / tr.period,
                                             tr.yaw, tr.yaw_rate]
        g = gains or spec_gains()
        self._in[:, INPUTS["gains"]] = np.concatenate([d.K for d in (*g.position, g.yaw)])
        self._in[:, INPUTS["h"]] = self.period / self.substeps
        self._in[:, INPUTS["true"]] = self.true_params
        self._in[:, INPUTS["action_scale"]] = self.output_scale
        self._kin = np.empty((N, self._fn.kinematics.n_out))
        self._nom = np.empty((N, self._law.n_out))
        self._dec = np.empty((N, self._fn.decoupling.n_out))
        self._sub = np.empty((N, self._substep.n_out))
        self._vbar = np.empty((N, self._act.n_out))
        self._raw_obs = np.empty((N, 24))
        self._steps = np.zeros(N, dtype=np.int64)
        self._done = np.zeros(N, dtype=bool)  # finished at the last step (reset at this one)
        self._tension = np.full(N, np.inf)
        self._ell = np.zeros(N)
        self._started = False

    # ------------------------------------------------------------------ state
    @property
    def nominal_params(self) -> np.ndarray:
        """The controller's model of each environment, (N, 7) (m_q, m_p, L, J1, J2, J3, g)."""
        return self._in[:, INPUTS["nominal"]].copy()

    @property
    def plant_states(self) -> np.ndarray:
        """The plant states (N, 23) (:mod:`offboard.learning.plant` layout)."""
        return self._in[:, INPUTS["state"]].copy()

    @property
    def thesis_states(self) -> np.ndarray:
        """The extended states xbar (N, 20): thesis state (2.17) and xi_1..xi_4."""
        return self._kin[:, self._fn.kinematics.outputs["x"]].copy()

    @property
    def input_rows(self) -> np.ndarray:
        """A copy of the input rows of the compiled functions, (N, N_INPUTS)
        (:data:`~offboard.learning.problem.INPUTS`)."""
        return self._in.copy()

    @property
    def times(self) -> np.ndarray:
        """Each environment's time on the trajectory (N,), s."""
        return self._in[:, INPUTS["t"].start].copy()

    def set_states(self, x: np.ndarray, t: np.ndarray | float,
                   mask: np.ndarray | None = None) -> np.ndarray:
        """Put environments at given extended states and times (their error integrals zeroed).

        Parameters
        ----------
        x : ndarray, shape (M, 20)
            Thesis states (2.17) with xi_1..xi_4, one per environment of ``mask``.
        t : ndarray, shape (M,), or float
            Times on the trajectory, s.
        mask : ndarray of bool, shape (N,), optional
            Which environments; default all.

        Returns
        -------
        ndarray, shape (N, 24)
            The observations.

        Raises
        ------
        RuntimeError
            Before the first :meth:`reset`.
        """
        if not self._started:
            raise RuntimeError("call reset() before set_states() (it draws the nominal models)")
        mask = np.ones(self.num_envs, bool) if mask is None else np.asarray(mask, bool)
        self._place(mask, plant.plant_state(np.asarray(x, dtype=float).reshape(-1, 20)), t)
        self._in[:, INPUTS["dt"]] = 0.0  # no error integral moves
        self._observe()
        return self._observation()

    # ------------------------------------------------------------------ gymnasium
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start new episodes.

        Parameters
        ----------
        seed : int, optional
            Seeds the generator of the initial conditions and the uncertainty draws (the
            constructor's seed on the first reset when None).
        options : dict, optional
            ``{"reset_mask": ndarray of bool (N,)}`` resets only those environments.

        Returns
        -------
        obs : ndarray, shape (N, 24), float32
            The observations.
        info : dict
            ``position_error`` and (see :meth:`step`) ``ell`` (N,), with their ``_``-masks.
        """
        if seed is None and not self._started:
            seed = self._seed
        super().reset(seed=seed)
        self._started = True
        mask = np.ones(self.num_envs, bool)
        if options and "reset_mask" in options:
            mask = np.asarray(options["reset_mask"], bool).reshape(self.num_envs)
        self._reset_rows(mask)
        self._in[:, INPUTS["dt"]] = 0.0
        self._observe()
        self._ell[mask] = 0.0
        return self._observation(), self._info()

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                  np.ndarray, dict[str, Any]]:
        """Advance every environment by one control period.

        Parameters
        ----------
        actions : ndarray, shape (N, 20) or (N, 4)
            In action units (see ``docs/learning.md``); an environment that finished at the
            last step ignores its action and starts a new episode.

        Returns
        -------
        obs : ndarray, shape (N, 24), float32
            The observations after the step.
        rewards : ndarray, shape (N,)
            In (0, 1]; 0 for an environment that started a new episode, or whose estimated
            loss is not yet defined.
        terminated, truncated : ndarray of bool, shape (N,)
            The episode left the bounds; it reached ``max_steps``.
        info : dict
            ``position_error`` (|p - p_d| after the step, m) and, where the loss is defined (a
            law-based action with the true extension, or ``loss="estimated"``), ``ell`` (the
            loss (4.28) of the action at the state it was applied in, or its estimate from the
            output; ``_ell`` False where the estimate's window is not yet filled), (N,), with
            their ``_``-masks.
        """
        if not self._started:
            raise RuntimeError("call reset() before step()")
        a = np.asarray(actions, dtype=float).reshape(self.num_envs, -1)
        if a.shape[1] != self.single_action_space.shape[0]:
            raise ValueError(f"actions must have shape ({self.num_envs}, "
                             f"{self.single_action_space.shape[0]}), got {np.shape(actions)}")
        self._apply(a)
        self._integrate()
        if self.output_derivatives is not None:
            self._ell, self._ell_valid = self.output_derivatives.loss()
        self._in[:, INPUTS["t"]] += self.period
        self._in[:, INPUTS["dt"]] = self.period
        self._steps += 1
        restarted = self._done.copy() if self.autoreset else np.zeros(self.num_envs, bool)
        if restarted.any():
            self._reset_rows(restarted)
            self._in[restarted, INPUTS["dt"]] = 0.0
        self._observe()
        rewards = self._reward()
        terminated = self._terminated()
        truncated = (self._steps >= self.max_steps) & ~terminated
        rewards[restarted] = 0.0
        terminated[restarted] = False
        truncated[restarted] = False
        self._ell[restarted] = 0.0
        self._ell_valid[restarted] = self.output_derivatives is None
        self._done = terminated | truncated
        return self._observation(), rewards, terminated, truncated, self._info()

    def ideal_action(self) -> np.ndarray:
        """Return the exact correction for the current states, in action units.

        (beta_p - beta_n, alpha_p - alpha_n) (4.24, 4.25) for ``action="structured"``, and
        vbar_p - vbar_n at the current v_r for ``"unstructured"``; with it the loss (4.28) is
        zero to rounding.

        Returns
        -------
        ndarray, shape (N, 20) or (N, 4)
            The action.

        Raises
        ------
        ValueError
            For ``action="inputs"`` (no law to correct) or ``extension="nominal"`` (no exact
            correction of that form).
        """
        if self.action_kind == "inputs" or self.extension == "nominal":
            raise ValueError("there is an exact correction of the nominal law only with "
                             "action='structured' or 'unstructured' and extension='true'")
        if not self._with_loss:  # not evaluated per step
            self._fn.decoupling(self._in, self._dec)
        b_p, A_p = self._decoupling()
        beta_n, alpha_n, v_r = self._nominal_law()
        d_beta, d_alpha = ideal_correction(b_p, A_p, beta_n, alpha_n)
        A_n = np.linalg.inv(alpha_n)  # corrections in output units (see OUTPUT_SCALE)
        a_beta = np.einsum("nij,nj->ni", A_n, d_beta) / self.output_scale
        a_alpha = np.einsum("nij,njk->nik", A_n, d_alpha)
        if self.action_kind == "unstructured":
            return a_beta + np.einsum("nij,nj->ni", a_alpha, v_r) / self.output_scale
        return np.concatenate([a_beta, a_alpha.reshape(self.num_envs, 16)], axis=1)

    # ------------------------------------------------------------------ internals
    def _place(self, mask: np.ndarray, s: np.ndarray, t: np.ndarray | float) -> None:
        """Start the environments of ``mask`` at plant states ``s`` and times ``t``."""
        self._in[mask, INPUTS["state"]] = s
        self._in[mask, INPUTS["t"].start] = t
        self._in[mask, INPUTS["integral"]] = 0.0
        self._in[mask, INPUTS["dt"]] = 0.0
        self._steps[mask] = 0
        self._done[mask] = False
        self._tension[mask] = np.inf
        if self.output_derivatives is not None:
            self.output_derivatives.restart(mask, np.asarray(s, dtype=float).reshape(-1, 23))
            self._ell_valid[mask] = False

    def _reset_rows(self, mask: np.ndarray) -> None:
        """Draw initial conditions and nominal vehicles for the environments of ``mask``."""
        n = int(mask.sum())
        if n == 0:
            return
        rng = self.np_random
        t0 = self.trajectory.period * rng.random(n)
        x = plant.reference_states(self.trajectory.sample(t0), self.true_params[6])
        x[:, :16] += self.init_noise * INIT_SPREAD * rng.uniform(-1.0, 1.0, (n, 16))
        self._in[mask, INPUTS["nominal"]] = self.uncertainty.draw(rng, n) * self.true_params
        self._in[mask, INPUTS["disturbance"]] = self.disturbance.draw(rng, n)
        self._place(mask, plant.plant_state(x), t0)

    def _nominal_law(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """beta_n (N, 4), alpha_n (N, 4, 4), v_r (N, 4) at the current states."""
        o = self._law.outputs
        return (self._nom[:, o["beta"]], self._nom[:, o["alpha"]].reshape(-1, 4, 4),
                self._nom[:, o["v_r"]])

    def _decoupling(self) -> tuple[np.ndarray, np.ndarray]:
        """b_p (N, 4), A_p (N, 4, 4) of the true vehicle at the current states."""
        o = self._fn.decoupling.outputs
        return self._dec[:, o["b"]], self._dec[:, o["A"]].reshape(-1, 4, 4)

    def _apply(self, a: np.ndarray) -> None:
        """Put the plant's input of the actions in place; keep the loss (4.28) of the law's."""
        if self.action_kind == "inputs":
            nominal = self._in[:, INPUTS["nominal"]]
            hover = (nominal[:, 0] + nominal[:, 1]) * nominal[:, 6]
            self._in[:, INPUTS["input"]] = np.column_stack(
                [hover * (1.0 + a[:, 0]), TORQUE_PER_INERTIA * nominal[:, 3:6] * a[:, 1:4]])
            return
        start = INPUTS["action"].start
        self._in[:, start:start + a.shape[1]] = a
        self._act(self._in, self._vbar)
        out = self._act.outputs
        self._in[:, INPUTS["input"]] = self._vbar[:, out["vbar"]]
        if self.output_derivatives is None:
            self._ell[:] = self._vbar[:, out["ell"].start]
        else:
            self.output_derivatives.applied(self._in[:, INPUTS["v_r"]])

    def _integrate(self) -> None:
        """The plant over one period: RK4 substeps with the input held; the lowest tension."""
        state, tension = INPUTS["state"], self._substep.outputs["tension"].start
        low = np.full(self.num_envs, np.inf)
        for _ in range(self.substeps):
            self._substep(self._in, self._sub)
            np.minimum(low, self._sub[:, tension], out=low)
            self._in[:, state] = self._sub[:, state]
            if self.output_derivatives is not None:
                self.output_derivatives.sample(self._sub)
        self._tension = low

    def _observe(self) -> None:
        """Evaluate the kinematics and the laws at the current states."""
        self._fn.kinematics(self._in, self._kin)
        if self.action_kind != "inputs":
            self._law(self._in, self._nom)
            o = self._law.outputs
            self._in[:, INPUTS["integral"]] = self._nom[:, o["integral"]]
            # v_r, beta_n, alpha_n side by side in both (what act_* reads)
            self._in[:, INPUTS["v_r"].start:INPUTS["alpha"].stop] = \
                self._nom[:, o["v_r"].start:o["alpha"].stop]
            if self._with_loss:
                self._fn.decoupling(self._in, self._dec)
                self._in[:, INPUTS["b"].start:INPUTS["A"].stop] = self._dec

    def _observation(self) -> np.ndarray:
        k = self._fn.kinematics.outputs
        raw = self._raw_obs
        if self.action_kind == "inputs":
            raw[:, :16] = self._kin[:, k["x"]][:, :16]
            raw[:, 16:19] = self._kin[:, k["e_p"]]
            raw[:, 19:20] = self._kin[:, k["e_psi"]]
            raw[:, 20:23] = self._kin[:, k["e_v"]]
            raw[:, 23:24] = self._kin[:, k["e_psi_dot"]]
        else:
            raw[:, :20] = self._kin[:, k["x"]]
            raw[:, 20:] = self._nom[:, self._law.outputs["v_r"]]
        np.multiply(raw, self._inv_scale, out=raw)
        np.clip(raw, -OBS_BOUND, OBS_BOUND, out=raw)
        if not np.isfinite(raw.sum()):
            np.nan_to_num(raw, copy=False, nan=0.0)
        return raw.astype(np.float32)

    def _position_error(self) -> np.ndarray:
        return self._kin[:, self._fn.kinematics.outputs["position_error"].start].copy()

    def _reward(self) -> np.ndarray:
        if self.reward_kind == "linearization":
            cost = self._ell / self.ell_scale
        else:
            k = self._fn.kinematics.outputs
            e_psi = self._kin[:, k["e_psi"].start]
            cost = (self._kin[:, k["position_error"].start] ** 2 + e_psi * e_psi
                    ) / self.error_scale ** 2
        if self.reward_shape == "log":
            r = np.clip(1.0 - np.log10(1.0 + cost) / LOG_REWARD_DECADES, 0.0, 1.0)
        else:
            r = 1.0 / (1.0 + cost)
        return np.where(np.isfinite(r), r, 0.0)

    def _terminated(self) -> np.ndarray:
        k, lim, kin = self._fn.kinematics.outputs, self.limits, self._kin
        m = k["margins"].start
        cos = np.minimum(np.minimum(np.abs(kin[:, m]), np.abs(kin[:, m + 1])),
                         np.abs(kin[:, m + 2]))
        ok = ((kin[:, k["position_error"].start] <= lim.position)  # False for NaN
              & (kin[:, k["velocity_error"].start] <= lim.velocity)
              & (cos >= lim.cos_angle) & (self._tension > 0.0))
        if self.action_kind != "inputs":
            ok &= (kin[:, m + 3] > lim.cable_thrust) & np.isfinite(
                self._nom[:, self._law.outputs["check"].start])
        return ~ok

    def _info(self) -> dict[str, Any]:
        every = np.ones(self.num_envs, bool)
        info = {"position_error": self._position_error(), "_position_error": every}
        if self._has_loss:
            info.update(ell=self._ell.copy(), _ell=self._ell_valid.copy())
        return info


class SlungLoadEnv(gym.Env):
    """One environment of the thesis' learning problem (Gymnasium's ``Env``).

    Parameters
    ----------
    **kwargs
        As for :class:`SlungLoadVectorEnv` (without ``num_envs``).
    """

    metadata = {"render_modes": []}

    def __init__(self, **kwargs: Any) -> None:
        self.vector = SlungLoadVectorEnv(1, autoreset=False, **kwargs)
        self.observation_space = self.vector.single_observation_space
        self.action_space = self.vector.single_action_space

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode.

        Parameters
        ----------
        seed : int, optional
            Seeds the initial conditions and the uncertainty draw.
        options : dict, optional
            Not used.

        Returns
        -------
        obs : ndarray, shape (24,), float32
            The observation.
        info : dict
            ``position_error`` and (see :meth:`SlungLoadVectorEnv.step`) ``ell`` where defined,
            floats.
        """
        super().reset(seed=seed)
        obs, info = self.vector.reset(seed=seed)
        return obs[0], _single(info)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Advance by one control period.

        Parameters
        ----------
        action : ndarray, shape (20,) or (4,)
            In action units.

        Returns
        -------
        obs : ndarray, shape (24,), float32
            The observation.
        reward : float
            In (0, 1].
        terminated, truncated : bool
            The episode left the bounds; it reached ``max_steps``.
        info : dict
            ``position_error`` and (see :meth:`SlungLoadVectorEnv.step`) ``ell`` where defined,
            floats.
        """
        obs, r, term, trunc, info = self.vector.step(np.asarray(action)[None])
        return obs[0], float(r[0]), bool(term[0]), bool(trunc[0]), _single(info)

    def ideal_action(self) -> np.ndarray:
        """Return the exact correction (see :meth:`SlungLoadVectorEnv.ideal_action`).

        Returns
        -------
        ndarray, shape (20,) or (4,)
            The action.
        """
        return self.vector.ideal_action()[0]


def _single(info: dict[str, Any]) -> dict[str, Any]:
    """The first environment's entries of a vector info, those its masks leave out dropped."""
    return {k: float(v[0]) for k, v in info.items()
            if not k.startswith("_") and info.get("_" + k, [True])[0]}


__all__ = ["ACTIONS", "DERIVATIVES", "ELL_SCALE", "EXTENSIONS", "INIT_SPREAD", "Limits",
           "OBS_BOUND", "OBS_SCALE_INPUTS", "OBS_SCALE_LAW", "OUTPUT_SCALE", "REWARDS",
           "SlungLoadEnv", "SlungLoadVectorEnv", "TRAJECTORIES"]
