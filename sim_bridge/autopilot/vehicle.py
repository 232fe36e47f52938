"""The emulated autopilot of one simulated vehicle: its jobs combined, and where it starts."""

from __future__ import annotations

import math

import numpy as np

from airframe import Airframe
from mavwire.px4 import HOLD
from sim_bridge.autopilot.calibration import Calibration
from sim_bridge.autopilot.commands import CommandProtocol
from sim_bridge.autopilot.failures import Failures
from sim_bridge.autopilot.handlers import MessageHandlers
from sim_bridge.autopilot.modes import ModeMachine
from sim_bridge.autopilot.navigation import Navigation
from sim_bridge.autopilot.orbit import OrbitFlight
from sim_bridge.autopilot.state import StartOptions
from sim_bridge.autopilot.status import StatusReport
from sim_bridge.autopilot.tick import PhysicsTick


class Autopilot(MessageHandlers, CommandProtocol, StatusReport, Calibration, PhysicsTick, Failures,
                Navigation, OrbitFlight, ModeMachine):
    """The emulated autopilot of one simulated vehicle, without any networking.

    :meth:`handle` takes one received MAVLink message and returns the replies; :meth:`tick`
    advances the simulation by one control period; :meth:`snapshot` is what telemetry reports.
    Home is where the vehicle starts, on the ground.

    Each job is a class over :class:`~sim_bridge.autopilot.state.AutopilotState` alone, and this
    is the one place they are combined. Their order is the method resolution: a job that extends
    a method of :class:`ModeMachine` through ``super()`` comes before it, in the order the
    extensions run: ``prearm_failure`` and ``_state_machine`` go :class:`Calibration`,
    :class:`Failures`, :class:`Navigation`, :class:`ModeMachine`; ``_enter`` and ``_setpoint``
    :class:`Navigation`, :class:`OrbitFlight`, :class:`ModeMachine`; ``set_mode``
    :class:`Navigation`, :class:`ModeMachine`.

    Parameters
    ----------
    airframe : Airframe
        The vehicle.
    sysid : int
        MAVLink system id.
    tick : float
        Control period, s.
    physics_rate_hz : float
        RK4 rate of the plant, Hz.
    options : StartOptions or None
        Where and how the vehicle starts (default: landed, disarmed, at the origin).

    Raises
    ------
    ValueError
        A start position or heading that is not finite, an airborne start at an altitude not
        above 0, or an airframe ``[px4]`` table the autopilot does not take.
    """

    def __init__(self, airframe: Airframe, *, sysid: int = 1, tick: float = 1 / 250,
                 physics_rate_hz: float = 1000.0, options: StartOptions | None = None) -> None:
        super().__init__(airframe, sysid=sysid, tick=tick, physics_rate_hz=physics_rate_hz,
                         options=options)
        self._start()

    def _start(self) -> None:
        """Place the vehicle as the start options say; home is where it starts, on the ground."""
        o = self.opts
        north, east = (float(v) for v in o.position)
        if not all(math.isfinite(v) for v in (north, east, o.yaw)):
            raise ValueError(f"start position and heading must be finite, got {o.position}, "
                             f"{o.yaw}")
        if o.start == "airborne":
            alt = o.load_altitude
            if not alt > 0:
                raise ValueError(f"--altitude must be > 0 m, got {alt}")
            self.plant.reset_hover((north, east, -alt), o.yaw)
            self.armed = True
            self._motors = self.plant.state.motors.copy()
            self._enter(HOLD)
        else:
            self.plant.reset_landed((north, east), o.yaw)
        self.home = np.array([north, east, float(self.plant.vehicle_position()[2])])
        if self.plant.ground_z is not None:
            self.home[2] = self.plant.ground_z - self.plant.leg_height
