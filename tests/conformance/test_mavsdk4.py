"""MAVSDK 4.x, the native binding (``mavsdk`` >= 4: the C++ library through ctypes, no
``mavsdk_server``), in the manner of its takeoff-and-land example, against the emulator and a
real PX4. The test extra installs it (``mavsdk>=4``, beside ``mavsdk-grpc`` for the gRPC API);
skipped with one line where ``mavsdk`` is not 4.x or not installed."""

from __future__ import annotations

import asyncio

import pytest

# 3.x has no such module
pytest.importorskip("mavsdk.asyncio", reason="mavsdk 4.x (the native binding) is not installed")

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402

from .clients import first  # noqa: E402


async def _takeoff_and_land(v) -> dict[str, object]:
    out: dict[str, object] = {}
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as sdk:
        await sdk.add_any_connection(f"udpout://127.0.0.1:{v.port()}")
        system = await sdk.first_autopilot(timeout_s=20.0)
        assert system is not None, "no autopilot found"
        action, telemetry = ActionAsync(system), TelemetryAsync(system)
        await first(telemetry.subscribe_health(), lambda h: h.is_global_position_ok
                    and h.is_home_position_ok and h.is_armable, 40)
        await action.set_takeoff_altitude(3.0)
        await action.arm()
        await action.takeoff()
        p = await first(telemetry.subscribe_position(), lambda p: p.relative_altitude_m > 2.7, 30)
        out["altitude"] = p.relative_altitude_m
        await asyncio.sleep(2.0)
        await action.land()
        await first(telemetry.subscribe_in_air(), lambda a: not a, 40)
        await first(telemetry.subscribe_armed(), lambda a: not a, 20)
        out["landed"] = (await telemetry.landed_state()).name
    return out


def test_takeoff_and_land_mavsdk4(vehicle, record) -> None:
    """Arm, take off to 3 m, land, disarmed, with MAVSDK 4.x."""
    out = asyncio.run(asyncio.wait_for(_takeoff_and_land(vehicle), 150))
    record("take-off and land (MAVSDK 4.x native)",
           f"{out['altitude']:.2f} m reached; landed, disarmed: {out['landed']}")
    assert out["altitude"] > 2.7 and out["landed"] == "ON_GROUND"
