"""A real MAVSDK-Python client (its gRPC API, ``mavsdk_grpc`` or ``mavsdk`` below 4, with its
bundled mavsdk_server) flies ``sls sim``.

It connects as to PX4 SITL (``udpin://`` on the port the emulator sends to), reads position,
attitude, armed state and flight mode, arms, starts offboard with ``set_actuator_control``
(which MAVSDK sends as SET_ACTUATOR_CONTROL_TARGET, group 0, at 20 Hz) and stops it. The
emulator runs in real time; its wall-clock timeouts only end a test that would otherwise hang.
"""

from __future__ import annotations

import asyncio
import math
import socket
import subprocess
import sys

import pytest
from conformance.grpc_api import require
from conftest import stop_process

api = require()  # mavsdk_grpc, else mavsdk below 4; without either this module is skipped
System, FlightMode, offboard = api.System, api.telemetry.FlightMode, api.offboard


def _free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def _first(aiter, pred=lambda _: True, timeout: float = 30.0):
    async def run():
        async for item in aiter:
            if pred(item):
                return item
        return None

    return await asyncio.wait_for(run(), timeout)


async def _fly(client_port: int, grpc_port: int) -> dict[str, object]:
    drone = System(port=grpc_port)
    await drone.connect(system_address=f"udpin://127.0.0.1:{client_port}")
    out: dict[str, object] = {}
    try:
        await _first(drone.core.connection_state(), lambda s: s.is_connected, 60.0)
        out["position"] = await _first(drone.telemetry.position())
        out["attitude"] = await _first(drone.telemetry.attitude_euler())
        out["armed_before"] = await _first(drone.telemetry.armed())
        out["mode_before"] = await _first(drone.telemetry.flight_mode())
        await drone.action.arm()
        out["armed"] = await _first(drone.telemetry.armed(), bool)
        idle = offboard.ActuatorControl([offboard.ActuatorControlGroup([0.2] * 4 + [0.0] * 4),
                                         offboard.ActuatorControlGroup([math.nan] * 8)])
        await drone.offboard.set_actuator_control(idle)
        # PX4's rule: a setpoint newer than COM_OF_LOSS_T when OFFBOARD is asked for; a busy
        # machine's emulator may lag the wall clock, so ask again until it accepts
        await asyncio.sleep(1.3)
        for attempt in range(40):
            try:
                await drone.offboard.start()
                break
            except offboard.OffboardError:
                if attempt == 39:
                    raise
                await asyncio.sleep(0.5)
        out["mode_offboard"] = await _first(drone.telemetry.flight_mode(),
                                            lambda m: m == FlightMode.OFFBOARD)
        await drone.offboard.stop()
        out["mode_after"] = await _first(drone.telemetry.flight_mode(),
                                         lambda m: m == FlightMode.HOLD)
        await drone.action.disarm()
        out["disarmed"] = await _first(drone.telemetry.armed(), lambda a: not a)
    finally:
        server = drone._server_process  # MAVSDK kills its server but does not reap it
        drone._stop_mavsdk_server()
        if server is not None:
            server.wait(10)
    return out


@pytest.mark.slow
def test_mavsdk_client_reads_arms_and_runs_actuator_offboard() -> None:
    client_port, sim_port = _free_port(socket.SOCK_DGRAM), _free_port(socket.SOCK_DGRAM)
    grpc_port = _free_port(socket.SOCK_STREAM)
    proc = subprocess.Popen(
        [sys.executable, "-m", "sim_bridge", "--no-gcs", "--quiet", "--offboard-port",
         str(sim_port), "--offboard-remote", str(client_port)],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        out = asyncio.run(asyncio.wait_for(_fly(client_port, grpc_port), 240))
        assert proc.poll() is None, "emulator exited"
    finally:
        stop_process(proc)
    pos = out["position"]
    assert pos.latitude_deg == pytest.approx(47.397742, abs=1e-5)
    assert pos.relative_altitude_m == pytest.approx(0.0, abs=0.05)
    att = out["attitude"]
    assert abs(att.roll_deg) < 1 and abs(att.pitch_deg) < 1
    assert out["armed_before"] is False and out["mode_before"] == FlightMode.HOLD
    assert out["armed"] is True
    assert out["mode_offboard"] == FlightMode.OFFBOARD
    assert out["mode_after"] == FlightMode.HOLD
    assert out["disarmed"] is False
