"""The PX4 simulator API: the slung-load plant as the simulator of a real PX4 SITL.

What jMAVSim and Gazebo speak to PX4's ``simulator_mavlink`` module, over MAVLink 2 on TCP:
this module is the **server** (port ``4560 + N`` for instance ``N``); PX4 connects to it.

* Simulator → PX4, every step: HIL_SENSOR (accelerometer, gyro, magnetometer, barometer;
  ``fields_updated`` = 0x1FFF, ``time_usec`` is simulated time). Every 100 ms: HIL_GPS. Every
  20 ms: HIL_STATE_QUATERNION (ground truth). A HEARTBEAT once a second.
* PX4 → simulator: HIL_ACTUATOR_CONTROLS, ``controls[0..3]`` = motors 1..4 in [0, 1] (PX4
  quad-X order), ``mode`` with MAV_MODE_FLAG_SAFETY_ARMED when armed, ``flags`` bit 0 set when
  PX4 runs in lockstep.
* Lockstep: once PX4 has answered with the lockstep flag, the simulator advances exactly one step
  per HIL_ACTUATOR_CONTROLS and then sends that step's sensors, so HIL_SENSOR's ``time_usec`` is
  PX4's clock. Before that it runs in real time.
"""

from __future__ import annotations

import contextlib
import math
import socket
import time

import numpy as np

from airframe import Airframe
from sim_bridge.link import LOCALHOST, mavlink
from sim_bridge.physics import SlungLoadPlant, clamp_motor_commands
from sim_bridge.telemetry import Snapshot, highres_imu

GPS_PERIOD_S = 0.1
STATE_PERIOD_S = 0.02
HEARTBEAT_PERIOD_S = 1.0
LOCKSTEP_FLAG = 1


