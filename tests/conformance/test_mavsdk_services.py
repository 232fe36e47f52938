"""MAVSDK-Python 3.x flows of the services beside flying, run unchanged against the emulator and
a real PX4: an orbit (``action.do_orbit``), failure injection (``failure.inject``) gated by
``SYS_FAILURE_EN``, and a log downloaded (``log_files.get_entries``, ``download_log_file``) that
must be the file on the vehicle's disk byte for byte and open with pyulog. Every wait is bounded.
"""

from __future__ import annotations

import asyncio
import math
import time
from pathlib import Path

import pytest

from .clients import first, mavsdk_ready, mavsdk_system
from .grpc_api import require

sdk = require()
OrbitYawBehavior = sdk.action.OrbitYawBehavior
FailureError, FailureType = sdk.failure.FailureError, sdk.failure.FailureType
FailureUnit = sdk.failure.FailureUnit
FixType, FlightMode = sdk.telemetry.FixType, sdk.telemetry.FlightMode

EARTH_R = 6371000.0


def _run(coro, limit: float):
    return asyncio.run(asyncio.wait_for(coro, limit))


def _ned_of(lat: float, lon: float, lat0: float, lon0: float) -> tuple[float, float]:
    """North and east of ``lat``, ``lon`` from ``lat0``, ``lon0``, m (flat earth)."""
    return (math.radians(lat - lat0) * EARTH_R,
            math.radians(lon - lon0) * EARTH_R * math.cos(math.radians(lat0)))


# ------------------------------------------------------------------ orbit
async def _orbit(v) -> dict[str, object]:
    out: dict[str, object] = {}
    async with mavsdk_system(v) as drone:
        await mavsdk_ready(drone)
        await drone.action.set_takeoff_altitude(3.0)
        await drone.action.arm()
        await drone.action.takeoff()
        await first(drone.telemetry.position(), lambda p: p.relative_altitude_m > 2.7, 30)
        await first(drone.telemetry.flight_mode(), lambda m: m == FlightMode.HOLD, 20)
        p = await first(drone.telemetry.position())
        lat0, lon0 = p.latitude_deg, p.longitude_deg
        clat = lat0 + math.degrees(5.0 / EARTH_R)  # the centre 5 m north
        await drone.action.do_orbit(5.0, 2.0, OrbitYawBehavior.HOLD_FRONT_TO_CIRCLE_CENTER,
                                    clat, lon0, p.absolute_altitude_m)
        out["mode"] = await first(drone.telemetry.flight_mode(),
                                  lambda m: m != FlightMode.HOLD, 5)
        await asyncio.sleep(4.0)  # onto the circle
        radii, angles, yaw_err, t = [], [], [], []
        t0 = time.monotonic()
        while time.monotonic() - t0 < 8.0:
            p = await first(drone.telemetry.position(), timeout=5)
            att = await first(drone.telemetry.attitude_euler(), timeout=5)
            n, e = _ned_of(p.latitude_deg, p.longitude_deg, clat, lon0)
            ang = math.atan2(e, n)
            radii.append(math.hypot(n, e))
            angles.append(ang)
            t.append(time.monotonic())
            yaw_err.append(abs(math.degrees(math.remainder(
                math.radians(att.yaw_deg) - (ang + math.pi), 2 * math.pi))))
            await asyncio.sleep(0.25)
        turned = sum(math.remainder(b - a, 2 * math.pi) for a, b in zip(angles, angles[1:]))
        out["radius"] = (min(radii), sum(radii) / len(radii), max(radii))
        out["speed"] = turned / (t[-1] - t[0]) * out["radius"][1]
        out["yaw_err"] = (sum(yaw_err) / len(yaw_err), max(yaw_err))
    return out


def test_orbit(vehicle, record) -> None:
    """Take off to 3 m, orbit a centre 5 m north at 5 m and 2 m/s facing the centre: the mode
    reported, the radius, the speed round the circle (clockwise for a positive radius) and the
    heading's error from the centre's direction."""
    out = _run(_orbit(vehicle), 120)
    rmin, rmean, rmax = out["radius"]
    record("orbit (MAVSDK do_orbit 5 m, 2 m/s, front to centre)",
           f"mode {out['mode'].name}; radius {rmin:.1f}-{rmax:.1f} m (mean {rmean:.2f}); "
           f"{out['speed']:.2f} m/s clockwise; heading off the centre {out['yaw_err'][0]:.0f} "
           f"deg mean, {out['yaw_err'][1]:.0f} max")
    assert out["mode"] == FlightMode.POSCTL  # MAVSDK's name for PX4's Position sub mode Orbit
    assert rmin > 4.0 and rmax < 6.5
    assert 1.0 < out["speed"] < 2.6
    assert out["yaw_err"][0] < 25.0


