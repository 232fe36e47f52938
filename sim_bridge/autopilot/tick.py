"""The control period: state machine, then the cascaded controller (or the offboard motor
command) with the injected motor failures, then the plant's physics with the wind and gust
disturbance.

Uses ``ModeMachine._state_machine`` and ``ModeMachine._setpoint`` (as the other jobs extend
them) and ``Failures.failed_motors``.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from mavwire.px4 import OFFBOARD
from mixer.mixer import inverse as mix_inverse
from sim_bridge.autopilot.state import AutopilotState
from sim_bridge.px4_control import VehicleState

#: a disturbance this many times the vehicle's weight is named as the likely cause
_HEAVY_DISTURBANCE = 10.0


class SimulationDivergedError(RuntimeError):
    """The plant's state stopped being finite; the message is one line naming the likely
    cause."""


class PhysicsTick(AutopilotState):
    """One control period of the simulated vehicle (a mixin of ``Autopilot``)."""

    def _measure(self) -> VehicleState:
        """The controller's measurement: the plant's state, with accelerations differenced over
        the last tick."""
        s = self.plant.state
        s0, s1 = self._kinematics
        dt = self.tick_s
        return VehicleState(position=s.vehicle_position, velocity=s.vehicle_velocity,
                            acceleration=(np.array(s1[3:6]) - s0[3:6]) / dt, quat=s.quaternion,
                            rates=s.body_rates,
                            angular_accel=(np.array(s1[10:13]) - s0[10:13]) / dt)

    def _disturbance(self) -> np.ndarray | tuple[float, float, float]:
        """The force on the vehicle this tick, N, NED: steady wind plus a first-order
        Gauss-Markov gust."""
        o = self.opts
        if o.gust > 0.0:
            a = math.exp(-self.tick_s / o.gust_time)
            noise = self._rng.standard_normal(3)
            self._gust = a * self._gust + o.gust * math.sqrt(1 - a * a) * noise
            return np.asarray(o.wind, float) + self._gust
        return o.wind

    def tick(self, on_substep: Callable[[], None] | None = None) -> None:
        """Advance one control period: state machine, controller or offboard motors, physics.

        Parameters
        ----------
        on_substep : callable or None
            Called at each physics substep within the tick (telemetry faster than the tick, see
            :meth:`SlungLoadPlant.step`).
        """
        dt = self.tick_s
        self._state_machine()
        if not self.armed:
            self._motors = np.zeros(4)
        elif self.mode == OFFBOARD and self._offboard_motors is not None:
            self._motors = self.failed_motors(self._offboard_motors)
        else:
            sp = self._setpoint()
            if sp is None:
                self.ctrl.reset()
                self._motors = np.zeros(4)
            else:
                thr, torque = self.ctrl.update(dt, self._measure(), sp)
                self._motors = self.failed_motors(
                    mix_inverse(self.ctrl.wrench(thr, torque), self.airframe.rotors).W)
        plant = self.plant
        s0 = plant.raw_state()
        plant.step(dt, motors=self._motors, d_q=self._disturbance(), on_substep=on_substep)
        s1 = plant.raw_state()
        if not math.isfinite(sum(s1)):  # NaN or an infinity anywhere (or a state past 1e308)
            raise SimulationDivergedError(self._divergence())
        self._kinematics = (s0, s1)
        if self.armed:
            self._armed_time += dt

    def _divergence(self) -> str:
        """Why the plant's state is not finite, as far as can be told: one line."""
        o = self.opts
        body = self.airframe.body
        weight = (body.m_q + body.m_p) * body.g
        wind = math.sqrt(sum(float(f) ** 2 for f in o.wind))
        where = f"the simulation diverged at t = {self.t:.3f} s (the plant's state is not finite)"
        if not math.isfinite(wind) or wind + 3.0 * o.gust > _HEAVY_DISTURBANCE * weight:
            return (f"{where}: the wind force ({wind:.3g} N steady, gusts {o.gust:.3g} N) is "
                    f"far beyond the vehicle's weight of {weight:.3g} N (--wind, --gust)")
        motors = ", ".join(f"{float(w):.3g}" for w in self._motors)
        return f"{where}; wind {wind:.3g} N, gusts {o.gust:.3g} N, motor commands {motors}"
