"""The PX4 simulator API (``sls sim --sitl``) with a pymavlink client playing PX4 over TCP."""

from __future__ import annotations

import contextlib
import math
import os
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mav  # noqa: E402

from airframe import load_airframe  # noqa: E402
from mavwire.px4 import PAYLOAD_COMPID  # noqa: E402
from sim_bridge.sensors import HOME_FIELD, SensorModel, SensorNoise  # noqa: E402
from sim_bridge.sitl import SitlSimulator  # noqa: E402

ARMED = mav.MAV_MODE_FLAG_SAFETY_ARMED | mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
IDEAL = SensorModel(SensorNoise().scaled(0.0))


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
    """With ideal sensors (noise scale 0) the values are the plant's own."""
    sim = SitlSimulator(load_airframe(), port=0, rate_hz=250.0, sensors=IDEAL, speed_factor=0)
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


# ---------------------------------------------------------------- sensors (sim_bridge.sensors)
LEVEL = (1.0, 0.0, 0.0, 0.0)
AT_REST = (0.0, 0.0, -9.81)


def _samples(model: SensorModel, n: int, quat=LEVEL) -> np.ndarray:
    """``n`` samples at rest, as rows [accel(3), gyro(3), mag(3), pressure hPa]."""
    rows = []
    for _ in range(n):
        s = model.imu(AT_REST, (0.0, 0.0, 0.0), quat, 488.0)
        rows.append([*s.accel, *s.gyro, *s.mag, s.pressure_hpa])
    return np.array(rows)


def test_default_noise_is_never_stale_to_px4() -> None:
    """PX4's sensor validator: stale after more than 100 consecutive samples within 1e-6 of the
    previous one. No channel comes near that; the spread is the documented sigma."""
    x = _samples(SensorModel(seed=3), 2000)
    steady = np.abs(np.diff(x, axis=0)) < 1e-6
    assert not steady.any()
    n = SensorNoise()
    assert x[:, 0:3].std(axis=0) == pytest.approx([n.accel] * 3, rel=0.1)
    assert x[:, 3:6].std(axis=0) == pytest.approx([n.gyro] * 3, rel=0.1)
    assert x[:, 6:9].std(axis=0) == pytest.approx([n.mag] * 3, rel=0.1)
    assert x[:, 9].std() * 100 == pytest.approx(n.baro, rel=0.1)  # hPa -> Pa


def test_sensor_model_is_seeded() -> None:
    a, b, c = (_samples(SensorModel(seed=s), 50) for s in (7, 7, 8))
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)
    biased = SensorModel(seed=7)
    assert np.linalg.norm(biased.accel_bias) > 0 and np.linalg.norm(biased.gyro_bias) > 0
    assert np.array_equal(SensorModel(SensorNoise().scaled(0), seed=7).accel_bias, np.zeros(3))


def test_magnetometer_reads_the_wmm_field_at_home() -> None:
    """Ideal sensors, level: the field's declination, inclination and strength are HOME_FIELD's;
    turned 90 degrees east the magnetic heading is 90 degrees less the declination."""
    ideal = SensorModel(SensorNoise().scaled(0.0))
    mx, my, mz = ideal.imu(AT_REST, (0.0, 0.0, 0.0), LEVEL, 488.0).mag
    assert math.degrees(math.atan2(my, mx)) == pytest.approx(HOME_FIELD.declination_deg)
    assert math.degrees(math.atan2(mz, math.hypot(mx, my))) == pytest.approx(
        HOME_FIELD.inclination_deg)
    assert math.sqrt(mx * mx + my * my + mz * mz) == pytest.approx(HOME_FIELD.strength_gauss)
    east = (math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4))
    mx, my, _ = ideal.imu(AT_REST, (0.0, 0.0, 0.0), east, 488.0).mag
    assert math.degrees(math.atan2(-my, mx)) == pytest.approx(90.0 - HOME_FIELD.declination_deg)
    # close to WMM 2025 at Zurich: about 3.3 deg east, 63.3 deg down, 0.48 G
    assert abs(HOME_FIELD.declination_deg - 3.3) < 0.5
    assert abs(HOME_FIELD.inclination_deg - 63.3) < 0.5
    assert abs(HOME_FIELD.strength_gauss - 0.481) < 0.01


def test_barometer_is_the_standard_atmosphere() -> None:
    ideal = SensorModel(SensorNoise().scaled(0.0)).imu(AT_REST, (0.0, 0.0, 0.0), LEVEL, 488.0)
    assert ideal.pressure_hpa == pytest.approx(956.0, abs=0.1)  # ISA at 488 m
    assert ideal.pressure_alt == pytest.approx(488.0, abs=1e-6)