# ------------------------------------------------------------------ failures and logs
async def _inject(drone, unit: FailureUnit, kind: FailureType) -> str:
    try:
        await asyncio.wait_for(drone.failure.inject(unit, kind, 0), 10)
        return "accepted"
    except FailureError as exc:
        return exc._result.result.name


async def _services(v, tmp: Path, folder: Path) -> dict[str, object]:
    out: dict[str, object] = {}
    async with mavsdk_system(v) as drone:
        await mavsdk_ready(drone)
        out["gps off"] = await _inject(drone, FailureUnit.SENSOR_GPS, FailureType.OFF)
        gps = await first(drone.telemetry.gps_info(), lambda g: g.fix_type == FixType.NO_GPS
                          or g.fix_type == FixType.NO_FIX, 5)
        out["fix with gps off"] = gps.fix_type.name
        out["gps ok"] = await _inject(drone, FailureUnit.SENSOR_GPS, FailureType.OK)
        gps = await first(drone.telemetry.gps_info(), lambda g: g.fix_type == FixType.FIX_3D, 10)
        out["fix after"] = gps.fix_type.name
        out["optical flow off"] = await _inject(drone, FailureUnit.SENSOR_OPTICAL_FLOW,
                                                FailureType.OFF)
        # MAVSDK keeps the value of SYS_FAILURE_EN it read and refuses on its own (DISABLED)
        # after it saw 0; the vehicle's DENIED shows only before: this goes last
        await drone.param.set_param_int("SYS_FAILURE_EN", 0)
        await asyncio.sleep(1.0)  # PX4's commander takes a changed parameter a moment later
        out["gps off, SYS_FAILURE_EN 0"] = await _inject(drone, FailureUnit.SENSOR_GPS,
                                                         FailureType.OFF)
        await mavsdk_ready(drone)
        # one short armed period: a log file of its own
        await drone.action.arm()
        await asyncio.sleep(1.5)
        await drone.action.disarm()
        await first(drone.telemetry.armed(), lambda a: not a, 5)
        await asyncio.sleep(1.0)
        entries = await asyncio.wait_for(drone.log_files.get_entries(), 40)
        out["entries"] = [(e.id, e.size_bytes) for e in entries]
        entry = entries[0]  # the newest, on both
        path = tmp / "downloaded.ulg"
        t0 = time.monotonic()

        async def download() -> float:
            progress = 0.0
            async for p in drone.log_files.download_log_file(entry, str(path)):
                progress = p.progress
            return progress

        out["progress"] = await asyncio.wait_for(download(), 60)
        out["download_s"] = time.monotonic() - t0
    out["size"] = entry.size_bytes
    got = path.read_bytes()
    out["identical"] = any(f.stat().st_size == len(got) and f.read_bytes() == got
                           for f in folder.rglob("*.ulg"))
    return out


@pytest.mark.emulator_options("--log-dir", "{tmp}/logs")
def test_failure_injection_and_log_download(vehicle, record, tmp_path) -> None:
    """``failure.inject``: GPS off and back, optical flow unsupported, refused with
    SYS_FAILURE_EN 0 (pymavlink's flow has the vehicle's DENIED); then arm, disarm and download
    the newest log: byte for byte the file on the vehicle's disk, readable by
    pyulog."""
    pyulog = pytest.importorskip("pyulog")
    folder = tmp_path / ("px4/log" if vehicle.target == "px4" else "logs")
    out = _run(_services(vehicle, tmp_path, folder), 200)
    failures = {k: out[k] for k in ("gps off", "fix with gps off", "gps ok", "fix after",
                                    "optical flow off", "gps off, SYS_FAILURE_EN 0")}
    record("failure injection (MAVSDK failure.inject)",
           ", ".join(f"{k}: {v}" for k, v in failures.items()))
    ulog = pyulog.ULog(str(tmp_path / "downloaded.ulg"))
    record("log download (MAVSDK log_files)",
           f"{len(out['entries'])} entries {out['entries']}; newest {out['size']} B in "
           f"{out['download_s']:.1f} s ({out['size'] / 1024 / out['download_s']:.0f} KiB/s); "
           f"as on disk: {out['identical']}; pyulog: {len(ulog.data_list)} topics")
    assert failures["gps off, SYS_FAILURE_EN 0"] in ("DENIED", "DISABLED")
    assert failures["gps off"] == failures["gps ok"] == "accepted"
    assert failures["fix after"] == "FIX_3D"
    assert failures["optical flow off"] == "UNSUPPORTED"
    assert len(out["entries"]) >= 1 and out["progress"] > 0.5  # its last report may be < 1
    assert out["identical"]
    assert len(ulog.data_list) > 0
