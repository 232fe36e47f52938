"""The MAVLink parameter protocol from the client's side: read parameters by name, set one and
check that it took."""

from __future__ import annotations

import time
from collections.abc import Iterable
from typing import TYPE_CHECKING

import numpy as np

from mavwire.px4 import AUTOPILOT_COMPID
from offboard.flight.companion import FlightError
from offboard.flight.link import mavlink

if TYPE_CHECKING:
    from offboard.flight.companion import Companion

PARAM_TIMEOUT_S = 3.0  # wall s for the parameters to come


def read_params(client: Companion, names: Iterable[str],
                timeout: float = PARAM_TIMEOUT_S) -> dict[str, float]:
    """Read parameters from the autopilot (PARAM_REQUEST_READ by name, repeated for the
    missing ones); what it does not have is left out.

    Parameters
    ----------
    client : Companion
        Connected (its target system known); what else arrives meanwhile goes to its
        telemetry.
    names : iterable of str
        Parameter names.
    timeout : float
        Wall-clock seconds in all.

    Returns
    -------
    dict of str to float
        The values that came (an INT32 parameter as its integer value).
    """
    wanted = list(dict.fromkeys(names))
    got: dict[str, float] = {}
    deadline = time.monotonic() + timeout
    tries = 0
    while time.monotonic() < deadline and len(got) < len(wanted) and tries < 3:
        tries += 1
        for name in wanted:
            if name not in got:
                client.send(mavlink.MAVLink_param_request_read_message(
                    client.target_system, AUTOPILOT_COMPID, name.encode(), -1))
        quiet = time.monotonic() + min(0.5, max(0.0, deadline - time.monotonic()))
        while time.monotonic() < quiet and len(got) < len(wanted):
            for m in client.link.receive(0.02):
                if m.get_type() == "PARAM_VALUE" and m.get_srcSystem() == client.target_system:
                    name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode()
                    name = name.split("\x00", 1)[0]
                    if name in wanted:
                        got[name] = _param_number(m)
                        quiet = time.monotonic() + 0.3
                else:
                    client.tel.update(m)
    return got


def set_param(client: Companion, name: str, value: float,
              timeout: float = PARAM_TIMEOUT_S) -> None:
    """Set a REAL32 parameter of the autopilot (PARAM_SET) and check it took the value.

    Parameters
    ----------
    client : Companion
        Connected.
    name : str
        Parameter name.
    value : float
        New value.
    timeout : float
        Wall-clock seconds for the check.

    Raises
    ------
    FlightError
        When the autopilot does not report the new value.
    """
    client.send(mavlink.MAVLink_param_set_message(
        client.target_system, AUTOPILOT_COMPID, name.encode(), float(value),
        mavlink.MAV_PARAM_TYPE_REAL32), param=name, value=float(value))
    got = read_params(client, [name], timeout).get(name)
    if got is None or abs(got - value) > 1e-6 * max(1.0, abs(value)):
        raise FlightError(f"the autopilot did not take {name} = {value:g} (it reports {got})")


def _param_number(m: mavlink.MAVLink_param_value_message) -> float:
    """A PARAM_VALUE's value: PX4 sends integers bit for bit in the float (as QGroundControl
    reads them)."""
    if m.param_type in (mavlink.MAV_PARAM_TYPE_INT32, mavlink.MAV_PARAM_TYPE_UINT32,
                        mavlink.MAV_PARAM_TYPE_INT8, mavlink.MAV_PARAM_TYPE_UINT8,
                        mavlink.MAV_PARAM_TYPE_INT16, mavlink.MAV_PARAM_TYPE_UINT16):
        return float(np.frombuffer(np.float32(m.param_value).tobytes(), dtype=np.int32)[0])
    return float(m.param_value)