def test_sensor_noise_scale_is_checked() -> None:
    assert SensorNoise().scaled(2.0).gyro == pytest.approx(2 * SensorNoise().gyro)
    for bad in (-1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="sensor noise scale"):
            SensorNoise().scaled(bad)


def test_gps_fixes_carry_noise_and_px4s_accuracy() -> None:
    """HIL_GPS with the default model: 3-D fix, 10 satellites, eph 0.9 m, epv 1.78 m, and a
    position that wanders by centimetres while the vehicle stands still."""
    sim = SitlSimulator(load_airframe(), port=0, rate_hz=250.0, speed_factor=0)
    thread = threading.Thread(target=sim.serve, daemon=True)
    thread.start()
    try:
        got = _px4_side(sim.port, 1000, 0.0, False)  # 4 s: 40 fixes
    finally:
        sim.stop = True
        thread.join(5)
    fixes = got["HIL_GPS"]
    assert {(m.fix_type, m.satellites_visible, m.eph, m.epv) for m in fixes} == {(3, 10, 90, 178)}
    north = np.array([m.lat for m in fixes]) * 1e-7 * math.pi / 180 * 6371000.0
    up = np.array([m.alt for m in fixes]) * 1e-3
    assert 0.005 < north.std() < 0.1 and 0.005 < up.std() < 0.15
    assert np.abs(up - 488.1).max() < 0.3  # the landed vehicle, 0.1 m above the ground


def test_load_link_sends_the_load_in_px4s_local_frame() -> None:
    """After every step an ODOMETRY of the load from the payload tracker (system id as given,
    PAYLOAD_COMPID) on the load link, stamped with PX4's clock (HIL_SENSOR's time), in PX4's
    local frame: at rest the load lies 0.1 m below the landed vehicle's start; and a HEARTBEAT."""
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(0.5)
    sim = SitlSimulator(load_airframe(), port=0, rate_hz=250.0, sysid=9,
                        load_port=rx.getsockname()[1], speed_factor=0)
    thread = threading.Thread(target=sim.serve, daemon=True)
    thread.start()
    try:
        got = _px4_side(sim.port, 100, 0.0, False)
    finally:
        sim.stop = True
        thread.join(5)
    parser = mav.MAVLink(None)
    odometry, heartbeats = [], []
    with contextlib.suppress(TimeoutError):
        while True:
            for m in parser.parse_buffer(rx.recv(65536)) or []:
                assert (m.get_srcSystem(), m.get_srcComponent()) == (9, PAYLOAD_COMPID)
                (odometry if m.get_type() == "ODOMETRY" else heartbeats).append(m)
    rx.close()
    assert len(odometry) >= 99 and len(heartbeats) == 1
    sensor_times = [m.time_usec for m in got["HIL_SENSOR"]][1:]  # the first: before a step
    assert [o.time_usec for o in odometry][:len(sensor_times)] == sensor_times
    o = odometry[-1]
    assert (o.x, o.y, o.z) == pytest.approx((0.0, 0.0, 0.1), abs=1e-6)
    assert (o.vx, o.vy, o.vz) == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)
    assert o.frame_id == o.child_frame_id == mav.MAV_FRAME_LOCAL_NED
    assert o.estimator_type == mav.MAV_ESTIMATOR_TYPE_MOCAP


def test_lockstep_keeps_to_the_speed_factor() -> None:
    """speed_factor 2: two simulated seconds take a wall-clock second, not less; 0: as fast as
    the other side answers."""
    took = {}
    for speed in (0.0, 2.0):
        sim = SitlSimulator(load_airframe(), port=0, rate_hz=250.0, sensors=IDEAL,
                            speed_factor=speed)
        thread = threading.Thread(target=sim.serve, daemon=True)
        thread.start()
        t0 = time.monotonic()
        try:
            _px4_side(sim.port, 501, 0.0, False)
        finally:
            took[speed] = time.monotonic() - t0
            sim.stop = True
            thread.join(5)
    assert 0.98 < took[2.0] < 3.0
    assert took[0.0] < took[2.0]


@pytest.mark.parametrize("args, message", [
    (["--sensor-noise", "-1"], "--sensor-noise must be >= 0"),
    (["--speed-factor", "nan"], "--speed-factor"),
    (["--load-port", "70000"], "--load-port must be a UDP port"),
])
def test_sitl_options_are_checked(args: list[str], message: str) -> None:
    proc = subprocess.run([sys.executable, "-m", "sim_bridge", "--sitl", *args],
                          capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2
    assert message in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
