"""The PX4 simulator API (``sls sim --sitl``) with a pymavlink client playing PX4 over TCP."""

from __future__ import annotations

import os
import subprocess
import sys
import threading

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mav  # noqa: E402

from airframe import load_airframe  # noqa: E402
from sim_bridge.sitl import SitlSimulator  # noqa: E402

ARMED = mav.MAV_MODE_FLAG_SAFETY_ARMED | mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


def _px4_side(port: int, steps: int, motor: float, armed: bool) -> dict[str, list]:
    """Connect as PX4 does, answer every HIL_SENSOR with HIL_ACTUATOR_CONTROLS (lockstep)."""
    conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=1,
                                      source_component=1)
    got: dict[str, list] = {"HIL_SENSOR": [], "HIL_GPS": [], "HIL_STATE_QUATERNION": []}
    try:
        while len(got["HIL_SENSOR"]) < steps:
            m = conn.recv_match(type=list(got), blocking=True, timeout=5)
            assert m is not None, "simulator went silent"
            got[m.get_type()].append(m)
            if m.get_type() == "HIL_SENSOR":
                conn.mav.hil_actuator_controls_send(
                    m.time_usec, [motor] * 4 + [0.0] * 12, ARMED if armed else 0, 1)
    finally:
        conn.close()
    return got


@pytest.mark.parametrize("armed", [True, False])
def test_lockstep_hil_loop(armed: bool) -> None:
    sim = SitlSimulator(load_airframe(), port=0, rate_hz=250.0)
    thread = threading.Thread(target=sim.serve, daemon=True)
    thread.start()
    try:
        got = _px4_side(sim.port, 300, 0.9, armed)
    finally:
        sim.stop = True
        thread.join(5)
    assert not thread.is_alive()
    stamps = [m.time_usec for m in got["HIL_SENSOR"]]
    assert all(b - a == 4000 for a, b in zip(stamps, stamps[1:]))  # one step per answer
    first = got["HIL_SENSOR"][0]
    assert first.fields_updated == 0x1FFF
    assert first.zacc == pytest.approx(-9.81, abs=0.05)  # at rest on the ground: -g along z
    assert 10 <= len(got["HIL_GPS"]) <= 13 and 55 <= len(got["HIL_STATE_QUATERNION"]) <= 62
    assert got["HIL_GPS"][0].fix_type == 3
    alt0, alt1 = got["HIL_STATE_QUATERNION"][0].alt, got["HIL_STATE_QUATERNION"][-1].alt
    if armed:
        assert alt1 - alt0 > 500  # mm: full-ish throttle lifts the vehicle
    else:
        assert alt1 == alt0  # PX4 disarmed: motors off, the vehicle stays


def test_sitl_cli_binds_the_instance_port_and_stops_on_sigterm() -> None:
    proc = subprocess.Popen([sys.executable, "-m", "sim_bridge", "--sitl", "--instance", "37"],
                            stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stderr.readline()
        assert "tcp 127.0.0.1:4597" in line
    finally:
        proc.terminate()
        assert proc.wait(10) == 0


def test_start_position_and_heading_place_the_vehicle() -> None:
    """--position/--heading under --sitl: the plant starts there, landed or airborne."""
    import math

    from sim_bridge.autopilot import StartOptions

    for start in ("landed", "airborne"):
        opts = StartOptions(start=start, position=(5.0, -3.0), yaw=math.radians(90.0))
        sim = SitlSimulator(load_airframe(), port=0, options=opts)
        try:
            s = sim.plant.state
            assert s.vehicle_position[:2] == pytest.approx([5.0, -3.0])
            w, x, y, z = s.quaternion
            assert math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)) == pytest.approx(
                math.pi / 2)
        finally:
            sim.stop = True
            sim.serve()  # returns at once, closing the listening socket
