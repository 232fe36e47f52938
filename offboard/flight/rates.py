"""The rate-level output stage: a thesis-state law's (ū, τ) flown as PX4 body rates and
collective thrust (SET_ATTITUDE_TARGET), the lowest level a current PX4 takes over MAVLink.

The law asks for a thrust ū (N) and a torque τ (N·m). PX4 takes a normalized collective thrust
t and a body-rate setpoint ω_sp, and its own rate controller (``mc_rate_control``) turns
ω_sp − ω into a normalized torque, which its control allocation and thrust model turn into
motor commands. This stage inverts that chain, as far as it is known from the autopilot's
parameters (:data:`~offboard.flight.px4model.RATE_PARAMS`, read at connection; the models are
:mod:`offboard.flight.px4model`'s):

**Thrust.** PX4's normalized collective thrust t is each rotor's relative command before the
thrust model; PX4 maps it to the motor command x by ``t = f x² + (1 − f) x``, f =
``THR_MDL_FAC``. The rotor gives K_u x² (the airframe's calibrated model, K_u W̃²), so
ū = n K_u x², x = √(ū / (n K_u)) and t = f x² + (1 − f) x
(:class:`~offboard.flight.px4model.ThrustModel`). PX4's
default f = 0 makes t = x (at hover of this airframe 0.735, PX4's measured hover thrust;
MPC_THR_HOVER is not used in this mode). An autopilot without THR_MDL_FAC (the emulated one)
takes thrust linear in newtons: f = 1, t = ū / (n K_u).

**Torque to body rate.** PX4's rate loop gives the normalized torque
τ_n = P ∘ (ω_sp − ω) + I_int − D ∘ ω̇ + FF ∘ ω_sp (gains ``MC_*RATE_P/I/D/FF`` times
``MC_*RATE_K``; I_int its integrator), and the allocation turns τ_n into the physical torque
G τ_n, G (3, 3) N·m (:class:`~offboard.flight.px4model.RateLoop`: PX4's pseudo-inverse of its
``CA_ROTORn_*`` geometry, normalized as PX4 normalizes it, applied to this airframe's rotors at
the commanded thrust).
Asking that this torque be the law's τ gives

    ω_sp = (G⁻¹ τ + D ∘ ω̇_d − I_int + P ∘ ω) / (P + FF),   ω̇_d = J⁻¹ (τ − ω × J ω),

with ω̇_d the law's own prediction of the angular acceleration. Without D, FF, integrator and
coupling this is ω_sp = ω + T_r J⁻¹ τ with T_r = J / (P G) the time constant of PX4's rate loop
on this vehicle: **the angular velocity the law's torque produces one rate-loop time constant
ahead** (for this airframe on PX4's stock gains 48 ms roll, 34 ms pitch, 0.48 s yaw). The rate
loop, driven by that error, then delivers the law's torque at once; the law sees the vehicle it
was designed for. Predicting only one control period ahead, ω + J⁻¹(τ − ω×Jω)·dt, would ask PX4
for dt / T_r of the torque (8 % at 250 Hz), since PX4's P gain, not the law, sets the torque a
rate error makes. The client runs a copy of PX4's integrator (same gains, limit and
error-dependent factor) on the rate errors it commands, so that the integrator, which would
otherwise integrate the deliberate error into a torque of its own, is cancelled.

**What it loses against torque-level control.** PX4's rate controller sits between the law and
the motors: (a) the torque is right only as far as the model of PX4's loop is (gains, allocation,
thrust model, the vehicle's rotor constants and inertia; an error there is a torque error the
law's integral action must absorb); (b) PX4 acts on its own, newer, filtered ω, while ω_sp is
built on the client's older sample (a lag of up to one telemetry period, 8 ms against PX4's
125 Hz ODOMETRY), and its D term on a filtered ω̇; (c) PX4's integrator starts from wherever its
own flight left it; (d) saturation and desaturation are PX4's (airmode, yaw given up first), not
the mixer's of :mod:`mixer`; (e) PX4 1.17 and later low-pass the yaw torque
(``MC_YAW_TQ_CUTOFF``, 2 Hz), a lag of 80 ms the model does not invert (``sls fly --px4`` sets
it to 0). The torque-level path a current PX4 offers exists only over uXRCE-DDS
(docs/px4-sitl.md, "Output stages and PX4 versions").
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from airframe import Airframe
from mavwire.px4 import AUTOPILOT_COMPID
from offboard.flight.companion import FlightError
from offboard.flight.estimation import Estimate
from offboard.flight.guidance import MotorGuidance
from offboard.flight.link import mavlink
from offboard.flight.px4model import I_FACTOR_RATE, RateLoop

if TYPE_CHECKING:
    from offboard.flight.companion import Companion

MAX_RATE = 20.0  # rad/s: a body-rate setpoint beyond this is refused (PX4 flies ≤ 3.8 rad/s)
_ROUNDING = 1e-6
_IGNORE_ATTITUDE = mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
_IDENTITY_Q = (1.0, 0.0, 0.0, 0.0)  # ignored (type_mask), but a valid quaternion


class RateStage:
    """(ū, τ) → (t, ω_sp) by the model of the autopilot's loop, with the copy of its integrator
    (module docstring).

    Parameters
    ----------
    airframe : Airframe
        The vehicle (its inertia J).
    loop : RateLoop
        The autopilot's rate loop.
    """

    def __init__(self, airframe: Airframe, loop: RateLoop) -> None:
        self.J = np.array(airframe.body.J, float)
        self.loop = loop
        self.integral = np.zeros(3)
        self._last_t = math.nan

    def reset(self) -> None:
        """Forget the integrator copy (the autopilot's own loop is in charge)."""
        self.integral = np.zeros(3)
        self._last_t = math.nan

    def command(self, u: Sequence[float], omega: Sequence[float], t: float,
                integrate: bool) -> tuple[list[float], bool]:
        """The command for the law's input.

        Parameters
        ----------
        u : sequence of 4 floats
            [ū (N), τ1, τ2, τ3 (N·m)].
        omega : sequence of 3 floats
            The measured body rates, rad/s.
        t : float
            Autopilot time of the step, s (the integrator copy's clock).
        integrate : bool
            Whether the autopilot flies this command (OFFBOARD): then the integrator copy
            runs; otherwise it is reset.

        Returns
        -------
        command : list of 4 floats
            [t (normalized collective thrust, clipped to [0, 1]), ω_sp (3, rad/s)].
        saturated : bool
            The thrust was clipped.
        """
        loop = self.loop
        thrust_n = loop.thrust.normalized(float(u[0]))
        x = loop.thrust.command(float(u[0]))
        tau = np.asarray(u[1:4], float)
        w = np.asarray(omega, float)
        J = self.J
        wdot = (tau - np.cross(w, J * w)) / J  # the law's angular acceleration
        want = np.linalg.solve(loop.torque_gain(max(x, 0.05)), tau)  # normalized torque
        w_sp = (want + loop.d * wdot - self.integral + loop.p * w) / (loop.p + loop.ff)
        if integrate:
            dt = t - self._last_t if math.isfinite(self._last_t) else 0.0
            err = w_sp - w
            factor = np.clip(1.0 - (err / I_FACTOR_RATE) ** 2, 0.0, None)
            self.integral = np.clip(self.integral + factor * loop.i * err * max(dt, 0.0),
                                    -loop.int_lim, loop.int_lim)
            self._last_t = t
        else:
            self.reset()
        sat = not 0.0 <= thrust_n <= 1.0
        return [min(max(thrust_n, 0.0), 1.0), *w_sp.tolist()], sat


class RateOutput:
    """Collective thrust and body rates → SET_ATTITUDE_TARGET (attitude ignored), what a PX4
    ≥ 1.14 flies in OFFBOARD; the emulated autopilot flies it the same way.

    Non-finite commands, a thrust outside [0, 1] beyond rounding and body rates beyond
    :data:`MAX_RATE` are refused (:class:`FlightError`).

    Parameters
    ----------
    client : Companion
        The link, clock and target system the commands go out with.
    tick : bool
        Follow each command with the client's keep-alive, for a lockstep emulator, whose clock
        only its tick messages move (SET_ATTITUDE_TARGET is none); never against a PX4.
    """

    name = "SET_ATTITUDE_TARGET"

    def __init__(self, client: Companion, tick: bool = False) -> None:
        self.client = client
        self.tick = tick

    def send(self, command: Sequence[float] | np.ndarray) -> None:
        """Send one command.

        Parameters
        ----------
        command : sequence of 4 floats
            [t, p, q, r]: normalized collective thrust in [0, 1]; FRD body rates, rad/s.

        Raises
        ------
        FlightError
            When the command is not finite or out of range.
        """
        try:
            thrust, *rates = (float(v) for v in command)
            ok = (len(rates) == 3 and math.isfinite(thrust + sum(rates))
                  and -_ROUNDING <= thrust <= 1 + _ROUNDING
                  and max(map(abs, rates)) <= MAX_RATE)
        except (TypeError, ValueError):  # not 4 numbers
            ok = False
        if not ok:
            raise FlightError(f"refusing to send the rate command {list(command)}")
        c = self.client
        c.link.send(mavlink.MAVLink_set_attitude_target_message(
            int(c.time_usec() // 1000) & 0xFFFFFFFF, c.target_system, AUTOPILOT_COMPID,
            _IGNORE_ATTITUDE, _IDENTITY_Q, *rates, min(max(thrust, 0.0), 1.0)))
        if self.tick:
            c.keepalive()


class RateGuidance(MotorGuidance):
    """A thesis-state controller → (ū, τ) → :class:`RateStage` → :class:`RateOutput`.

    Parameters
    ----------
    make, plan, airframe
        As for :class:`offboard.flight.guidance.MotorGuidance`.
    output : RateOutput
        Where (t, ω_sp) goes.

    Notes
    -----
    :meth:`configure` must give it the autopilot's rate loop before the first step.
    :meth:`~offboard.flight.guidance.MotorGuidance.record` logs the command as ``rate_sp``
    (4,) (t normalized, ω_sp in rad/s); ``sat``: the thrust was clipped.
    """

    command_key = "rate_sp"

    def __init__(self, make, plan, airframe: Airframe, output: RateOutput) -> None:
        super().__init__(make, plan, airframe, output)
        self.stage: RateStage | None = None

    def configure(self, loop: RateLoop) -> None:
        """Take the model of the autopilot's rate loop.

        Parameters
        ----------
        loop : RateLoop
            From :meth:`RateLoop.from_params`.
        """
        self.stage = RateStage(self.airframe, loop)

    def step(self, tau: float, est: Estimate) -> list[float]:
        """See :meth:`offboard.flight.guidance.Guidance.step`; the command is [t, ω_sp].

        The controller is reset at ``tau <= 0``; the integrator copy runs only at ``tau > 0``.

        Parameters
        ----------
        tau : float
            Reference time, s since OFFBOARD entry (0 while pre-streaming).
        est : Estimate
            The latest state estimate.

        Returns
        -------
        list of float, length 4
            [t, p, q, r]: normalized collective thrust in [0, 1], then the FRD body-rate
            setpoint ω_sp, rad/s.

        Raises
        ------
        FlightError
            When :meth:`configure` has not given it the autopilot's rate loop.
        """
        if self.stage is None:
            raise FlightError("the rate stage has no model of the autopilot's rate loop")
        return super().step(tau, est)

    def _command(self, u: np.ndarray, tau: float, est: Estimate) -> tuple[list[float], bool]:
        """[t, ω_sp] for the law's (ū, τ) (:meth:`RateStage.command`) and whether the thrust
        was clipped."""
        return self.stage.command(u, est.values[13:16], tau, tau > 0.0)

