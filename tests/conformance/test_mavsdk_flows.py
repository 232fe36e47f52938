"""MAVSDK-Python 3.x flows in the manner of its examples, run unchanged against the emulator and a
real PX4: telemetry (GPS included), parameters, mission and geofence transfer, take-off, goto,
hold, a mission flown, return to launch, the offboard family and landing. Every wait is bounded;
each flow ends its ``mavsdk_server``.
"""

from __future__ import annotations

import asyncio
import math

import pytest

from .clients import first, mavsdk_ready, mavsdk_system
from .grpc_api import require

sdk = require()
ActionError = sdk.action.ActionError
FenceType, GeofenceData = sdk.geofence.FenceType, sdk.geofence.GeofenceData
Point, Polygon = sdk.geofence.Point, sdk.geofence.Polygon
MissionItem, MissionPlan = sdk.mission.MissionItem, sdk.mission.MissionPlan
Attitude, PositionNedYaw = sdk.offboard.Attitude, sdk.offboard.PositionNedYaw
VelocityBodyYawspeed, VelocityNedYaw = (sdk.offboard.VelocityBodyYawspeed,
                                        sdk.offboard.VelocityNedYaw)
ParamError = sdk.param.ParamError
FixType, FlightMode = sdk.telemetry.FixType, sdk.telemetry.FlightMode
LandedState = sdk.telemetry.LandedState

EARTH_R = 6371000.0

# what common clients read, with PX4 1.18 SITL's values (read from PX4 with PARAM_REQUEST_READ);
# the emulator's own choices, stated in docs/conformance.md, are the second value
FLOAT_PARAMS = {"RTL_RETURN_ALT": 30.0, "MPC_XY_CRUISE": 5.0, "NAV_ACC_RAD": 10.0,
                "MIS_TAKEOFF_ALT": 2.5, "COM_OF_LOSS_T": 1.0, "MPC_LAND_SPEED": 0.7,
                "RTL_DESCEND_ALT": 10.0, "COM_DISARM_LAND": 2.0}
INT_PARAMS = {"NAV_DLL_ACT": 0, "COM_RC_IN_MODE": 1, "COM_ARM_WO_GPS": 1, "GF_ACTION": 2,
              "NAV_RCL_ACT": 2, "RTL_TYPE": 0}
#: differences that stay (parameter: (PX4's, the emulator's)); why: docs/conformance.md
PARAM_DIFFERENCES = {"SYS_AUTOSTART": (10040, 4001), "COM_OBL_RC_ACT": (0, 4)}


def _run(coro, limit: float):
    return asyncio.run(asyncio.wait_for(coro, limit))


def _offset(lat: float, lon: float, north: float, east: float) -> tuple[float, float]:
    """The latitude and longitude ``north``, ``east`` metres from ``lat``, ``lon``."""
    return (lat + math.degrees(north / EARTH_R),
            lon + math.degrees(east / (EARTH_R * math.cos(math.radians(lat)))))


def _distance(lat0: float, lon0: float, lat1: float, lon1: float) -> float:
    """Horizontal distance between two nearby points, m."""
    dn = math.radians(lat1 - lat0) * EARTH_R
    de = math.radians(lon1 - lon0) * EARTH_R * math.cos(math.radians(lat0))
    return math.hypot(dn, de)


def _waypoint(lat: float, lon: float, alt: float) -> MissionItem:
    nan = math.nan
    return MissionItem(lat, lon, alt, nan, True, nan, nan, MissionItem.CameraAction.NONE, nan,
                       nan, 1.0, nan, nan, MissionItem.VehicleAction.NONE)


async def _param_or_error(get, name: str):
    try:
        return await get(name)
    except ParamError as exc:
        return f"error {exc._result.result.name}"


