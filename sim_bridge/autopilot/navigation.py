"""Navigation to global positions, as PX4's navigator: the mission (its protocol, and flying it in
AUTO.MISSION through the cascade) and DO_REPOSITION (goto), a mixin of ``Autopilot``.

A mission is flown item by item: NAV_WAYPOINT, NAV_LOITER_TIME and NAV_LOITER_UNLIM fly a
:class:`~sim_bridge.autopilot.legs.Leg` to the item at the cruise speed (``MPC_XY_CRUISE``,
DO_CHANGE_SPEED, or the item's own), and the item is reached when the setpoint has arrived and
the vehicle is within the acceptance radius (the item's param2, else ``NAV_ACC_RAD``)
horizontally and ``NAV_MC_ALT_RAD`` vertically; then it waits the item's hold time (param1) and
sends MISSION_ITEM_REACHED. NAV_TAKEOFF climbs where the vehicle is; a mission started on the
ground climbs first to its first item's altitude (at least ``MIS_TAKEOFF_ALT``), as PX4 does.
NAV_LAND flies over its point and lands (Land mode), NAV_RETURN_TO_LAUNCH returns (Return
mode). Other commands (DO_*, CONDITION_*) are passed over. After the last item the vehicle holds
(Hold mode), as PX4 1.18 does. The heading is held unless an item sets one (param4, degrees).

DO_REPOSITION (COMMAND_INT in a global frame, or COMMAND_LONG with latitude and longitude in
degrees and the altitude above mean sea level) switches to Hold and, in the air, flies a leg to
the point at param1 m/s (``MPC_XY_CRUISE`` when not above 0), as MAVSDK's ``goto_location``
expects; a NaN (or, in COMMAND_INT, 0) latitude and longitude keeps the position, a NaN
altitude the altitude, a NaN param4 the heading.

Uses the mission storage of the state (:class:`~sim_bridge.autopilot.mission.MissionStore`);
extends ``ModeMachine._enter``, ``set_mode``, ``prearm_failure``, ``_setpoint`` and
``_state_machine`` through ``super()``, so ``Autopilot`` lists it before ``OrbitFlight`` and
``ModeMachine``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mavwire.px4 import HOLD, LAND, MISSION, RTL
from sim_bridge.autopilot.legs import Leg, local_down, local_from_global
from sim_bridge.autopilot.mission import Item
from sim_bridge.autopilot.replies import ACCEPTED, DENIED, REJECTED, Reply
from sim_bridge.autopilot.state import AutopilotState
from sim_bridge.link import mavlink
from sim_bridge.px4_control import Setpoint
from sim_bridge.telemetry import AUTOPILOT_COMPID

C = mavlink
_NAV_FLY = (C.MAV_CMD_NAV_WAYPOINT, C.MAV_CMD_NAV_LOITER_TIME, C.MAV_CMD_NAV_LOITER_UNLIM)
_RELATIVE = (C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, C.MAV_FRAME_GLOBAL_RELATIVE_ALT)
MISSION_MESSAGES = ("MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST",
                    "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_CLEAR_ALL",
                    "MISSION_SET_CURRENT", "MISSION_ACK")


@dataclass
class _Run:
    """Where a mission flight stands."""

    index: int  # the current item
    speed: float  # cruise speed, m/s
    climb_z: float | None = None  # the first climb's altitude (down, m), while climbing
    leg: Leg | None = None  # the leg to the current item
    target: tuple[float, float, float] | None = None
    reached_at: float | None = None  # when the current item was reached (s)
    started: bool = False  # the current item has been begun
    done: bool = False


class Navigation(AutopilotState):
    """The mission and DO_REPOSITION (module docstring)."""

    # ------------------------------------------------------------------ the protocol
    def _on_mission(self, msg: mavlink.MAVLink_message, streams) -> list[Reply]:
        """A mission-protocol message: the replies (a changed mission restarts its flight)."""
        version = self.missions.version
        replies = [(m, AUTOPILOT_COMPID) for m in self.missions.handle(msg)]
        if self.missions.version != version:
            self._mission_done = False
            if self.mode == MISSION:
                self._run = self._new_run(self.missions.current)
        return replies

    def mission_status(self) -> tuple[int, int, int, int]:
        """MISSION_CURRENT's fields.

        Returns
        -------
        tuple of int
            ``seq``, ``total``, ``mission_state`` (MISSION_STATE) and ``mission_mode`` (1 in
            Mission mode, 2 suspended).
        """
        total = len(self.missions.mission)
        if total == 0:
            state = C.MISSION_STATE_NO_MISSION
        elif self._mission_done:
            state = C.MISSION_STATE_COMPLETE
        elif self.mode == MISSION:
            state = C.MISSION_STATE_ACTIVE
        elif self._run is not None or self.missions.current > 0:
            state = C.MISSION_STATE_PAUSED
        else:
            state = C.MISSION_STATE_NOT_STARTED
        return self.missions.current, total, state, 1 if self.mode == MISSION else 2

    def set_current_item(self, seq: int) -> int:
        """MAV_CMD_DO_SET_MISSION_CURRENT: the current item (param1).

        Parameters
        ----------
        seq : int
            The item.

        Returns
        -------
        int
            MAV_RESULT: DENIED for an item not in the mission.
        """
        if not self.missions.set_current(seq):
            return DENIED
        self._mission_done = False
        if self.mode == MISSION:
            self._run = self._new_run(seq)
        self._say_current()
        return ACCEPTED

    def _say_current(self) -> None:
        self.broadcast.append(C.MAVLink_mission_current_message(*self.mission_status()))

    # ------------------------------------------------------------------ modes
    def _enter(self, mode: tuple[int, int]) -> None:
        """As :meth:`ModeMachine._enter`; a goto ends with any mode change, Hold in the air
        brakes to a stop (as PX4's navigator holds at its braking point), Mission starts flying
        from its current item."""
        was = self.mode
        super()._enter(mode)
        self._goto = None
        if mode == HOLD and not self.landed:
            self._brake()
        if mode == MISSION and was != MISSION:
            if self._mission_done:
                self.missions.current, self._mission_done = 0, False
            self._run = self._new_run(self.missions.current)

    def set_mode(self, main: int, sub: int) -> int:
        """As :meth:`ModeMachine.set_mode`; armed, Mission needs a mission.

        Parameters
        ----------
        main, sub : int
            PX4 main and sub mode (``px4_custom_mode.h``).

        Returns
        -------
        int
            MAV_RESULT: TEMPORARILY_REJECTED for Mission, armed, without a mission; else as
            :meth:`ModeMachine.set_mode`.
        """
        if (main, sub) == MISSION and self.armed and not self.missions.mission:
            self.say("Mission rejected: no valid mission", C.MAV_SEVERITY_CRITICAL)
            return REJECTED
        return super().set_mode(main, sub)

    def prearm_failure(self, mode: tuple[int, int] | None = None) -> str | None:
        """As :meth:`ModeMachine.prearm_failure`; arming in Mission needs a mission.

        Parameters
        ----------
        mode : tuple of (int, int) or None
            PX4 (main, sub) mode to check arming in; None: the current one.

        Returns
        -------
        str or None
            The STATUSTEXT PX4 would send, or None when arming would pass.
        """
        if (self.mode if mode is None else mode) == MISSION and not self.missions.mission:
            return "Arming denied: no valid mission"
        return super().prearm_failure(mode)

    def _brake(self) -> None:
        """Hold where a stop at ``MPC_ACC_HOR`` from the present horizontal velocity ends: a
        leg whose middle is here and now, at the present speed."""
        v = self.plant.vehicle_velocity()
        speed = math.hypot(float(v[0]), float(v[1]))
        if speed < 0.1:
            return
        accel = self.params["MPC_ACC_HOR"].value
        reach = 0.5 * speed * speed / accel
        pos = [float(c) for c in self.plant.vehicle_position()]
        dn, de = float(v[0]) / speed * reach, float(v[1]) / speed * reach
        stop = (pos[0] + dn, pos[1] + de, pos[2])
        yaw = self._hold_sp.yaw
        self._goto = Leg((pos[0] - dn, pos[1] - de, pos[2]), stop, self.t - speed / accel,
                         speed * (1.0 + 1e-6), accel, yaw)
        self._hold_sp = Setpoint(position=stop, yaw=yaw)

    # ------------------------------------------------------------------ DO_REPOSITION
    def reposition(self, p: list[float], frame: int | None) -> int:
        """MAV_CMD_DO_REPOSITION: Hold, and in the air a leg to the point (module docstring).

        Parameters
        ----------
        p : list of float
            param1..param7; for COMMAND_INT (``frame`` given) params 5 and 6 are degE7.
        frame : int or None
            COMMAND_INT's frame; None for COMMAND_LONG.

        Returns
        -------
        int
            MAV_RESULT: ACCEPTED, or DENIED for a frame that is not global.
        """
        if frame is not None and frame not in (C.MAV_FRAME_GLOBAL_INT, *_RELATIVE,
                                               C.MAV_FRAME_GLOBAL):
            return DENIED
        scale = 1e-7 if frame is not None else 1.0
        lat, lon, alt = p[4] * scale, p[5] * scale, p[6]
        self._enter(HOLD)
        if not self.armed or self.landed:
            return ACCEPTED
        pos = [float(v) for v in self.plant.vehicle_position()]
        keep_xy = not (math.isfinite(lat) and math.isfinite(lon)) or (
            frame is not None and p[4] == 0 and p[5] == 0)
        north, east = (pos[0], pos[1]) if keep_xy else local_from_global(lat, lon)
        down = pos[2] if not math.isfinite(alt) else local_down(
            alt, frame in _RELATIVE, float(self.home[2]))
        yaw = p[3] if math.isfinite(p[3]) else self._yaw()
        speed = p[0] if p[0] > 0 else self.params["MPC_XY_CRUISE"].value
        self._goto = Leg(pos, (north, east, down), self.t, speed,
                         self.params["MPC_ACC_HOR"].value, yaw)
        self._hold_sp = Setpoint(position=(north, east, down), yaw=yaw)
        return ACCEPTED

    # ------------------------------------------------------------------ flying
    def _setpoint(self) -> Setpoint | None:
        """As :meth:`ModeMachine._setpoint`, with the goto in Hold and the mission."""
        if self.mode == HOLD and self._goto is not None and not self.landed:
            return self._goto.setpoint(self.t)
        if self.mode == MISSION and self.armed:
            return self._mission_setpoint()
        return super()._setpoint()

    def _state_machine(self) -> None:
        """As :meth:`ModeMachine._state_machine`, then the mission's progress."""
        super()._state_machine()
        if self.armed and self.mode == MISSION and self._run is not None:
            self._mission_progress(self._run)

    def _new_run(self, index: int) -> _Run:
        return _Run(index, self.params["MPC_XY_CRUISE"].value)

    def _item_target(self, item: Item) -> tuple[float, float, float]:
        """Where an item is, NED (its latitude and longitude 0: where the vehicle is)."""
        pos = self.plant.vehicle_position()
        if item.frame == C.MAV_FRAME_MISSION or (item.x == 0 and item.y == 0):
            north, east = float(pos[0]), float(pos[1])
        else:
            north, east = local_from_global(item.x * 1e-7, item.y * 1e-7)
        return north, east, local_down(item.z, item.frame in _RELATIVE, float(self.home[2]))

    def _mission_setpoint(self) -> Setpoint:
        run = self._run
        if run is None or run.done:
            return self._hold_sp
        if run.climb_z is not None:
            sp = self._hold_sp
            return Setpoint(position=(sp.position[0], sp.position[1], run.climb_z), yaw=sp.yaw,
                            max_up=self.params["MPC_TKO_SPEED"].value)
        if run.leg is not None and run.reached_at is None:
            return run.leg.setpoint(self.t)
        return self._hold_sp

    def _mission_progress(self, run: _Run) -> None:
        """One tick of a mission flight: begin the current item, see whether it is reached,
        go on to the next."""
        items = self.missions.mission
        pos = [float(v) for v in self.plant.vehicle_position()]
        if run.done:
            return
        if run.climb_z is None and not run.started and self.landed:
            first = next((it for it in items[run.index:] if it.command in
                          (*_NAV_FLY, C.MAV_CMD_NAV_TAKEOFF)), None)
            rel = self.params["MIS_TAKEOFF_ALT"].value
            if first is not None:
                rel = max(rel, float(self.home[2]) - self._item_target(first)[2])
            run.climb_z = float(self.home[2]) - rel
            self._hold_sp = Setpoint(position=tuple(pos), yaw=self._yaw())
        if run.climb_z is not None:
            if abs(pos[2] - run.climb_z) > self.params["NAV_MC_ALT_RAD"].value:
                return
            run.climb_z = None
        while not run.started:
            if run.index >= len(items):
                self._finish(run)
                return
            if self._begin(run, items[run.index], pos):
                run.started = True
            else:
                run.index += 1
            if self.mode != MISSION:
                return
        item = items[run.index]
        if run.reached_at is None:
            if not self._arrived(run, item, pos):
                return
            run.reached_at = self.t
            self._hold_sp = Setpoint(position=run.target, yaw=self._hold_sp.yaw)
            if item.command == C.MAV_CMD_NAV_LAND:
                self.broadcast.append(C.MAVLink_mission_item_reached_message(run.index))
                self._enter(LAND)
                return
        hold = item.params[0] if item.command != C.MAV_CMD_NAV_TAKEOFF else 0.0
        if item.command == C.MAV_CMD_NAV_LOITER_UNLIM or not (
                self.t - run.reached_at >= (hold if math.isfinite(hold) else 0.0) - 1e-9):
            return
        self.broadcast.append(C.MAVLink_mission_item_reached_message(run.index))
        run.index += 1
        run.started, run.leg, run.reached_at = False, None, None

    def _begin(self, run: _Run, item: Item, pos: list[float]) -> bool:
        """Begin an item: True for one that is flown, False for one passed over at once."""
        self.missions.current = run.index
        self._say_current()
        cmd = item.command
        if cmd == C.MAV_CMD_DO_CHANGE_SPEED:
            speed = item.params[1]
            run.speed = speed if speed > 0 else self.params["MPC_XY_CRUISE"].value
            return False
        if cmd == C.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self.broadcast.append(C.MAVLink_mission_item_reached_message(run.index))
            self._enter(RTL)
            return False
        if cmd not in (*_NAV_FLY, C.MAV_CMD_NAV_TAKEOFF, C.MAV_CMD_NAV_LAND):
            return False
        target = self._item_target(item)
        if cmd == C.MAV_CMD_NAV_TAKEOFF:
            target = (pos[0], pos[1], min(target[2], pos[2]))
        elif cmd == C.MAV_CMD_NAV_LAND:
            target = (target[0], target[1], pos[2])
        yaw_deg = item.params[3]
        yaw = math.radians(yaw_deg) if cmd in _NAV_FLY and math.isfinite(yaw_deg) else \
            self._hold_sp.yaw if math.isfinite(self._hold_sp.yaw) else self._yaw()
        run.target = target
        run.leg = Leg(pos, target, self.t, run.speed, self.params["MPC_ACC_HOR"].value, yaw)
        self._hold_sp = Setpoint(position=target, yaw=yaw)
        return True

    def _arrived(self, run: _Run, item: Item, pos: list[float]) -> bool:
        """The setpoint is at the item and the vehicle within its acceptance radii."""
        if run.leg is None or run.target is None or not run.leg.done(self.t):
            return False
        radius = item.params[1] if item.command in _NAV_FLY and item.params[1] > 0 else \
            self.params["NAV_ACC_RAD"].value
        tx, ty, tz = run.target
        return (math.hypot(pos[0] - tx, pos[1] - ty) <= radius
                and abs(pos[2] - tz) <= self.params["NAV_MC_ALT_RAD"].value)

    def _finish(self, run: _Run) -> None:
        """The last item is done: Hold where the vehicle is."""
        run.done = True
        self._mission_done = True
        self.missions.current = max(0, len(self.missions.mission) - 1)
        self._enter(HOLD)
        self.say("Mission finished, loitering")
