"""COMMAND_LONG and COMMAND_INT as PX4 1.14 executes and acknowledges them: targets as its
``evaluate_target_ok``, arming, mode changes, take-off, land, return, hold, DO_REPOSITION,
DO_ORBIT, mission start and current item, flight termination, failure injection, preflight
calibration, message intervals and message requests; every command gets a COMMAND_ACK.

Uses ``ModeMachine.arm``, ``disarm``, ``set_mode``, ``takeoff``, ``_enter`` and
``_terminate``, ``Navigation.reposition`` and ``set_current_item``, ``OrbitFlight.orbit``,
``Failures.inject_failure``, ``Calibration.calibrate`` and ``StatusReport.snapshot``.
"""

from __future__ import annotations

import math

from mavwire.px4 import HOLD, LAND, MISSION, RTL
from sim_bridge.autopilot.identity import (
    MAVLINK_MSG_ID_PROTOCOL_VERSION,
    ProtocolVersionMessage,
    autopilot_version,
)
from sim_bridge.autopilot.replies import ACCEPTED, DENIED, FAILED, UNSUPPORTED, Reply
from sim_bridge.autopilot.state import AutopilotState
from sim_bridge.link import mavlink
from sim_bridge.streams import StreamTable, stream_for
from sim_bridge.telemetry import AUTOPILOT_COMPID, ENCODERS, PAYLOAD_COMPID

FORCE_MAGIC = 21196  # COMPONENT_ARM_DISARM param2 that skips the checks

# commands PX4's evaluate_target_ok takes for any component and from target system 0 too
_BROADCAST_COMMANDS = (mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                       mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION)
# legacy requests PX4 answers as MAV_CMD_REQUEST_MESSAGE of this message
_REQUEST_COMMANDS = {
    mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
    mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION: MAVLINK_MSG_ID_PROTOCOL_VERSION,
    mavlink.MAV_CMD_GET_HOME_POSITION: mavlink.MAVLINK_MSG_ID_HOME_POSITION,
}