# ------------------------------------------------------------------ on the ground
async def _ground(v) -> dict[str, object]:
    out: dict[str, object] = {}
    async with mavsdk_system(v) as drone:
        out["ready_s"] = await mavsdk_ready(drone)
        out["gps"] = await first(drone.telemetry.gps_info(), timeout=10)
        out["position"] = await first(drone.telemetry.position(), timeout=10)
        out["battery"] = await first(drone.telemetry.battery(), timeout=10)
        out["mode"] = await first(drone.telemetry.flight_mode(), timeout=10)
        out["landed"] = await first(drone.telemetry.landed_state(), timeout=10)
        home = out["home"] = await first(drone.telemetry.home(), timeout=10)
        params = out["params"] = {}
        for name in [*FLOAT_PARAMS, "MPC_THR_HOVER"]:
            params[name] = await _param_or_error(drone.param.get_param_float, name)
        for name in [*INT_PARAMS, *PARAM_DIFFERENCES]:
            params[name] = await _param_or_error(drone.param.get_param_int, name)
        out["wrong_type"] = await _param_or_error(drone.param.get_param_int, "MPC_XY_CRUISE")
        await drone.param.set_param_float("MPC_XY_CRUISE", 4.0)
        out["set_back"] = await drone.param.get_param_float("MPC_XY_CRUISE")
        out["rtl_alt"] = await drone.action.get_return_to_launch_altitude()
        out["takeoff_alt"] = await drone.action.get_takeoff_altitude()
        # mission transfer: upload, download, clear
        lat, lon = home.latitude_deg, home.longitude_deg
        items = [_waypoint(*_offset(lat, lon, n, e), 4.0) for n, e in ((5, 0), (5, 5), (0, 5))]
        await drone.mission.upload_mission(MissionPlan(items))
        back = await drone.mission.download_mission()
        out["mission_back"] = [(round(i.latitude_deg, 6), round(i.longitude_deg, 6),
                                round(i.relative_altitude_m, 2)) for i in back.mission_items]
        out["mission_sent"] = [(round(i.latitude_deg, 6), round(i.longitude_deg, 6),
                                round(i.relative_altitude_m, 2)) for i in items]
        await drone.mission.clear_mission()
        out["mission_cleared"] = len((await drone.mission.download_mission()).mission_items)
        # geofence transfer
        corners = [Point(*_offset(lat, lon, n, e)) for n, e in
                   ((-50, -50), (50, -50), (50, 50), (-50, 50))]
        await drone.geofence.upload_geofence(
            GeofenceData([Polygon(corners, FenceType.INCLUSION)], []))
        out["fence_back"] = len((await drone.geofence.download_geofence()).polygons)
        await drone.geofence.clear_geofence()
    return out


def test_telemetry_parameters_mission_and_fence_transfer(vehicle, record) -> None:
    """On the ground: GPS, position, battery, mode, landed state, home; the parameters common
    clients read; mission upload / download / clear; geofence upload / download / clear."""
    out = _run(_ground(vehicle), 120)
    gps, pos, bat = out["gps"], out["position"], out["battery"]
    record("telemetry", f"ready {out['ready_s']:.1f} s; GPS {gps.fix_type.name}, "
           f"{gps.num_satellites} satellites; battery {bat.remaining_percent:.0f} %; mode "
           f"{out['mode'].name}; {out['landed'].name}")
    assert gps.fix_type in (FixType.FIX_3D, FixType.FIX_DGPS, FixType.RTK_FIXED)
    assert gps.num_satellites >= 6
    assert _distance(pos.latitude_deg, pos.longitude_deg, out["home"].latitude_deg,
                     out["home"].longitude_deg) < 1.0
    assert abs(pos.relative_altitude_m) < 0.5
    assert 0 < bat.remaining_percent <= 100 and bat.voltage_v > 10
    assert out["mode"] == FlightMode.HOLD and out["landed"] == LandedState.ON_GROUND

    params = out["params"]
    record("parameters", ", ".join(f"{k} {v:g}" if not isinstance(v, str) else f"{k} {v}"
                                   for k, v in params.items())
           + f"; int read of a float: {out['wrong_type']}; set MPC_XY_CRUISE 4 -> "
           f"{out['set_back']:g}")
    for name, value in {**FLOAT_PARAMS, **INT_PARAMS}.items():
        assert params[name] == pytest.approx(value), name
    for name, values in PARAM_DIFFERENCES.items():
        assert params[name] == values[0 if vehicle.target == "px4" else 1], name
    assert 0.05 < params["MPC_THR_HOVER"] < 0.95
    assert out["wrong_type"].startswith("error")
    assert out["set_back"] == pytest.approx(4.0)
    assert out["rtl_alt"] == pytest.approx(30.0) and out["takeoff_alt"] == pytest.approx(2.5)

    record("mission transfer", f"{len(out['mission_back'])} items back, as sent: "
           f"{out['mission_back'] == out['mission_sent']}; after clear: "
           f"{out['mission_cleared']}")
    assert out["mission_back"] == out["mission_sent"]
    assert out["mission_cleared"] == 0
    record("geofence transfer", f"{out['fence_back']} polygon back")
    assert out["fence_back"] == 1


