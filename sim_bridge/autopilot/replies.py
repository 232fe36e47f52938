"""What the autopilot's handlers answer with: (message, source component) pairs and the MAV_RESULT
codes of COMMAND_ACK."""

from __future__ import annotations

from sim_bridge.link import mavlink

Reply = tuple[mavlink.MAVLink_message, int]  # (message, source component)

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
DENIED = mavlink.MAV_RESULT_DENIED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
FAILED = mavlink.MAV_RESULT_FAILED
