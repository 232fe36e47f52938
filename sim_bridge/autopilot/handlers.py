"""Received MAVLink messages: the dispatch by message type, the offboard setpoints and motor
commands, the parameter messages, TIMESYNC, the mission protocol's messages (handled by
:mod:`sim_bridge.autopilot.navigation`), the log protocol's (:mod:`sim_bridge.autopilot.logs`),
and which messages are lockstep ticks.

The motor-level command is this emulator's own convention, not PX4's: SET_ACTUATOR_CONTROL_TARGET
group 0 with ``controls[0..3]`` = motor commands W̃1..W̃4 in [0, 1] (PX4 quad-X order). In MAVLink
and PX4 ≤ 1.13 group 0 carries normalized roll, pitch and yaw torque and thrust into PX4's mixer;
PX4 ≥ 1.14 has no MAVLink motor path at all (only uXRCE-DDS ActuatorMotors).

Uses ``ModeMachine._setpoint_received``, ``CommandProtocol._on_command`` (COMMAND_LONG and
COMMAND_INT) and ``Navigation._on_mission`` (the mission protocol).
"""

from __future__ import annotations

import math
from collections.abc import Callable

from sim_bridge.autopilot.commands import CommandProtocol
from sim_bridge.autopilot.navigation import MISSION_MESSAGES, Navigation
from sim_bridge.autopilot.params import (
    apply_param_set,
    counter_values,
    param_value,
    request_list,
    request_read,
)
from sim_bridge.autopilot.replies import Reply
from sim_bridge.autopilot.setpoints import attitude_setpoint, position_setpoint
from sim_bridge.autopilot.state import AutopilotState
from sim_bridge.link import mavlink
from sim_bridge.physics import clamp_motor_list
from sim_bridge.streams import StreamTable
from sim_bridge.telemetry import AUTOPILOT_COMPID