# ------------------------------------------------------------------ a flight
async def _flight(v) -> dict[str, object]:
    out: dict[str, object] = {}
    async with mavsdk_system(v) as drone:
        await mavsdk_ready(drone)
        home = await first(drone.telemetry.home(), timeout=10)
        lat, lon, amsl = home.latitude_deg, home.longitude_deg, home.absolute_altitude_m
        items = [_waypoint(*_offset(lat, lon, n, e), 4.0) for n, e in ((0, 4), (4, 4), (4, 0))]
        await drone.mission.upload_mission(MissionPlan(items))
        await drone.mission.set_return_to_launch_after_mission(False)
        await drone.action.set_takeoff_altitude(3.0)
        await drone.action.arm()
        await drone.action.takeoff()
        await first(drone.telemetry.in_air(), bool, 15)
        p = await first(drone.telemetry.position(), lambda p: p.relative_altitude_m > 2.7, 30)
        out["takeoff_alt"] = p.relative_altitude_m
        out["after_takeoff"] = await first(drone.telemetry.flight_mode(),
                                           lambda m: m == FlightMode.HOLD, 20)
        # goto (DO_REPOSITION)
        goal = _offset(lat, lon, -4.0, 0.0)
        await drone.action.goto_location(*goal, amsl + 3.5, 0.0)
        p = await first(drone.telemetry.position(), lambda p: _distance(
            p.latitude_deg, p.longitude_deg, *goal) < 0.8 and abs(p.relative_altitude_m - 3.5)
            < 0.5, 30)
        out["goto_error"] = _distance(p.latitude_deg, p.longitude_deg, *goal)
        await first(drone.telemetry.velocity_ned(), lambda v: math.hypot(
            v.north_m_s, v.east_m_s) < 0.3, 15)  # arrived and stopped
        out["goto_mode"] = await first(drone.telemetry.flight_mode(), timeout=5)
        # hold
        await drone.action.hold()
        out["hold_mode"] = await first(drone.telemetry.flight_mode(),
                                       lambda m: m == FlightMode.HOLD, 10)
        p0 = await first(drone.telemetry.position())
        await asyncio.sleep(2.0)
        p1 = await first(drone.telemetry.position())
        out["hold_drift"] = _distance(p0.latitude_deg, p0.longitude_deg, p1.latitude_deg,
                                      p1.longitude_deg)
        # the mission, then return to launch
        await drone.mission.start_mission()
        out["mission_mode"] = await first(drone.telemetry.flight_mode(),
                                          lambda m: m == FlightMode.MISSION, 10)
        progress = await first(drone.mission.mission_progress(),
                               lambda m: m.current == m.total and m.total > 0, 60)
        out["mission_progress"] = (progress.current, progress.total)
        out["after_mission"] = await first(drone.telemetry.flight_mode(), timeout=5)
        await drone.action.return_to_launch()
        out["rtl_mode"] = await first(drone.telemetry.flight_mode(),
                                      lambda m: m == FlightMode.RETURN_TO_LAUNCH, 10)
        await first(drone.telemetry.armed(), lambda a: not a, 60)
        p = await first(drone.telemetry.position())
        out["landed_from_home"] = _distance(p.latitude_deg, p.longitude_deg, lat, lon)
        out["landed"] = await first(drone.telemetry.landed_state(), timeout=5)
    return out


@pytest.mark.slow
def test_takeoff_goto_hold_mission_and_return(vehicle, record) -> None:
    """Take off to 3 m, goto 4 m south, hold, fly a three-waypoint mission, return to launch,
    land and disarm at home (the shape of MAVSDK's takeoff_and_land, goto and mission
    examples)."""
    out = _run(_flight(vehicle), 200)
    record("takeoff", f"{out['takeoff_alt']:.2f} m, then {out['after_takeoff'].name}")
    record("goto", f"within {out['goto_error']:.2f} m in {out['goto_mode'].name}")
    record("hold", f"{out['hold_mode'].name}, drift {out['hold_drift']:.2f} m in 2 s")
    record("mission flown", f"progress {out['mission_progress']}, mode "
           f"{out['mission_mode'].name}, then {out['after_mission'].name}")
    record("return to launch", f"{out['rtl_mode'].name}; landed "
           f"{out['landed_from_home']:.2f} m from home, {out['landed'].name}")
    assert out["hold_drift"] < 1.0
    assert out["mission_progress"][0] == out["mission_progress"][1] == 3
    assert out["landed_from_home"] < 1.5
    assert out["landed"] == LandedState.ON_GROUND