class SitlSimulator:
    """Serve the PX4 simulator API for one PX4 SITL instance on loopback TCP."""

    def __init__(self, airframe: Airframe, *, port: int, rate_hz: float = 250.0,
                 physics_rate_hz: float = 1000.0, options=None, host: str = LOCALHOST) -> None:
        self.plant = SlungLoadPlant(airframe, physics_rate_hz=physics_rate_hz,
                                    tick=1.0 / rate_hz)
        if options is not None:  # where the vehicle starts (PX4 takes home from its GPS there)
            north, east = options.position
            if options.start == "airborne":
                self.plant.reset_hover((north, east, -options.load_altitude), options.yaw)
            else:
                self.plant.reset_landed((north, east), options.yaw)
        self.wind = np.zeros(3) if options is None else np.asarray(options.wind, float)
        self.dt = 1.0 / rate_hz
        self.motors = np.zeros(4)
        self.lockstep = False
        self.steps = 0
        self._next = {"gps": 0.0, "state": 0.0, "hb": 0.0}
        self._server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._server.bind((host, port))
        except OSError as exc:
            self._server.close()
            raise OSError(f"simulator: cannot bind TCP {host}:{port} ({exc.strerror})") from None
        self._server.listen(1)
        self.port = self._server.getsockname()[1]
        self._mav = mavlink.MAVLink(None, srcSystem=1,
                                    srcComponent=mavlink.MAV_COMP_ID_SYSTEM_CONTROL)
        self._mav.robust_parsing = True
        self.stop = False

    # ------------------------------------------------------------------ messages
    def _snapshot(self) -> Snapshot:
        s = self.plant.state
        return Snapshot(t=s.t, position=s.vehicle_position, velocity=s.vehicle_velocity,
                        quat=s.quaternion, rates=s.body_rates,
                        specific_force=self.plant.specific_force(),
                        load_position=s.load_position, load_velocity=s.load_velocity,
                        armed=False, base_mode=0, custom_mode=0, system_status=0, landed_state=0)

    def sensor_messages(self) -> list[mavlink.MAVLink_message]:
        """What is due after the current step: HIL_SENSOR always, the rest at their periods."""
        s = self._snapshot()
        imu = highres_imu(s)
        out: list[mavlink.MAVLink_message] = [mavlink.MAVLink_hil_sensor_message(
            s.time_usec, imu.xacc, imu.yacc, imu.zacc, imu.xgyro, imu.ygyro, imu.zgyro,
            imu.xmag, imu.ymag, imu.zmag, imu.abs_pressure, 0.0, imu.pressure_alt,
            imu.temperature, 0x1FFF, 0)]
        t = s.t + 1e-9
        if t >= self._next["gps"]:
            self._next["gps"] += GPS_PERIOD_S
            lat, lon, alt = s.geodetic(s.position)
            vn, ve, vd = (int(round(v * 100)) for v in s.velocity)
            cog = int(round(math.degrees(math.atan2(ve, vn)) % 360 * 100)) if vn or ve else 0
            out.append(mavlink.MAVLink_hil_gps_message(
                s.time_usec, 3, lat, lon, int(alt * 1000), 30, 40,
                int(math.hypot(vn, ve)), vn, ve, vd, cog, 12, 0, 0))
        if t >= self._next["state"]:
            self._next["state"] += STATE_PERIOD_S
            lat, lon, alt = s.geodetic(s.position)
            acc_mg = [int(round(a / 9.80665 * 1000)) for a in s.specific_force]
            v = [int(round(x * 100)) for x in s.velocity]
            out.append(mavlink.MAVLink_hil_state_quaternion_message(
                s.time_usec, [float(q) for q in s.quat], *(float(w) for w in s.rates), lat, lon,
                int(alt * 1000), *v, 0, 0, *acc_mg))
        if t >= self._next["hb"]:
            self._next["hb"] += HEARTBEAT_PERIOD_S
            out.append(mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_GENERIC, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                mavlink.MAV_STATE_ACTIVE, 3))
        return out

    def apply_actuators(self, msg: mavlink.MAVLink_message) -> None:
        """Take PX4's HIL_ACTUATOR_CONTROLS: motors when armed, off when not."""
        armed = bool(msg.mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        W, _ = clamp_motor_commands(list(msg.controls[:4]))
        self.motors = W if armed else np.zeros(4)
        self.lockstep = bool(msg.flags & LOCKSTEP_FLAG)

    def step(self) -> None:
        """Advance the plant one step with the latest motor commands."""
        self.plant.step(self.dt, motors=self.motors, d_q=self.wind)
        self.steps += 1

    # ------------------------------------------------------------------ serving
    def _send(self, conn: socket.socket, msgs: list[mavlink.MAVLink_message]) -> None:
        data = b"".join(m.pack(self._mav) for m in msgs)
        self._mav.seq = (self._mav.seq + len(msgs)) % 256
        conn.sendall(data)

    def _actuator_messages(self, conn: socket.socket, timeout: float) -> list:
        conn.settimeout(timeout)
        try:
            data = conn.recv(65536)
        except (TimeoutError, BlockingIOError):
            return []
        if not data:
            raise ConnectionError("PX4 closed the simulator connection")
        msgs = self._mav.parse_buffer(data) or []
        return [m for m in msgs if m.get_type() == "HIL_ACTUATOR_CONTROLS"]

    def serve(self, duration: float | None = None) -> int:
        """Accept PX4, then simulate until it disconnects, ``duration`` passes or ``stop``."""
        self._server.settimeout(0.2)
        conn = None
        try:
            while conn is None and not self.stop:
                with contextlib.suppress(TimeoutError):
                    conn, _ = self._server.accept()
            if conn is None:
                return 0
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._send(conn, self.sensor_messages())
            next_wall = time.monotonic() + self.dt
            while not self.stop and (duration is None or self.plant.t < duration - 1e-9):
                wait = 1.0 if self.lockstep else max(0.0, next_wall - time.monotonic())
                for m in self._actuator_messages(conn, wait):
                    self.apply_actuators(m)
                    if self.lockstep:  # one step per answer, then that step's sensors
                        self.step()
                        self._send(conn, self.sensor_messages())
                if not self.lockstep and time.monotonic() >= next_wall:
                    self.step()
                    self._send(conn, self.sensor_messages())
                    next_wall += self.dt
            return 0
        except (ConnectionError, OSError):
            return 0
        finally:
            if conn is not None:
                conn.close()
            self._server.close()
