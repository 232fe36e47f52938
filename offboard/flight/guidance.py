"""What a flight flies in OFFBOARD: the load's reference plan and the guidance that follows it.

A :class:`Plan` is the load reference from OFFBOARD entry: for ``figure8`` a smooth transfer
(:func:`offboard.control.trajectory.point_to_point`) from where the load hangs to the
trajectory's start, then the trajectory; ``hold``; or a ``setpoint`` step. A :class:`Guidance`
turns the plan and each state estimate into one command for its output stage
(:mod:`offboard.flight.outputs`):

- :class:`MotorGuidance`: a thesis-state controller (``dea``,
  :class:`offboard.control.tracking.DEAController`, or ``geometric``,
  :class:`offboard.control.geometric.GeometricController`) gives (ū, τ), the mixer turns that
  into motor commands W̃;
- :class:`CascadedGuidance`: the stock PX4 way, the vehicle's position target a cable length
  above the load's reference, with velocity and acceleration feed-forward, flown by the
  autopilot's own controller.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from airframe import Airframe
from mixer.mixer import mixer_for
from offboard.control import trajectory as tr
from offboard.control.interface import Controller
from offboard.flight.companion import (
    SETPOINT_ACC,
    SETPOINT_POS,
    SETPOINT_SIZE,
    SETPOINT_VEL,
    SETPOINT_YAW,
)
from offboard.flight.estimation import LOAD_POS, YAW, Estimate
from offboard.flight.outputs import OutputStage

TRANSIENT_S = 3.0  # s after the transfer (or step) excluded from the tracking figures
STEP_HOLD_S = 1.0  # setpoint: hold this long before the step
RAMP_S = 4.0  # figure-8 amplitude fade-in, s (half the thesis period)
# a trajectory's value (N_OUT, ORDER + 1): rows p1, p2, p3 (m), ψ (rad); column k the k-th
# derivative
_REF_POS, _REF_YAW = slice(0, 3), 3
_VALUE, _RATE, _ACCEL = 0, 1, 2


class Guidance(Protocol):
    """What the flight plan flies: a reference of ``duration`` s after OFFBOARD entry, each
    command sent by ``output``."""

    duration: float
    output: OutputStage

    def start(self, est: Estimate) -> None:
        """Fix the reference from the state when the pre-stream begins.

        Parameters
        ----------
        est : Estimate
            The state estimate then (the load's position and the heading are used).
        """

    def step(self, tau: float, est: Estimate) -> Any:
        """One control step: the command for ``output`` (nothing more, it goes out at once).

        Parameters
        ----------
        tau : float
            Reference time, s since OFFBOARD entry (0 while pre-streaming).
        est : Estimate
            The latest state estimate.

        Returns
        -------
        object
            The command, in the form ``output`` sends.
        """

    def record(self) -> dict:
        """What to log of the latest step, worked out after its command was sent.

        Returns
        -------
        dict
            ``err`` (m, load distance from its reference) and ``ref`` (4,) (p1, p2, p3 in m,
            ψ in rad) at least.
        """

    def prepare(self, tau: float) -> None:
        """Work for the next step that needs no measurement (the reference itself).

        Done while the autopilot computes the next sample.

        Parameters
        ----------
        tau : float
            Reference time of the step expected next, s since OFFBOARD entry.
        """


# --------------------------------------------------------------------------- reference plans
@dataclass(frozen=True)
class Plan:
    """What to fly once the load hangs at its start.

    Parameters
    ----------
    traj : Trajectory
        The load reference from OFFBOARD entry.
    metrics_from : float
        From when on (s after OFFBOARD entry) the tracking figures count.
    """

    traj: tr.Trajectory
    metrics_from: float


def transfer_time(p0: np.ndarray, p1: np.ndarray) -> float:
    """Duration of the smooth transfer between two load positions: 3 s plus 1.5 s/m.

    Parameters
    ----------
    p0, p1 : array-like (3,)
        Load positions, m.

    Returns
    -------
    float
        Seconds.
    """
    return 3.0 + 1.5 * float(np.linalg.norm(np.asarray(p1) - np.asarray(p0)))


def make_plan(kind: str, target: Sequence[float] | None, duration: float, p0: np.ndarray,
              yaw: float) -> Plan:
    """The reference for ``--trajectory kind``.

    Parameters
    ----------
    kind : str
        ``figure8``, ``hold`` or ``setpoint``.
    target : sequence of 3 floats or None
        The setpoint's load position, m, NED (``setpoint`` only).
    duration : float
        Seconds of the trajectory proper.
    p0 : array (3,)
        Load position where the plan starts, m, NED.
    yaw : float
        Heading, rad.

    Returns
    -------
    Plan
        The reference and from when its tracking figures count.
    """
    if kind == "figure8":
        c = np.asarray(tr.THESIS_CENTER, float)
        T = transfer_time(p0, c)
        traj = tr.chain([tr.point_to_point(p0, c, T, yaw, yaw),
                         tr.figure8(c, yaw=yaw, ramp=min(RAMP_S, duration), duration=duration)])
        return Plan(traj, T + TRANSIENT_S)
    if kind == "hold":
        return Plan(tr.hold(p0, yaw, duration), TRANSIENT_S)
    step = tr.setpoint(np.asarray(target, float), yaw, duration)
    traj = tr.chain([tr.hold(p0, yaw, STEP_HOLD_S), step], continuous=False)
    return Plan(traj, STEP_HOLD_S + TRANSIENT_S)


def start_point(kind: str, target: Sequence[float] | None) -> np.ndarray | None:
    """Where the load should hang after take-off.

    Parameters
    ----------
    kind, target
        As for :func:`make_plan`.

    Returns
    -------
    array (3,) or None
        Load position, m, NED; None: where it hangs.
    """
    if kind == "figure8":
        return np.asarray(tr.THESIS_CENTER, float)
    return None


class Reference:
    """A trajectory served from blocks of samples on the control grid: at a time that is not
    in the current block, ``block`` samples from it on, ``step`` s apart (the control period),
    are evaluated in one pass (:func:`offboard.control.trajectory.sample`). A loop whose sample
    times are known ahead, as a lockstep one's, then pays for one numpy evaluation per block instead
    of one Python evaluation per step; a time within 1 ns of a grid time gets that time's value.

    Parameters
    ----------
    traj : Trajectory
        The trajectory.
    step : float or None
        Control period, s; None: every time is evaluated on its own (and the latest one
        remembered).
    block : int
        Samples per block.
    """

    def __init__(self, traj: tr.Trajectory, step: float | None = None, block: int = 1000) -> None:
        self.traj = traj
        self.duration = traj.duration
        self.step = step
        self.block = block
        self._t0 = math.nan
        self._times: list[float] = []
        self._values = np.zeros((0, tr.N_OUT, tr.ORDER + 1))

    def __call__(self, t: float) -> np.ndarray:
        """The trajectory's value (N_OUT, ORDER + 1) at ``t`` s."""
        step = self.step
        if step is None:
            if t != self._t0:
                self._t0, self._values = t, self.traj(t)[None]
            return self._values[0]
        k = round((t - self._t0) / step) if t - self._t0 >= -0.5 * step else -1
        if not (0 <= k < len(self._times) and abs(self._times[k] - t) <= 1e-9):
            ts = t + step * np.arange(self.block)
            self._t0, self._times, self._values = t, ts.tolist(), tr.sample(self.traj, ts)
            k = 0
        return self._values[k]


def _distance(x: list[float], ref: list[float]) -> float:
    """Distance (m) of the load (x16's load position) from its reference position (ref's)."""
    return math.hypot(x[0] - ref[0], x[1] - ref[1], x[2] - ref[2])


# --------------------------------------------------------------------------- guidance
class MotorGuidance:
    """A thesis-state controller → mixer → motor commands W̃ (see :class:`Guidance`).

    Parameters
    ----------
    make : callable
        ``make(trajectory)``: the controller for a trajectory (:func:`controller_factory`).
    plan : callable
        ``plan(p0, yaw)``: the :class:`Plan` from the load position (3,) m and heading rad.
    airframe : Airframe
        The vehicle (its rotors for the mixer).
    output : OutputStage
        Where W̃ goes (:class:`offboard.flight.outputs.ActuatorOutput`).
    """

    command_key = "W"  # the command's key in the record (:meth:`record`)

    def __init__(self, make: Callable[[tr.Trajectory], Controller], plan: Callable[..., Plan],
                 airframe: Airframe, output: OutputStage) -> None:
        self._make, self._plan, self.airframe, self.output = make, plan, airframe, output
        self.mixer = mixer_for(airframe.rotors)
        self.plan: Plan | None = None
        self.duration = 0.0

    def start(self, est: Estimate) -> None:
        """See :meth:`Guidance.start`; also builds the controller for the plan.

        Parameters
        ----------
        est : Estimate
            The state estimate when the pre-stream begins.
        """
        self.plan = self._plan(np.array(est.values[LOAD_POS]), est.values[YAW])
        self.duration = float(self.plan.traj.duration)
        self.traj = Reference(self.plan.traj)
        self.ctrl = self._make(self.traj)
        self.traj.step = 1.0 / self.ctrl.rate_hz

    def prepare(self, tau: float) -> None:
        """Evaluate the reference ahead of its step (in the controller's own form when it can).

        Parameters
        ----------
        tau : float
            Reference time of the step expected next, s since OFFBOARD entry.
        """
        prepare = getattr(self.ctrl, "prepare", None)
        if prepare is not None:
            prepare(tau)
        else:
            self.traj(tau)

    def step(self, tau: float, est: Estimate) -> list[float]:
        """See :meth:`Guidance.step`; the controller is reset at ``tau <= 0``.

        Parameters
        ----------
        tau : float
            Reference time, s since OFFBOARD entry (0 while pre-streaming).
        est : Estimate
            The latest state estimate.

        Returns
        -------
        list of float, length 4
            Motor commands W̃ in [0, 1], PX4 quad-X order.
        """
        if tau <= 0.0:
            self.ctrl.reset(0.0, est.x)
        out = self.ctrl(tau, est.values)
        cmd, sat = self._command(out.u, tau, est)
        self._last = (tau, est, out, cmd, sat)
        return cmd

    def _command(self, u: np.ndarray, tau: float, est: Estimate) -> tuple[list[float], bool]:
        """The command for the law's (ū, τ) and whether it saturated: the mixer's W̃."""
        return self.mixer.commands(u)

    def record(self) -> dict:
        """See :meth:`Guidance.record`.

        Returns
        -------
        dict
            ``ref`` (4,) (m, rad), ``err`` (m), ``u`` (4,) (ū in N, τ in N·m), the command
            under :attr:`command_key` (here ``W`` (4,), the motor commands), ``sat`` (the
            command saturated), ``degraded``, ``status``; ``mass`` (kg) where the controller
            estimates the vehicle's mass.
        """
        tau, est, out, cmd, sat = self._last
        ref = self.traj(tau)[:, _VALUE].tolist()
        rec = {"ref": ref, "err": _distance(est.values, ref), "u": out.u, self.command_key: cmd,
               "sat": sat, "degraded": out.degraded or est.singular, "status": out.status}
        mass = getattr(self.ctrl, "mass", None)
        if mass is not None:
            rec["mass"] = mass.m_hat
        return rec


class CascadedGuidance:
    """The stock way: a vehicle position target a cable length above the load's reference,
    velocity and acceleration feed-forward from its derivatives, yaw; PX4 flies it.

    Parameters
    ----------
    plan : callable
        ``plan(p0, yaw)``: the :class:`Plan` from the load position (3,) m and heading rad.
    L : float
        Cable length, m.
    output : OutputStage
        Where the setpoint goes (:class:`offboard.flight.outputs.PositionTargetOutput`).
    """

    def __init__(self, plan: Callable[..., Plan], L: float, output: OutputStage) -> None:
        self._plan, self.L, self.output = plan, L, output
        self.plan: Plan | None = None
        self.duration = 0.0

    def start(self, est: Estimate) -> None:
        """See :meth:`Guidance.start`.

        Parameters
        ----------
        est : Estimate
            The state estimate when the pre-stream begins.
        """
        self.plan = self._plan(np.array(est.values[LOAD_POS]), est.values[YAW])
        self.duration = float(self.plan.traj.duration)

    def prepare(self, tau: float) -> None:
        """Nothing to prepare: the autopilot's controller does the work.

        Parameters
        ----------
        tau : float
            Reference time of the step expected next, s (unused).
        """

    def step(self, tau: float, est: Estimate) -> np.ndarray:
        """See :meth:`Guidance.step`.

        Parameters
        ----------
        tau : float
            Reference time, s since OFFBOARD entry (0 while pre-streaming).
        est : Estimate
            The latest state estimate.

        Returns
        -------
        ndarray, shape (10,)
            The vehicle setpoint: position a cable length above the load's reference (m, NED),
            velocity (m/s), acceleration (m/s^2), yaw (rad), at the
            :mod:`offboard.flight.companion` ``SETPOINT_*`` slots.
        """
        r = self.plan.traj(tau)
        sp = np.empty(SETPOINT_SIZE)
        sp[SETPOINT_POS] = r[_REF_POS, _VALUE] - [0.0, 0.0, self.L]
        sp[SETPOINT_VEL] = r[_REF_POS, _RATE]
        sp[SETPOINT_ACC] = r[_REF_POS, _ACCEL]
        sp[SETPOINT_YAW] = r[_REF_YAW, _VALUE]
        self._last = (r[:, _VALUE].tolist(), est, sp)
        return sp

    def record(self) -> dict:
        """See :meth:`Guidance.record`.

        Returns
        -------
        dict
            ``ref`` (4,) (m, rad), ``err`` (m), ``setpoint`` (10,), ``sat`` (always False),
            ``degraded``, ``status``.
        """
        ref, est, sp = self._last
        return {"ref": ref, "err": _distance(est.values, ref), "setpoint": sp, "sat": False,
                "degraded": bool(est.singular), "status": ""}


def controller_factory(name: str, airframe: Airframe, rate_hz: float,
                       policy: str | None = None,
                       estimate_mass: bool | None = None) -> Callable[[tr.Trajectory], Controller]:
    """A constructor of the ``dea``, ``dea-learned`` or ``geometric`` controller, built now.

    Parameters
    ----------
    name : str
        ``dea``, ``dea-learned`` (:class:`offboard.learning.LearnedController`) or
        ``geometric``.
    airframe : Airframe
        The vehicle.
    rate_hz : float
        Control rate, Hz.
    policy : str, optional
        ``dea-learned``: the policy file (default the shipped policy).
    estimate_mass : bool, optional
        ``dea`` and ``dea-learned``: the extension's thrust map on an online mass estimate
        (``estimate_mass`` of :class:`~offboard.control.tracking.DEAController`); default the
        controller's (off for ``dea``, on for ``dea-learned``).

    Returns
    -------
    callable
        ``make(trajectory)``: the controller, tracking that trajectory.

    Raises
    ------
    ValueError
        When the controller's module cannot be loaded.
    """
    module, cls_name = {"dea": ("offboard.control.tracking", "DEAController"),
                        "dea-learned": ("offboard.learning.controller", "LearnedController"),
                        "geometric": ("offboard.control.geometric", "GeometricController")}[name]
    try:
        cls = getattr(importlib.import_module(module), cls_name)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"controller {name!r} is not available ({exc})") from None
    # Built now, before the flight: the first construction may derive and compile the law
    # (tens of seconds on a new machine), which must not stall the lockstep loop mid-flight.
    extra = {"policy": policy} if name == "dea-learned" else {}
    if estimate_mass is not None and name in ("dea", "dea-learned"):
        extra["estimate_mass"] = estimate_mass
    ctrl = cls(airframe.body, tr.hold((0.0, 0.0, 0.0)), rate_hz=rate_hz, **extra)

    def make(traj: tr.Trajectory) -> Controller:
        ctrl.trajectory = traj
        return ctrl

    return make