# ------------------------------------------------------------------ offboard
async def _offboard(v) -> dict[str, object]:
    out: dict[str, object] = {}
    async with mavsdk_system(v) as drone:
        await mavsdk_ready(drone)
        hover = await drone.param.get_param_float("MPC_THR_HOVER")
        await drone.action.arm()
        off = drone.offboard

        async def ned() -> tuple[float, float, float]:
            pv = await first(drone.telemetry.position_velocity_ned(), timeout=5)
            return pv.position.north_m, pv.position.east_m, pv.position.down_m

        async def until(cond, timeout: float) -> bool:
            async def loop() -> None:
                while not cond(await ned()):
                    await asyncio.sleep(0.1)
            try:
                await asyncio.wait_for(loop(), timeout)
                return True
            except asyncio.TimeoutError:
                return False

        # as MAVSDK's examples: one setpoint, then start at once (on the ground)
        await off.set_position_ned(PositionNedYaw(0.0, 0.0, 0.0, 0.0))
        try:
            await off.start()
            out["start"] = "accepted"
        except Exception as exc:  # OffboardError: the mode change was refused
            out["start"] = f"refused: {exc}"
            await drone.action.disarm()
            return out
        out["mode"] = await first(drone.telemetry.flight_mode(),
                                  lambda m: m == FlightMode.OFFBOARD, 5)
        await off.set_position_ned(PositionNedYaw(0.0, 0.0, -3.0, 0.0))
        out["position_ned"] = await until(lambda p: p[2] < -2.6, 20)
        x0 = (await ned())[1]
        await off.set_velocity_ned(VelocityNedYaw(0.0, 1.0, 0.0, 0.0))
        await asyncio.sleep(2.5)
        out["velocity_ned_east_m"] = (await ned())[1] - x0
        n0 = (await ned())[0]
        await off.set_velocity_body(VelocityBodyYawspeed(1.0, 0.0, 0.0, 0.0))
        await asyncio.sleep(2.5)
        out["velocity_body_north_m"] = (await ned())[0] - n0
        await off.set_position_velocity_ned(PositionNedYaw(0.0, 0.0, -3.0, 0.0),
                                            VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        out["position_velocity"] = await until(lambda p: math.hypot(p[0], p[1]) < 0.5, 20)
        await off.set_attitude(Attitude(8.0, 0.0, 0.0, hover))
        await asyncio.sleep(1.0)
        att = await first(drone.telemetry.attitude_euler(), timeout=5)
        out["attitude_roll_deg"] = att.roll_deg
        await off.set_position_ned(PositionNedYaw(*(await ned())[:2], -3.0, 0.0))
        await asyncio.sleep(1.0)
        await off.stop()
        out["after_stop"] = await first(drone.telemetry.flight_mode(),
                                        lambda m: m != FlightMode.OFFBOARD, 5)
        await drone.action.land()
        await first(drone.telemetry.armed(), lambda a: not a, 40)
        out["landed"] = await first(drone.telemetry.landed_state(), timeout=5)
    return out


@pytest.mark.slow
def test_offboard_family_then_land(vehicle, record) -> None:
    """Offboard started right after the first setpoint (as MAVSDK's examples), then position
    NED, velocity NED, velocity body, position and velocity, attitude; stop, land, disarm."""
    try:
        out = _run(_offboard(vehicle), 150)
    except ActionError as exc:
        pytest.fail(f"{vehicle.target}: {exc}")
    record("offboard start after one setpoint", out["start"])
    assert out["start"] == "accepted"
    record("offboard position NED", f"3 m reached: {out['position_ned']}")
    record("offboard velocity NED", f"1 m/s east for 2.5 s: {out['velocity_ned_east_m']:.2f} m")
    record("offboard velocity body", f"1 m/s forward for 2.5 s: "
           f"{out['velocity_body_north_m']:.2f} m north")
    record("offboard position and velocity", f"back over home: {out['position_velocity']}")
    record("offboard attitude", f"roll 8 deg: {out['attitude_roll_deg']:.1f} deg after 1 s")
    record("land", f"after stop {out['after_stop'].name}; {out['landed'].name}")
    assert out["position_ned"] and out["position_velocity"]
    assert 1.0 < out["velocity_ned_east_m"] < 3.5
    assert 1.0 < out["velocity_body_north_m"] < 3.5
    assert 4.0 < out["attitude_roll_deg"] < 12.0
    assert out["after_stop"] == FlightMode.HOLD
    assert out["landed"] == LandedState.ON_GROUND
