"""The clients the conformance flows use, each bounded in time: MAVSDK-Python's gRPC API (3.x, as
``mavsdk<4`` or ``mavsdk-grpc``) with its bundled ``mavsdk_server`` (one server per flow, on a
port of its own) and a pymavlink link that speaks first and keeps what the vehicle sent."""

from __future__ import annotations

import asyncio
import math
import os
import socket
import struct
import time
from collections import Counter
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mav  # noqa: E402

from .targets import Vehicle  # noqa: E402

AUTOPILOT = 1  # the autopilot's component id
CLIENT_SYSID = 245  # what MAVSDK and QGroundControl use


def free_tcp_port() -> int:
    """A TCP port nobody listens on now (for one ``mavsdk_server``)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def first(aiter: AsyncIterator[Any], pred: Callable[[Any], bool] = lambda _: True,
                timeout: float = 20.0) -> Any:
    """The first item of a MAVSDK stream for which ``pred`` holds, within ``timeout`` s."""
    async def run() -> Any:
        async for item in aiter:
            if pred(item):
                return item
        return None

    return await asyncio.wait_for(run(), timeout)


@asynccontextmanager
async def mavsdk_system(vehicle: Vehicle, connect_timeout: float = 30.0):
    """A MAVSDK ``System`` connected to the vehicle's offboard link, its server stopped on exit.

    Parameters
    ----------
    vehicle : Vehicle
        The vehicle.
    connect_timeout : float
        Seconds to wait for the connection.

    Yields
    ------
    System
        The connected system (MAVSDK-Python's gRPC API, :mod:`.grpc_api`).
    """
    from .grpc_api import require

    drone = require().System(port=free_tcp_port())
    try:
        await asyncio.wait_for(drone.connect(system_address=vehicle.mavsdk_url()), 30.0)
        await first(drone.core.connection_state(), lambda s: s.is_connected, connect_timeout)
        yield drone
    finally:
        server = drone._server_process  # MAVSDK kills its server but does not reap it
        drone._stop_mavsdk_server()
        if server is not None:
            server.wait(10)


async def mavsdk_ready(drone: Any, timeout: float = 40.0) -> float:
    """Wait until the vehicle is armable with a global position and home (PX4's pre-arm checks
    passed); the seconds it took."""
    t0 = time.monotonic()
    await first(drone.telemetry.health(), lambda h: h.is_global_position_ok
                and h.is_home_position_ok and h.is_armable, timeout)
    return time.monotonic() - t0


def param_float_to_int(f: float) -> int:
    """An INT32 parameter value carried byte-wise in PARAM_VALUE's float (PX4's encoding)."""
    return struct.unpack("<i", struct.pack("<f", f))[0]


class Link:
    """A pymavlink client on one link of the vehicle that speaks first (a HEARTBEAT) and keeps the
    latest message of each type from the vehicle's autopilot, its STATUSTEXTs, and counts of
    everything (per source component and message type).

    Parameters
    ----------
    vehicle : Vehicle
        The vehicle.
    link : str
        ``"offboard"`` or ``"gcs"``.
    sysid : int
        This client's system id.
    """

    def __init__(self, vehicle: Vehicle, link: str = "offboard",
                 sysid: int = CLIENT_SYSID) -> None:
        self.vehicle = vehicle
        self.sysid = vehicle.sysid
        self.conn = mavutil.mavlink_connection(vehicle.pymavlink_url(link), source_system=sysid,
                                               source_component=mav.MAV_COMP_ID_MISSIONPLANNER)
        self.last: dict[str, Any] = {}
        self.texts: list[str] = []
        self.counts: Counter[tuple[int, str]] = Counter()
        self.received: list[Any] = []  # every message from the vehicle, while :attr:`keep`
        self.keep = False
        self._hb = 0.0
        self.heartbeat()

    def heartbeat(self) -> None:
        """This client's HEARTBEAT (a ground station's)."""
        self.conn.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0,
                                     mav.MAV_STATE_ACTIVE)
        self._hb = time.monotonic()

    def pump(self, timeout: float = 0.1) -> None:
        """Read what arrives for ``timeout`` s (a HEARTBEAT of ours once a second)."""
        end = time.monotonic() + timeout
        while True:
            if time.monotonic() - self._hb >= 1.0:
                self.heartbeat()
            m = self.conn.recv_match(blocking=True, timeout=max(0.0, min(0.1, end -
                                                                           time.monotonic())))
            if m is None:
                if time.monotonic() >= end:
                    return
                continue
            if m.get_srcSystem() != self.sysid or m.get_type() == "BAD_DATA":
                continue
            kind = m.get_type()
            self.counts[(m.get_srcComponent(), kind)] += 1
            if self.keep:
                self.received.append(m)
            if m.get_srcComponent() == AUTOPILOT:
                self.last[kind] = m
                if kind == "STATUSTEXT":
                    self.texts.append(m.text)

    def wait(self, what: str, cond: Callable[[], bool], timeout: float) -> float:
        """Pump until ``cond()``; the seconds it took. Fails naming ``what``."""
        t0 = time.monotonic()
        while not cond():
            if time.monotonic() - t0 > timeout:
                raise AssertionError(f"{self.vehicle.target}: no {what} within {timeout:g} s; "
                                     "it said: " + "; ".join(self.texts[-6:]))
            self.pump(0.05)
        return time.monotonic() - t0

    def wait_message(self, kind: str, timeout: float = 10.0,
                     pred: Callable[[Any], bool] = lambda _: True) -> Any:
        """The next ``kind`` message from the autopilot for which ``pred`` holds."""
        self.last.pop(kind, None)
        self.wait(kind, lambda: kind in self.last and pred(self.last[kind]), timeout)
        return self.last[kind]

    def command(self, cmd: int, *params: float, tries: int = 3) -> int:
        """COMMAND_LONG to the autopilot; its COMMAND_ACK result (-1: none)."""
        p = list(params) + [0.0] * (7 - len(params))
        for attempt in range(tries):
            self.last.pop("COMMAND_ACK", None)
            self.conn.mav.command_long_send(self.sysid, AUTOPILOT, cmd, attempt, *p)
            t0 = time.monotonic()
            while time.monotonic() - t0 < 1.0:
                self.pump(0.05)
                ack = self.last.get("COMMAND_ACK")
                if ack is not None and ack.command == cmd:
                    if ack.result == mav.MAV_RESULT_IN_PROGRESS:
                        continue
                    return ack.result
        return -1

    def set_mode(self, main: int, sub: int = 0) -> int:
        """DO_SET_MODE with a PX4 custom mode; the COMMAND_ACK result."""
        return self.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                            main, sub)

    def param(self, name: str, timeout: float = 3.0) -> float | int | None:
        """A parameter's value by PARAM_REQUEST_READ (an INT32 decoded), or None."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.last.pop("PARAM_VALUE", None)
            self.conn.mav.param_request_read_send(self.sysid, AUTOPILOT, name.encode(), -1)
            t0 = time.monotonic()
            while time.monotonic() - t0 < 0.5:
                self.pump(0.05)
                m = self.last.get("PARAM_VALUE")
                if m is not None and m.param_id == name:
                    if m.param_type == mav.MAV_PARAM_TYPE_REAL32:
                        return m.param_value
                    return param_float_to_int(m.param_value)
        return None

    def set_param(self, name: str, value: float, ptype: int) -> float | None:
        """PARAM_SET (an INT32 encoded byte-wise); the value echoed, or None."""
        wire = value if ptype == mav.MAV_PARAM_TYPE_REAL32 else struct.unpack(
            "<f", struct.pack("<i", int(value)))[0]
        for _ in range(3):
            self.last.pop("PARAM_VALUE", None)
            self.conn.mav.param_set_send(self.sysid, AUTOPILOT, name.encode(), wire, ptype)
            t0 = time.monotonic()
            while time.monotonic() - t0 < 1.0:
                self.pump(0.05)
                m = self.last.get("PARAM_VALUE")
                if m is not None and m.param_id == name:
                    return m.param_value if ptype == mav.MAV_PARAM_TYPE_REAL32 else \
                        param_float_to_int(m.param_value)
        return None

    def prearm_ok(self) -> bool:
        """SYS_STATUS says the pre-arm checks pass, and home is known."""
        s = self.last.get("SYS_STATUS")
        return (s is not None and "HOME_POSITION" in self.last
                and bool(s.onboard_control_sensors_health & mav.MAV_SYS_STATUS_PREARM_CHECK))

    def ready(self, timeout: float = 40.0) -> float:
        """Wait until the vehicle would arm (pre-arm checks, home); the seconds it took."""
        return self.wait("pre-arm checks passed and home", self.prearm_ok, timeout)

    def heartbeat_of_autopilot(self) -> Any:
        """The latest HEARTBEAT of the autopilot (component 1)."""
        return self.last.get("HEARTBEAT")

    def armed(self) -> bool:
        """The autopilot's HEARTBEAT says armed."""
        hb = self.last.get("HEARTBEAT")
        return hb is not None and bool(hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)

    def mode(self) -> tuple[int, int]:
        """The autopilot's PX4 (main, sub) mode from its HEARTBEAT."""
        hb = self.last.get("HEARTBEAT")
        if hb is None:
            return (-1, -1)
        return (hb.custom_mode >> 16) & 0xFF, (hb.custom_mode >> 24) & 0xFF

    def relative_alt(self) -> float:
        """Height above home, m (GLOBAL_POSITION_INT)."""
        g = self.last.get("GLOBAL_POSITION_INT")
        return math.nan if g is None else g.relative_alt * 1e-3

    def local_position(self) -> tuple[float, float, float]:
        """LOCAL_POSITION_NED x, y, z, m."""
        p = self.last.get("LOCAL_POSITION_NED")
        return (math.nan,) * 3 if p is None else (p.x, p.y, p.z)

    def close(self) -> None:
        """Close the socket."""
        self.conn.close()
