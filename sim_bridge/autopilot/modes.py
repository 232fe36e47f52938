"""The mode and arming state machine: PX4's pre-arm checks, mode changes, the offboard entry and
loss rules, the ``COM_OBL_RC_ACT`` failsafe, flight termination, take-off, return and land
progress (land detection, disarm after ``COM_DISARM_LAND``), the preflight auto-disarm (armed
and still on the ground ``PREFLIGHT_LAND_DETECT_S`` + ``COM_DISARM_PRFLT`` after arming:
disarmed, "Disarmed by auto preflight disarming", as PX4's commander, whose land detector
confirms the ground about a second after arming), and the setpoint each mode flies.

Uses the shared state only. Its ``_enter``, ``set_mode``, ``prearm_failure``, ``_setpoint``
and ``_state_machine`` are the ones the orbit, navigation, failures and calibration jobs extend
through ``super()``; ``Autopilot`` lists it last of the jobs.
"""

from __future__ import annotations

import math

import numpy as np

from mavwire.px4 import (
    ALTCTL,
    HOLD,
    LAND,
    MAIN_ACRO,
    MAIN_ALTCTL,
    MAIN_AUTO,
    MAIN_MANUAL,
    MAIN_OFFBOARD,
    MAIN_POSCTL,
    MAIN_STABILIZED,
    MODE_NAMES,
    OFFBOARD,
    POSCTL,
    RTL,
    SUB_LAND,
    SUB_LOITER,
    SUB_MISSION,
    SUB_RTL,
    SUB_TAKEOFF,
    TAKEOFF,
)
from sim_bridge.autopilot.replies import ACCEPTED, DENIED, REJECTED, UNSUPPORTED
from sim_bridge.autopilot.state import AutopilotState
from sim_bridge.link import mavlink
from sim_bridge.px4_control import AttitudeSetpoint, Setpoint
from sim_bridge.snapshot import HOME_ALT_M

# PX4's AUTO sub modes: take-off, hold, mission, return, land, follow target, precision land,
# VTOL take-off (1 Ready and 7 Return to ground station are refused by PX4's commander)
AUTO_SUB_MODES = (SUB_TAKEOFF, SUB_LOITER, SUB_MISSION, SUB_RTL, SUB_LAND, 8, 9, 10)
#: PX4 modes the emulator does not fly: they may be set while disarmed (as PX4 allows), but not
#: armed in. Manual, Acro and Stabilized need manual control, which the emulator never has.
MANUAL_MODES = ((MAIN_MANUAL, 0), (MAIN_ACRO, 0), (MAIN_STABILIZED, 0))
NOT_FLOWN = (*MANUAL_MODES, (MAIN_AUTO, 8), (MAIN_AUTO, 9), (MAIN_AUTO, 10))

LAND_DETECT_S = 0.3
#: s after arming before PX4's land detector confirms the ground (PX4 1.18 SITL disarms a vehicle
#: left on the ground 11.3 s after arming with COM_DISARM_PRFLT 10: docs/conformance.md)
PREFLIGHT_LAND_DETECT_S = 1.0
TAKEOFF_REACHED_M = 0.15
RTL_REACHED_M = 0.5
BATTERY_ENDURANCE_S = 1200.0

# COM_OBL_RC_ACT values. 0 Position, 1 Altitude and 2 Stabilized need manual control, which
# the emulator never has: PX4 then returns (1.14: those modes cannot run without manual control,
# and its fallback ends in Return; since 1.17 it takes NAV_RCL_ACT, whose default is Return).
OBL_ACTIONS = {0: RTL, 1: RTL, 2: RTL, 3: RTL, 4: LAND, 5: HOLD}
OBL_TERMINATE, OBL_DISARM = 6, 7
#: simulated s a non-finite motor command may hold the last good setpoint before the failsafe
NONFINITE_HOLD_S = 0.1


