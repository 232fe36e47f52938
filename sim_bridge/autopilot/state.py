"""What the emulated autopilot knows: its start options, the plant, its controller and parameters,
the mode and arming state, the offboard setpoint stream, and the STATUSTEXT queue.

:class:`AutopilotState` builds this state, that of each job included (the mission store and
flight, the orbit, the failures, the calibration). Each job of the autopilot (``modes``,
``orbit``, ``navigation``, ``failures``, ``calibration``, ``tick``, ``status``, ``commands``,
``handlers``) is one class over this state alone; what one job takes from another its module
docstring names, and :class:`~sim_bridge.autopilot.Autopilot` (``vehicle``) combines them in
the one place, in the order that resolves each method.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from airframe import Airframe
from mavwire.px4 import HOLD
from mixer.mixer import effectiveness_matrix
from sim_bridge.autopilot.logs import LogFiles
from sim_bridge.autopilot.mission import MissionStore
from sim_bridge.autopilot.params import make_params
from sim_bridge.link import LinkCounters, mavlink
from sim_bridge.physics import SlungLoadPlant
from sim_bridge.px4_control import DEFAULT_GAINS, AttitudeSetpoint, CascadedController, Setpoint

if TYPE_CHECKING:
    from sim_bridge.autopilot.legs import Leg
    from sim_bridge.autopilot.navigation import _Run
    from sim_bridge.autopilot.orbit import OrbitState


@dataclass
class StartOptions:
    """Where and how the vehicle starts.

    Attributes
    ----------
    start : str
        ``"landed"`` or ``"airborne"``.
    load_altitude : float
        Airborne start: the load's height above ground, m.
    position : tuple of (float, float)
        Vehicle (and home) north and east of the origin, m.
    yaw : float
        Heading, rad (0 north, positive east).
    wind : tuple of (float, float, float)
        Steady force on the vehicle, N, NED.
    gust : float
        Gust force standard deviation, N (first-order Gauss-Markov).
    gust_time : float
        Gust correlation time, s.
    seed : int
        Seed of the gust's random generator.
    """

    start: str = "landed"  # "landed" or "airborne"
    load_altitude: float = 1.5  # airborne start: load height above ground, m
    position: tuple[float, float] = (0.0, 0.0)  # vehicle (and home) north, east of the origin, m
    yaw: float = 0.0  # heading, rad (0 north, positive east)
    wind: tuple[float, float, float] = (0.0, 0.0, 0.0)  # steady force on the vehicle, N, NED
    gust: float = 0.0  # gust force std dev, N (first-order Gauss-Markov)
    gust_time: float = 2.0  # gust correlation time, s
    seed: int = 0


class AutopilotState:
    """The state of one emulated autopilot, shared by the jobs that act on it.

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
        Where and how the vehicle starts (default: landed at the origin).
    """

    home: np.ndarray  # home position, NED, m: where the vehicle starts, on the ground

    def __init__(self, airframe: Airframe, *, sysid: int = 1, tick: float = 1 / 250,
                 physics_rate_hz: float = 1000.0, options: StartOptions | None = None) -> None:
        self.airframe = airframe
        self.sysid = sysid
        self.tick_s = tick
        self.opts = options or StartOptions()
        self.plant = SlungLoadPlant(airframe, physics_rate_hz=physics_rate_hz,
                                    tick=tick)
        self.link_counters: list[LinkCounters] = []
        self.statustext: list[tuple[int, str]] = []  # pending (severity, text), for all links
        self._rng = np.random.default_rng(self.opts.seed)
        self._gust = np.zeros(3)
        body, rotors = airframe.body, airframe.rotors
        B = effectiveness_matrix(rotors)
        thrust_max = float(B[0].sum())
        hover = (body.m_q + body.m_p) * body.g / thrust_max
        self.counters = {"wrong_target": 0, "act_clamped": 0, "act_ignored": 0,
                         "act_nonfinite": 0, "rx_repeat": 0}
        self.params = make_params(airframe, sysid, tick, hover)
        # the controller's own gain table: a PARAM_SET of a gain changes it in place
        self._gains = {k: self.params[k].value for k in DEFAULT_GAINS}
        self.ctrl = CascadedController(self._gains, hover_thrust=hover, thrust_max_n=thrust_max,
                                       torque_max_nm=np.clip(B[1:], 0, None).sum(axis=1),
                                       gravity=body.g)
        self.armed = False
        self.mode = HOLD
        self.failsafe = False
        self.terminated = False  # flight termination latched until the next arming
        self._armed_time = 0.0
        # when the last arming was (simulated s; None: armed at the start, in the air) and
        # whether the vehicle has left the ground since (PX4's preflight auto-disarm)
        self._armed_at: float | None = None
        self._taken_off = False
        self.log_files = LogFiles()  # the flight logs served over MAVLink's log protocol
        self._landed_since: float | None = None
        self._hold_sp = Setpoint()
        self._takeoff_z = 0.0
        self._land_xy = (0.0, 0.0)  # where Land holds, north and east, m
        self._sp_last_t: float | None = None
        self._offboard_sp: Setpoint | AttitudeSetpoint | None = None
        self._offboard_motors: list[float] | None = None
        # when a non-finite motor command came after the last good setpoint (s), or None
        self._bad_motors_since: float | None = None
        self._motors: Sequence[float] = np.zeros(4)
        # the plant's raw state before and after the last tick (the controller's acceleration
        # measurement reads its velocities and body rates)
        self._kinematics = ([0.0] * 19, [0.0] * 19)
        self._status: tuple[tuple[object, ...], tuple[int, int, int, int]] = ((), (0, 0, 0, 0))
        # Orbit mode (orbit): the circle flown, or None
        self._orbit: OrbitState | None = None
        # the mission and DO_REPOSITION (navigation)
        self.missions = MissionStore()
        #: messages for every link, sent with the STATUSTEXTs (MISSION_ITEM_REACHED, ...)
        self.broadcast: list[mavlink.MAVLink_message] = []
        self._goto: Leg | None = None
        self._run: _Run | None = None
        self._mission_done = False
        # the failures injected (failures)
        self.gps_failure = mavlink.FAILURE_TYPE_OK
        self._gps_stuck_at: tuple[float, float, float] | None = None
        self._motor_failures: dict[int, tuple[int, float]] = {}  # index -> (type, command)
        self._battery_off: tuple[float, float] | None = None  # (when, charge then)
        self._battery_said = False
        # the preflight calibration (calibration): (simulated time, text) still to send
        self._cal: list[tuple[float, str]] = []

    @property
    def t(self) -> float:
        """Simulated time since boot (s)."""
        return self.plant.t

    @property
    def landed(self) -> bool:
        """The vehicle stands on the ground."""
        return self.plant.vehicle_landed

    def say(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        """Queue a STATUSTEXT for every link.

        Parameters
        ----------
        text : str
            The text; a longer one than STATUSTEXT's 50 characters goes in pieces of 50, as
            PX4 sends it.
        severity : int
            MAV_SEVERITY.
        """
        for k in range(0, max(1, len(text)), 50):
            self.statustext.append((severity, text[k:k + 50]))

    def _yaw(self) -> float:
        """The vehicle's heading, rad (ZYX yaw of its attitude)."""
        w, x, y, z = self.plant.quaternion()
        return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