class MessageHandlers(AutopilotState):
    """What the emulated autopilot does with each received message (a mixin of ``Autopilot``)."""

    def handle(self, msg: mavlink.MAVLink_message, streams: StreamTable) -> list[Reply]:
        """Act on one received message.

        Parameters
        ----------
        msg : MAVLink_message
            The message; one for another system id is dropped and counted.
        streams : StreamTable
            The stream rates of the link it came on (SET/GET_MESSAGE_INTERVAL act on them).

        Returns
        -------
        list of Reply
            The replies for that link, each with its source component.
        """
        kind = msg.get_type()
        tgt = getattr(msg, "target_system", None)
        if tgt is not None and tgt not in (0, self.sysid):
            self.counters["wrong_target"] += 1
            return []
        handler = self._HANDLERS.get(kind)
        return handler(self, msg, streams) if handler else []

    def is_tick_message(self, msg: mavlink.MAVLink_message) -> bool:
        """Lockstep: this message advances simulated time by one tick (see docs/sim.md).

        Parameters
        ----------
        msg : MAVLink_message
            A message received on the offboard link.

        Returns
        -------
        bool
            A SET_ACTUATOR_CONTROL_TARGET of group 0 or a SET_POSITION_TARGET_LOCAL_NED,
            addressed to this system or to all.
        """
        kind = msg.get_type()
        if getattr(msg, "target_system", self.sysid) not in (0, self.sysid):
            return False
        if kind == "SET_ACTUATOR_CONTROL_TARGET":
            return msg.group_mlx == 0
        return kind == "SET_POSITION_TARGET_LOCAL_NED"

    # ------------------------------------------------------------------ parameters
    def _on_param_request_list(self, msg, streams) -> list[Reply]:
        live = counter_values(self.link_counters, self.counters)
        return [(m, AUTOPILOT_COMPID) for m in request_list(self.params, live)]

    def _on_param_request_read(self, msg, streams) -> list[Reply]:
        live = counter_values(self.link_counters, self.counters)
        return [(m, AUTOPILOT_COMPID) for m in request_read(self.params, msg, live)]

    def _on_param_set(self, msg, streams) -> list[Reply]:
        """PARAM_SET: a gain or the hover thrust reaches the controller at once; a refusal is a
        STATUSTEXT; the (possibly unchanged) value is echoed."""
        applied = apply_param_set(self.params, msg)
        if applied is None:
            return []
        name, refusal = applied
        if refusal is not None:
            self.say(refusal, mavlink.MAV_SEVERITY_WARNING)
        else:
            new = self.params[name].value
            if name in self._gains:
                self._gains[name] = new
            if name == "MPC_THR_HOVER":
                self.ctrl.hover_thrust = new
        live = counter_values(self.link_counters, self.counters)
        return [(param_value(self.params, name, live), AUTOPILOT_COMPID)]

    # ------------------------------------------------------------------ offboard setpoints
    def _on_position_target(self, msg, streams) -> list[Reply]:
        """SET_POSITION_TARGET_LOCAL_NED: an offboard setpoint unless every component is
        ignored; dropped and counted in an unsupported frame or with FORCE."""
        sp = position_setpoint(msg, self._yaw, self.plant.quaternion)
        if isinstance(sp, str):
            self.say(sp, mavlink.MAV_SEVERITY_CRITICAL)
            self.counters["act_ignored"] += 1
            return []
        if not any(math.isfinite(x) for v in (sp.position, sp.velocity, sp.acceleration)
                   for x in v):
            return []
        self._setpoint_received(sp)
        return []

    def _on_attitude_target(self, msg, streams) -> list[Reply]:
        """SET_ATTITUDE_TARGET: an offboard setpoint when it sets an attitude or body rates."""
        sp = attitude_setpoint(msg)
        if sp is None:
            return []
        self._setpoint_received(sp)
        return []

    def _on_actuator_target(self, msg, streams) -> list[Reply]:
        """SET_ACTUATOR_CONTROL_TARGET in this emulator's convention (module docstring): group 0
        ``controls[0..3]`` are the motor commands W̃1..W̃4, clamped to [0, 1] and counted when
        changed; other groups are ignored. An offboard setpoint; flown only armed in OFFBOARD.
        A command with a NaN or an infinity is no setpoint: the last good one is held for
        ``NONFINITE_HOLD_S``, then the failsafe takes over (``ModeMachine._state_machine``)."""
        if msg.group_mlx != 0:
            return []
        controls = msg.controls[:4]
        W, changed = clamp_motor_list(controls)
        if changed:
            if self.counters["act_clamped"] == 0:
                self.say("Motor command out of [0, 1] or NaN: clamped",
                         mavlink.MAV_SEVERITY_WARNING)
            self.counters["act_clamped"] += changed
            if not all(math.isfinite(v) for v in controls):
                self._non_finite_motors()
                return []
        self._setpoint_received(motors=W)
        return []

    def _non_finite_motors(self) -> None:
        """A motor command with a NaN or an infinity: counted, the last good setpoint held."""
        if self.counters["act_nonfinite"] == 0:
            self.say("Motor command not finite: last setpoint held", mavlink.MAV_SEVERITY_WARNING)
        self.counters["act_nonfinite"] += 1
        if self._bad_motors_since is None:
            self._bad_motors_since = self.t

    def _on_timesync(self, msg, streams) -> list[Reply]:
        """TIMESYNC request (tc1 = 0): answered with the simulated time, ns."""
        if msg.tc1 != 0:
            return []
        reply = mavlink.MAVLink_timesync_message(int(self.t * 1e9), msg.ts1)
        return [(reply, AUTOPILOT_COMPID)]

    # ------------------------------------------------------------------ log files
    def _on_log_request_list(self, msg, streams) -> list[Reply]:
        return [(m, AUTOPILOT_COMPID) for m in self.log_files.request_list(msg)]

    def _on_log_request_data(self, msg, streams) -> list[Reply]:
        return [(m, AUTOPILOT_COMPID) for m in self.log_files.request_data(msg)]

    def _on_log_request_end(self, msg, streams) -> list[Reply]:
        return []

    _HANDLERS: dict[str, Callable[..., list[Reply]]] = {
        "COMMAND_LONG": CommandProtocol._on_command,
        "COMMAND_INT": CommandProtocol._on_command,
        "PARAM_REQUEST_LIST": _on_param_request_list,
        "PARAM_REQUEST_READ": _on_param_request_read,
        "PARAM_SET": _on_param_set,
        "SET_POSITION_TARGET_LOCAL_NED": _on_position_target,
        "SET_ATTITUDE_TARGET": _on_attitude_target,
        "SET_ACTUATOR_CONTROL_TARGET": _on_actuator_target,
        "TIMESYNC": _on_timesync,
        "LOG_REQUEST_LIST": _on_log_request_list,
        "LOG_REQUEST_DATA": _on_log_request_data,
        "LOG_REQUEST_END": _on_log_request_end,
        **dict.fromkeys(MISSION_MESSAGES, Navigation._on_mission),
    }
