"""The emulated PX4 autopilot: modes, arming, commands, offboard rules, failsafe, parameters.

:class:`Autopilot` is the vehicle's flight stack without any networking: :meth:`Autopilot.handle`
takes one received MAVLink message and returns the replies; :meth:`Autopilot.tick` advances the
simulation by one control period (flight controller or offboard motor command → motors →
physics) and runs the state machine; :meth:`Autopilot.snapshot` is what telemetry reports.

It is an emulator, not PX4. PX4 behaviour reproduced (see ``docs/sim.md``): custom modes packed as
``px4_custom_mode.h``, COMMAND_ACK for every command, pre-arm checks with TEMPORARILY_REJECTED,
any mode while disarmed, OFFBOARD armed only with a setpoint newer than ``COM_OF_LOSS_T``,
offboard loss after ``COM_OF_LOSS_T`` → the ``COM_OBL_RC_ACT`` action, automatic take-off,
hold, land (with land detection and disarm after ``COM_DISARM_LAND``), the preflight
auto-disarm, return, DO_REPOSITION, DO_ORBIT in PX4's Orbit mode, the mission protocol and
missions flown in AUTO.MISSION, failure injection, preflight calibration's answers, the log
protocol over its ULog files, and the parameter protocol with PX4's byte-wise integer encoding and
the PX4 parameters common clients read. Its AUTOPILOT_VERSION
claims no PX4 release (``identity``). Its motor-level command is its own convention:
SET_ACTUATOR_CONTROL_TARGET group 0 ``controls[0..3]`` = motor commands W̃1..W̃4 (in MAVLink and
PX4 ≤ 1.13 group 0 is normalized roll, pitch, yaw torque and thrust into PX4's mixer; PX4 ≥ 1.14
has no MAVLink motor path).

Modules, one job each: ``state`` (start options and the state the others share), ``modes``
(mode and arming state machine, offboard entry and loss, failsafe), ``status`` (HEARTBEAT fields,
the telemetry snapshot), ``commands`` (COMMAND_LONG / COMMAND_INT), ``handlers`` (the other
received messages and their dispatch), ``setpoints`` (offboard setpoint messages decoded),
``params`` (parameter table and PARAM_* protocol), ``px4_params`` (PX4's parameters that
clients read), ``mission`` (the mission protocol), ``navigation`` (missions flown, DO_REPOSITION),
``legs`` (a leg to a point; global positions in the local frame), ``orbit`` (DO_ORBIT),
``failures`` (INJECT_FAILURE), ``calibration`` (PREFLIGHT_CALIBRATION), ``logs`` (the log
protocol), ``identity`` (AUTOPILOT_VERSION, PROTOCOL_VERSION), ``tick`` (the control period and
physics), ``vehicle`` (:class:`Autopilot`, the jobs combined over ``state``).
"""

from sim_bridge.autopilot.params import Param, int_to_param_float, param_float_to_int
from sim_bridge.autopilot.replies import Reply
from sim_bridge.autopilot.state import StartOptions
from sim_bridge.autopilot.tick import SimulationDivergedError
from sim_bridge.autopilot.vehicle import Autopilot

__all__ = ["Autopilot", "Param", "Reply", "SimulationDivergedError", "StartOptions",
           "int_to_param_float", "param_float_to_int"]