class CommandProtocol(AutopilotState):
    """The command protocol of the emulated autopilot (a mixin of ``Autopilot``)."""

    def _on_command(self, msg: mavlink.MAVLink_message, streams: StreamTable) -> list[Reply]:
        """COMMAND_LONG / COMMAND_INT for the autopilot or the payload tracker: executed and
        acknowledged. Any other target is answered FAILED and counted, as PX4 1.14 does for a
        target it has not seen."""
        comp = msg.target_component
        if comp == PAYLOAD_COMPID and msg.target_system == self.sysid:
            src = PAYLOAD_COMPID
        elif self._command_for_autopilot(msg.command, msg.target_system, comp):
            src = AUTOPILOT_COMPID
        else:
            self.counters["wrong_target"] += 1
            return [(_command_ack(msg, FAILED), AUTOPILOT_COMPID)]
        params = _command_params(msg)
        extra: list[Reply] = []
        try:
            if src == PAYLOAD_COMPID:
                result = self._payload_command(msg.command, params, streams, extra)
            else:
                frame = msg.frame if msg.get_type() == "COMMAND_INT" else None
                result = self._command(msg.command, params, streams, extra, frame)
        except (ValueError, OverflowError):  # NaN or inf where an integer is meant
            result, extra = DENIED, []
        return [(_command_ack(msg, result), src), *extra]

    def _command_for_autopilot(self, cmd: int, target_system: int, target_component: int) -> bool:
        """PX4's ``evaluate_target_ok``: this system id and component 0 or 1; the capability
        and protocol-version requests from any component and to target system 0 too."""
        if cmd in _BROADCAST_COMMANDS:
            return target_system in (0, self.sysid)
        return target_system == self.sysid and target_component in (0, AUTOPILOT_COMPID)

    def _interval_command(self, cmd: int, p: list[float], compid: int, streams: StreamTable,
                          extra: list[Reply]) -> int:
        """SET/GET_MESSAGE_INTERVAL as PX4's: GET answers interval 0 for a message it does not
        stream; SET is FAILED for an unknown message or the autopilot's HEARTBEAT; a NaN
        interval is DENIED and changes nothing."""
        msg_id = int(p[0])
        name = stream_for(msg_id, compid)
        if cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            if name is None or name == "HEARTBEAT":
                return FAILED
            if math.isnan(p[1]):
                return DENIED
            streams.set_interval(name, p[1], self.t)
        interval = 0 if name is None else streams.interval_us(name)
        extra.append((mavlink.MAVLink_message_interval_message(msg_id, interval), compid))
        return ACCEPTED

    def _payload_command(self, cmd: int, p: list[float], streams: StreamTable,
                         extra: list[Reply]) -> int:
        """A command for the payload tracker: its ODOMETRY's interval, or one ODOMETRY now."""
        if cmd in (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL):
            return self._interval_command(cmd, p, PAYLOAD_COMPID, streams, extra)
        if cmd == mavlink.MAV_CMD_REQUEST_MESSAGE and int(p[0]) == mavlink.MAVLINK_MSG_ID_ODOMETRY:
            _, comp, enc = ENCODERS["PAYLOAD_ODOMETRY"]
            extra.append((enc(self.snapshot()), comp))
            return ACCEPTED
        return UNSUPPORTED

    def _command(self, cmd: int, p: list[float], streams: StreamTable,
                 extra: list[Reply], frame: int | None = None) -> int:
        """A command for the autopilot: its MAV_RESULT; replies other than the ACK go to
        ``extra``. ``frame``: COMMAND_INT's (None for COMMAND_LONG)."""
        C = mavlink
        if cmd == C.MAV_CMD_COMPONENT_ARM_DISARM:
            return self._arm_command(p)
        if cmd == C.MAV_CMD_DO_SET_MODE:
            if not int(p[0]) & C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return DENIED
            return self.set_mode(int(p[1]), int(p[2]))
        if cmd == C.MAV_CMD_NAV_TAKEOFF:
            return self.takeoff(p[6])
        if cmd == C.MAV_CMD_NAV_LAND:
            self._enter(LAND)
            return ACCEPTED
        if cmd == C.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self._enter(RTL)
            return ACCEPTED
        if cmd == C.MAV_CMD_NAV_LOITER_UNLIM:
            self._enter(HOLD)
            return ACCEPTED
        if cmd == C.MAV_CMD_DO_REPOSITION:
            return self.reposition(p, frame)
        if cmd == C.MAV_CMD_DO_ORBIT:
            return self.orbit(p, frame)
        if cmd == C.MAV_CMD_INJECT_FAILURE:
            return self.inject_failure(p)
        if cmd == C.MAV_CMD_PREFLIGHT_CALIBRATION:
            return self.calibrate(p)
        if cmd == C.MAV_CMD_MISSION_START:
            return self.set_mode(*MISSION) if self.missions.mission else DENIED
        if cmd == C.MAV_CMD_DO_SET_MISSION_CURRENT:
            return self.set_current_item(int(p[0]))
        if cmd == C.MAV_CMD_DO_FLIGHTTERMINATION:
            if p[0] > 0.5:
                self._terminate()
            return ACCEPTED
        if cmd in (C.MAV_CMD_SET_MESSAGE_INTERVAL, C.MAV_CMD_GET_MESSAGE_INTERVAL):
            return self._interval_command(cmd, p, AUTOPILOT_COMPID, streams, extra)
        requested = _REQUEST_COMMANDS.get(cmd)
        if requested is not None:
            return self._request_message(requested, extra)
        if cmd == C.MAV_CMD_REQUEST_MESSAGE:
            return self._request_message(int(p[0]), extra)
        return UNSUPPORTED

    def _arm_command(self, p: list[float]) -> int:
        """COMPONENT_ARM_DISARM as PX4's commander: param1 rounding to 1 arms, to 0 disarms,
        anything else is UNSUPPORTED (NaN: DENIED); param2 21196 forces."""
        action = _lround(p[0])
        if action not in (0, 1):
            self.say(f"Unsupported ARM_DISARM param: {p[0]:.3f}", mavlink.MAV_SEVERITY_CRITICAL)
            return UNSUPPORTED
        force = p[1] == FORCE_MAGIC
        return self.arm(force) if action == 1 else self.disarm(force)

    def _request_message(self, msg_id: int, extra: list[Reply]) -> int:
        """MAV_CMD_REQUEST_MESSAGE as PX4's: the message once, ACCEPTED; DENIED for a message
        it cannot send."""
        if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            extra.append((autopilot_version(self.sysid), AUTOPILOT_COMPID))
        elif msg_id == MAVLINK_MSG_ID_PROTOCOL_VERSION:
            extra.append((ProtocolVersionMessage(), AUTOPILOT_COMPID))
        else:
            name = stream_for(msg_id, AUTOPILOT_COMPID)
            if name is None:
                return DENIED
            _, comp, enc = ENCODERS[name]
            extra.append((enc(self.snapshot()), comp))
        return ACCEPTED


def _lround(x: float) -> int:
    """C's ``lroundf``: the nearest integer, halves away from zero (ValueError for NaN)."""
    return int(math.copysign(math.floor(abs(x) + 0.5), x))


def _command_params(msg: mavlink.MAVLink_message) -> list[float]:
    """param1..param7 of a COMMAND_LONG, or of a COMMAND_INT (x, y, z as params 5..7)."""
    if msg.get_type() == "COMMAND_INT":
        return [msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z]
    return [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]


def _command_ack(msg: mavlink.MAVLink_message, result: int) -> mavlink.MAVLink_message:
    """COMMAND_ACK of command ``msg`` with ``result``, addressed to its sender."""
    return mavlink.MAVLink_command_ack_message(msg.command, result, 0, 0, msg.get_srcSystem(),
                                               msg.get_srcComponent())