class ModeMachine(AutopilotState):
    """Modes, arming and failsafe of the emulated autopilot (a mixin of ``Autopilot``)."""

    # ------------------------------------------------------------------ offboard stream
    def offboard_available(self) -> bool:
        """An offboard setpoint came less than ``COM_OF_LOSS_T`` ago (simulated time): PX4's
        commander (``OffboardChecks``) then takes the offboard signal as present, so one
        setpoint is enough.

        Returns
        -------
        bool
            OFFBOARD may be entered (or armed in) now.
        """
        if self._sp_last_t is None:
            return False
        return self.t - self._sp_last_t < self.params["COM_OF_LOSS_T"].value - 1e-9

    def _setpoint_received(self, sp: Setpoint | AttitudeSetpoint | None = None,
                           motors: list[float] | None = None) -> None:
        """An offboard setpoint arrived now: ``sp``, or the motor commands ``motors``; it
        replaces the one before, of either kind."""
        self._sp_last_t = self.t
        self._bad_motors_since = None
        self._offboard_sp, self._offboard_motors = sp, motors

    @property
    def last_setpoint_time(self) -> float | None:
        """Simulated time of the last offboard setpoint (s), or None."""
        return self._sp_last_t

    # ------------------------------------------------------------------ modes and arming
    def _enter(self, mode: tuple[int, int]) -> None:
        """Switch to ``mode``; Hold, Position and Altitude hold where the vehicle is now."""
        if mode == self.mode and mode != HOLD:
            return
        pos = self.plant.vehicle_position()
        if mode in (HOLD, POSCTL, ALTCTL):
            self._hold_sp = Setpoint(position=tuple(pos), yaw=self._yaw())
        if mode == LAND:  # PX4's Land holds where it began
            self._landed_since = None
            self._land_xy = (float(pos[0]), float(pos[1]))
        self.mode = mode
        if mode != OFFBOARD:
            self._offboard_sp = None
            self._offboard_motors = None
            self._bad_motors_since = None

    def prearm_failure(self, mode: tuple[int, int] | None = None) -> str | None:
        """Why arming is refused now (PX4's pre-arm checks as far as they apply here).

        Parameters
        ----------
        mode : tuple of (int, int) or None
            PX4 (main, sub) mode to check arming in; None: the current one.

        Returns
        -------
        str or None
            The STATUSTEXT PX4 would send, or None when arming would pass.
        """
        mode = self.mode if mode is None else mode
        if mode in (POSCTL, ALTCTL, *MANUAL_MODES):
            return "Arming denied: no manual control input"
        if mode in NOT_FLOWN:
            return "Arming denied: mode not supported by the emulator"
        if mode in (LAND, RTL):
            return f"Arming denied: not in {MODE_NAMES[mode]} mode"
        if mode == OFFBOARD and not self.offboard_available():
            return "Arming denied: offboard signal lost"
        if not self.landed and self.opts.start != "airborne":
            return "Arming denied: vehicle not landed"
        R33 = 1.0 - 2.0 * float(np.sum(self.plant.quaternion()[1:3] ** 2))
        if math.cos(math.radians(60.0)) > R33:
            return "Arming denied: vehicle attitude"
        if self._armed_time >= BATTERY_ENDURANCE_S:
            return "Arming denied: battery empty"
        return None

    def arm(self, force: bool = False) -> int:
        """Arm (MAV_CMD_COMPONENT_ARM_DISARM param1 = 1).

        Parameters
        ----------
        force : bool
            Skip the pre-arm checks (param2 = 21196).

        Returns
        -------
        int
            MAV_RESULT: ACCEPTED, or TEMPORARILY_REJECTED with a STATUSTEXT saying why.
        """
        if self.armed:
            return ACCEPTED
        why = None if force else self.prearm_failure()
        if why is not None:
            self.say(why, mavlink.MAV_SEVERITY_CRITICAL)
            return REJECTED
        self.armed = True
        self.failsafe = self.terminated = False
        self._armed_at, self._taken_off = self.t, False
        self.ctrl.reset()
        if self.mode in (HOLD, POSCTL):
            self._enter(HOLD)
        self.say("Armed")
        return ACCEPTED

    def disarm(self, force: bool = False, reason: str = "", text: str | None = None) -> int:
        """Disarm (refused in the air unless forced) and clear the failsafe, as PX4 does on
        disarming.

        Parameters
        ----------
        force : bool
            Disarm in the air too (param2 = 21196).
        reason : str
            Added to the "Disarmed" STATUSTEXT.
        text : str or None
            The STATUSTEXT instead (PX4's own words).

        Returns
        -------
        int
            MAV_RESULT: ACCEPTED, or TEMPORARILY_REJECTED in the air.
        """
        if not self.armed:
            return ACCEPTED
        if not force and not self.landed:
            self.say("Disarming denied: not landed", mavlink.MAV_SEVERITY_CRITICAL)
            return REJECTED
        self.armed = False
        self.failsafe = False
        self._motors = np.zeros(4)
        self.ctrl.reset()
        self.say(text or "Disarmed" + (f" ({reason})" if reason else ""))
        return ACCEPTED

    def set_mode(self, main: int, sub: int) -> int:
        """DO_SET_MODE with a PX4 custom mode. As PX4's commander, any mode is taken while
        disarmed (arming then checks it); armed, a mode the emulator does not fly is refused and
        Offboard needs a setpoint newer than ``COM_OF_LOSS_T``.

        Parameters
        ----------
        main, sub : int
            PX4 main and sub mode (``px4_custom_mode.h``).

        Returns
        -------
        int
            MAV_RESULT: UNSUPPORTED for AUTO sub mode 0 (PX4's Mission by another number) and,
            armed, for a mode the emulator does not fly; TEMPORARILY_REJECTED for an AUTO sub
            mode PX4 does not have and, armed, for Offboard without a setpoint; DENIED for an
            unknown main mode.
        """
        if main == MAIN_AUTO and sub == 0:
            self.say("Mode not supported by the emulator", mavlink.MAV_SEVERITY_WARNING)
            return UNSUPPORTED
        if main == MAIN_AUTO:
            if sub not in AUTO_SUB_MODES:
                self.say("Unsupported auto mode", mavlink.MAV_SEVERITY_CRITICAL)
                return REJECTED
            target = (MAIN_AUTO, sub)
        elif main in (MAIN_MANUAL, MAIN_ACRO, MAIN_STABILIZED, MAIN_POSCTL, MAIN_ALTCTL,
                      MAIN_OFFBOARD):
            target = (main, 0)
        else:
            return DENIED
        if self.armed and target in NOT_FLOWN:
            self.say("Mode not supported by the emulator", mavlink.MAV_SEVERITY_WARNING)
            return UNSUPPORTED
        if self.armed and target == OFFBOARD and not self.offboard_available():
            self.say("Switching to Offboard is currently not possible",
                     mavlink.MAV_SEVERITY_CRITICAL)
            return REJECTED
        if target == TAKEOFF:
            return self.takeoff(math.nan)
        self._enter(target)
        self.failsafe = False
        return ACCEPTED

    def takeoff(self, altitude_amsl: float) -> int:
        """MAV_CMD_NAV_TAKEOFF: Takeoff mode, climbing to ``altitude_amsl`` (once armed, when
        disarmed). As PX4's navigator, an altitude below the vehicle is not descended to: it
        holds its altitude, with the STATUSTEXT "Already higher than takeoff altitude".

        Parameters
        ----------
        altitude_amsl : float
            Take-off altitude, m above mean sea level; NaN: ``MIS_TAKEOFF_ALT`` above home.

        Returns
        -------
        int
            MAV_RESULT: ACCEPTED.
        """
        pos = self.plant.vehicle_position()
        if math.isfinite(altitude_amsl):
            target_z = HOME_ALT_M - altitude_amsl
        else:
            target_z = float(self.home[2]) - self.params["MIS_TAKEOFF_ALT"].value
        if target_z > pos[2]:
            self.say("Already higher than takeoff altitude", mavlink.MAV_SEVERITY_CRITICAL)
            target_z = float(pos[2])
        self._takeoff_z = target_z
        self._hold_sp = Setpoint(position=(float(pos[0]), float(pos[1]), target_z),
                                 yaw=self._yaw())
        self._enter(TAKEOFF)
        self.failsafe = False
        return ACCEPTED

    # ------------------------------------------------------------------ failsafe and progress
    def _terminate(self) -> None:
        """Flight termination: motors off, disarmed, latched (PX4 keeps the mode)."""
        self.armed = False
        self._motors = np.zeros(4)
        self.failsafe = self.terminated = True
        self.say("Flight termination", mavlink.MAV_SEVERITY_EMERGENCY)

    def _offboard_lost(self, why: str = "offboard signal lost") -> None:
        """Offboard signal lost (or only non-finite motor commands): STATUSTEXT, failsafe flag
        and the COM_OBL_RC_ACT action."""
        action = int(self.params["COM_OBL_RC_ACT"].value)
        self.say(f"Failsafe: {why}", mavlink.MAV_SEVERITY_CRITICAL)
        self.failsafe = True
        if action == OBL_TERMINATE:
            self._terminate()
        elif action == OBL_DISARM:
            self.disarm(force=True, reason="offboard lost")
            self._enter(HOLD)
        else:
            self._enter(OBL_ACTIONS[action])

    def _state_machine(self) -> None:
        """Offboard loss, take-off and return progress, land detection; nothing while
        disarmed (PX4 takes no failsafe action then)."""
        if not self.armed:
            return
        t = self.t
        if not self.landed:
            self._taken_off = True
        delay = self.params["COM_DISARM_PRFLT"].value
        if (delay > 0 and not self._taken_off and self._armed_at is not None
                and t - self._armed_at >= PREFLIGHT_LAND_DETECT_S + delay - 1e-9):
            self.disarm(text="Disarmed by auto preflight disarming")
            return
        if (self.mode == OFFBOARD and self._sp_last_t is not None
                and t - self._sp_last_t >= self.params["COM_OF_LOSS_T"].value - 1e-9):
            self._offboard_lost()
        bad = self._bad_motors_since
        if self.mode == OFFBOARD and bad is not None and t - bad >= NONFINITE_HOLD_S - 1e-9:
            self._offboard_lost("offboard motor commands not finite")
        mode = self.mode
        if mode in (TAKEOFF, RTL):
            pos = self.plant.vehicle_position()
            if mode == TAKEOFF and abs(pos[2] - self._takeoff_z) < TAKEOFF_REACHED_M:
                self.mode = HOLD  # keeps the take-off setpoint as the hold point
                self.say("Takeoff complete")
            home_dist = math.hypot(pos[0] - self.home[0], pos[1] - self.home[1])
            if self.mode == RTL and home_dist < RTL_REACHED_M:
                self._enter(LAND)
                self._land_xy = (float(self.home[0]), float(self.home[1]))
        if self.mode == LAND:
            if self.landed:
                if self._landed_since is None:
                    self._landed_since = t
                    self.say("Landing detected")
                delay = self.params["COM_DISARM_LAND"].value
                if delay >= 0 and t - self._landed_since >= LAND_DETECT_S + delay - 1e-9:
                    self.disarm(reason="landed")
                    self._enter(HOLD)
            else:
                self._landed_since = None

    def _setpoint(self) -> Setpoint | AttitudeSetpoint | None:
        """The cascaded controller's setpoint in the current mode, or None when the motors
        idle."""
        mode = self.mode
        if mode == OFFBOARD:
            return self._offboard_sp
        if mode == TAKEOFF:
            sp = self._hold_sp
            return Setpoint(position=sp.position, yaw=sp.yaw,
                            max_up=self.params["MPC_TKO_SPEED"].value)
        if self.landed and mode in (HOLD, POSCTL, ALTCTL, LAND, RTL, *NOT_FLOWN):
            return None
        if mode == LAND:
            speed = self.params["MPC_LAND_SPEED"].value
            return Setpoint(position=(*self._land_xy, math.nan), velocity=(0.0, 0.0, speed),
                            yaw=self._hold_sp.yaw, max_down=speed)
        if mode == RTL:
            z = self._hold_sp.position[2]
            return Setpoint(position=(float(self.home[0]), float(self.home[1]), z),
                            yaw=self._hold_sp.yaw)
        return self._hold_sp
