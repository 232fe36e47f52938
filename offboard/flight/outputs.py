"""Output stages: how a guidance's command reaches the vehicle, each a small class with a
``send(command)`` that refuses what must not be sent (:class:`~offboard.flight.client.FlightError`).

:class:`ActuatorOutput` sends motor commands W̃ as SET_ACTUATOR_CONTROL_TARGET, group 0,
``controls[0..3]`` = W̃1..4 in PX4 motor order. That is the emulated autopilot's own motor-level
convention, not what the message means elsewhere: in MAVLink and in PX4 ≤ 1.13, group 0 carries
normalized roll, pitch and yaw torque and thrust into PX4's mixer, so motor values reach the
motors unchanged only through a pass-through mixer; PX4 ≥ 1.14 has no motor-level MAVLink path
at all (motor offboard there is uXRCE-DDS ActuatorMotors). For such a vehicle this is the one
class to replace.

:class:`PositionTargetOutput` sends a vehicle setpoint as SET_POSITION_TARGET_LOCAL_NED, flown
by the autopilot's own position controller (any PX4 version).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Protocol

import numpy as np

from mavwire.codec import record_type
from mavwire.px4 import AUTOPILOT_COMPID
from offboard.flight.companion import SETPOINT_SIZE, FlightError
from offboard.flight.link import mavlink

if TYPE_CHECKING:
    from offboard.flight.client import MavlinkClient

_ActuatorTarget = record_type(mavlink.MAVLink_set_actuator_control_target_message)
_MOTOR_GROUP = 0  # group_mlx
_UNUSED_CONTROLS = (0.0,) * 4  # controls[4..7]
_ROUNDING = 1e-6  # how far outside [0, 1] a motor command may be and still be clipped
_PVA_YAW = 0b0000_1000_0000_0000  # type_mask: position, velocity, acceleration, yaw; no yaw rate


class OutputStage(Protocol):
    """How a command reaches the vehicle."""

    def send(self, command: np.ndarray) -> None:
        """Send one command.

        Parameters
        ----------
        command : ndarray
            The command, in the stage's form (e.g. motor commands W̃ (4,), a setpoint (10,)).

        Raises
        ------
        FlightError
            The command cannot be sent (e.g. it is not finite).
        """


class ActuatorOutput:
    """Motor commands W̃ (4,) in [0, 1], PX4 motor order → SET_ACTUATOR_CONTROL_TARGET group 0,
    in the emulated autopilot's convention (see the module docstring).

    Non-finite commands are refused (:class:`FlightError`); rounding just outside [0, 1] is
    clipped.

    Parameters
    ----------
    client : MavlinkClient
        The link, clock and target system the commands go out with.
    """

    name = "SET_ACTUATOR_CONTROL_TARGET"

    def __init__(self, client: MavlinkClient) -> None:
        self.client = client

    def send(self, command: Sequence[float] | np.ndarray) -> None:
        """Send W̃.

        Parameters
        ----------
        command : list of 4 floats or array-like (4,)
            W̃1..4, normalized motor commands in [0, 1] (the mixer's list is taken as is).

        Raises
        ------
        FlightError
            When a value is not a finite number within rounding of [0, 1].
        """
        if type(command) is list and len(command) == 4:
            W = command
        else:
            W = np.asarray(command, dtype=float).reshape(4).tolist()
        try:
            ok = math.isfinite(sum(W)) and min(W) >= -_ROUNDING and max(W) <= 1 + _ROUNDING
        except TypeError:  # not numbers
            ok = False
        if not ok:
            raise FlightError(f"refusing to send motor commands {W}")
        if min(W) < 0.0 or max(W) > 1.0:
            W = [min(max(w, 0.0), 1.0) for w in W]
        c = self.client
        c.link.send(_ActuatorTarget(c.time_usec(), _MOTOR_GROUP, c.target_system,
                                    AUTOPILOT_COMPID, (*W, *_UNUSED_CONTROLS)))


class PositionTargetOutput:
    """Vehicle setpoint → SET_POSITION_TARGET_LOCAL_NED (PX4's own cascaded controller flies it).

    Parameters
    ----------
    client : MavlinkClient
        The link the setpoints go out on.
    """

    name = "SET_POSITION_TARGET_LOCAL_NED"

    def __init__(self, client: MavlinkClient) -> None:
        self.client = client

    def send(self, command: np.ndarray) -> None:
        """Send a setpoint.

        Parameters
        ----------
        command : array-like (10,)
            [position (3) m, velocity (3) m/s, acceleration (3) m/s², yaw rad], NED (the layout
            of :meth:`MavlinkClient.position_target`).

        Raises
        ------
        FlightError
            When a value is not finite.
        """
        s = np.asarray(command, dtype=float).reshape(SETPOINT_SIZE)
        if not np.all(np.isfinite(s)):
            raise FlightError(f"refusing to send a non-finite setpoint {s}")
        self.client.position_target(s, _PVA_YAW)
