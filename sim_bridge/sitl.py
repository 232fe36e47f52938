"""The PX4 simulator API: the slung-load plant as the simulator of a real PX4 SITL.

What jMAVSim and Gazebo speak to PX4's ``simulator_mavlink`` module, over MAVLink 2 on TCP:
this module is the **server** (port ``4560 + N`` for instance ``N``); PX4 connects to it.

* Simulator → PX4, every step: HIL_SENSOR (accelerometer, gyro, magnetometer, barometer, with
  the noise and bias of :mod:`sim_bridge.sensors`; ``fields_updated`` = 0x1FFF, ``time_usec`` is
  simulated time). Every 100 ms: HIL_GPS (with GPS error). Every 20 ms: HIL_STATE_QUATERNION
  (ground truth). A HEARTBEAT once a second.
* PX4 → simulator: HIL_ACTUATOR_CONTROLS, ``controls[0..3]`` = motors 1..4 in [0, 1] (PX4
  quad-X order), ``mode`` with MAV_MODE_FLAG_SAFETY_ARMED when armed, ``flags`` bit 0 set when
  PX4 runs in lockstep.
* Lockstep: once PX4 has answered with the lockstep flag, the simulator advances exactly one step
  per HIL_ACTUATOR_CONTROLS and then sends that step's sensors, so HIL_SENSOR's ``time_usec`` is
  PX4's clock. Before that it runs in real time. In lockstep PX4 goes as fast as the simulator
  lets it: the simulator holds each step's sensors back until ``speed_factor`` times the wall
  time passed since lockstep began has caught up with simulated time (1: real time, as Gazebo's
  and jMAVSim's default, so that a companion computer on the wall clock keeps up; 0: as fast as
  PX4 goes).

PX4 knows nothing of the load. Its state goes to the offboard computer on a link of its own
(UDP, to ``LOAD_PORT + N``), as a motion-capture system would send it: after every step an
ODOMETRY of the load (position, NED velocity) from the payload tracker, component
:data:`mavwire.px4.PAYLOAD_COMPID` of the vehicle's system, stamped with PX4's clock, in PX4's
local frame (origin at the vehicle's start position); a HEARTBEAT of the tracker once a second.
"""

from __future__ import annotations

import contextlib
import math
import socket
import time

import numpy as np

from airframe import Airframe
from mavwire.px4 import PAYLOAD_COMPID
from sim_bridge.link import LOCALHOST, Endpoint, mavlink
from sim_bridge.physics import SlungLoadPlant, clamp_motor_commands
from sim_bridge.sensors import SensorModel
from sim_bridge.snapshot import INT16, INT32, Snapshot, saturate
from sim_bridge.telemetry import OdometryFrames, payload_heartbeat

GPS_PERIOD_S = 0.1
STATE_PERIOD_S = 0.02
HEARTBEAT_PERIOD_S = 1.0
LOCKSTEP_FLAG = 1
#: The load link of instance N sends to UDP ``LOAD_PORT + N``: for instances 0..100 clear of every
#: port a PX4 SITL instance uses (offboard 14540+N/14580+N, GCS 14550/18570+N, payload
#: 14030+N/14280+N, gimbal 13030+N/13280+N, SIH display 19410+N/19450+N, simulator 4560+N).
LOAD_PORT = 14700


class SitlSimulator:
    """Serve the PX4 simulator API for one PX4 SITL instance on loopback TCP.

    Parameters
    ----------
    airframe : Airframe
        The vehicle and its load.
    port : int
        TCP port to listen on (0: any free one, see :attr:`port`).
    rate_hz : float
        Simulation step rate = HIL_SENSOR rate, Hz.
    physics_rate_hz : float
        Physics integration rate, Hz.
    options : StartOptions, optional
        Where the vehicle starts (landed or airborne, position, heading) and the steady wind.
    host : str
        Address to listen on.
    sensors : SensorModel, optional
        The sensors' noise and bias (default: :class:`SensorModel` with its defaults, seed 0).
    load_port : int, optional
        UDP port on ``host`` the load's state is sent to; None: no load link.
    sysid : int
        System id of the load link's messages (the vehicle's: PX4's MAV_SYS_ID, N + 1).
    speed_factor : float
        Lockstep: simulated time per wall-clock time at most (0: no limit).
    """

    def __init__(self, airframe: Airframe, *, port: int, rate_hz: float = 250.0,
                 physics_rate_hz: float = 1000.0, options=None, host: str = LOCALHOST,
                 sensors: SensorModel | None = None, load_port: int | None = None,
                 sysid: int = 1, speed_factor: float = 1.0) -> None:
        self.plant = SlungLoadPlant(airframe, physics_rate_hz=physics_rate_hz,
                                    tick=1.0 / rate_hz)
        if options is not None:  # where the vehicle starts (PX4 takes home from its GPS there)
            north, east = options.position
            if options.start == "airborne":
                self.plant.reset_hover((north, east, -options.load_altitude), options.yaw)
            else:
                self.plant.reset_landed((north, east), options.yaw)
        #: the origin of PX4's local frame: where its estimator starts, at the vehicle
        self.origin = self.plant.vehicle_position().tolist()
        self.wind = np.zeros(3) if options is None else np.asarray(options.wind, float)
        self.sensors = sensors or SensorModel()
        self.dt = 1.0 / rate_hz
        self.speed_factor = speed_factor
        self._pace: tuple[float, float] | None = None  # (wall, simulated) time at lockstep start
        self.motors = np.zeros(4)
        self.lockstep = False
        self.steps = 0
        self._next = {"gps": 0.0, "state": 0.0, "hb": 0.0, "load_hb": 0.0}
        self._last_gps = -GPS_PERIOD_S
        self._server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._server.bind((host, port))
        except OSError as exc:
            self._server.close()
            raise OSError(f"simulator: cannot bind TCP {host}:{port} ({exc.strerror})") from None
        self._server.listen(1)
        self.port = self._server.getsockname()[1]
        self.load_link = None
        if load_port is not None:
            self.load_link = Endpoint("load", 0, load_port, sysid, host=host)
            self._load_frames = OdometryFrames(sysid)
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

    def _gps(self, s: Snapshot) -> mavlink.MAVLink_message:
        """HIL_GPS: the true position and velocity with the GPS model's errors."""
        dp, dv = self.sensors.gps(s.t - self._last_gps)
        self._last_gps = s.t
        rep = self.sensors.gps_report
        lat, lon, alt = s.geodetic(np.asarray(s.position) + dp)
        vn, ve, vd = (saturate(v * 100, INT16) for v in np.asarray(s.velocity) + dv)
        cog = int(round(math.degrees(math.atan2(ve, vn)) % 360 * 100)) if vn or ve else 0
        return mavlink.MAVLink_hil_gps_message(
            s.time_usec, rep.fix_type, lat, lon, saturate(alt * 1000, INT32),
            int(round(rep.eph * 100)), int(round(rep.epv * 100)), int(math.hypot(vn, ve)),
            vn, ve, vd, cog, rep.satellites, 0, 0)

    def sensor_messages(self) -> list[mavlink.MAVLink_message]:
        """What is due after the current step.

        Returns
        -------
        list of MAVLink_message
            HIL_SENSOR always; HIL_GPS, HIL_STATE_QUATERNION and HEARTBEAT when their periods
            have come.
        """
        s = self._snapshot()
        alt = s.geodetic(s.position)[2]
        imu = self.sensors.imu(s.specific_force, s.rates, s.quat, alt)
        out: list[mavlink.MAVLink_message] = [mavlink.MAVLink_hil_sensor_message(
            s.time_usec, *imu.accel, *imu.gyro, *imu.mag, imu.pressure_hpa, 0.0,
            imu.pressure_alt, 25.0, 0x1FFF, 0)]
        t = s.t + 1e-9
        if t >= self._next["gps"]:
            self._next["gps"] += GPS_PERIOD_S
            out.append(self._gps(s))
        if t >= self._next["state"]:
            self._next["state"] += STATE_PERIOD_S
            lat, lon, alt = s.geodetic(s.position)
            acc_mg = [saturate(a / 9.80665 * 1000, INT16) for a in s.specific_force]
            v = [saturate(x * 100, INT16) for x in s.velocity]
            out.append(mavlink.MAVLink_hil_state_quaternion_message(
                s.time_usec, [float(q) for q in s.quat], *(float(w) for w in s.rates), lat, lon,
                saturate(alt * 1000, INT32, to_int=int), *v, 0, 0, *acc_mg))
        if t >= self._next["hb"]:
            self._next["hb"] += HEARTBEAT_PERIOD_S
            out.append(mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_GENERIC, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                mavlink.MAV_STATE_ACTIVE, 3))
        return out

    def load_frame(self) -> bytes:
        """The load link's ODOMETRY of the load now, framed (unsigned).

        Returns
        -------
        bytes
            One MAVLink 2 frame: position (m) and velocity (m/s), NED, in PX4's local frame
            (the simulator's, less :attr:`origin`); ``time_usec`` PX4's clock (simulated time).
        """
        s = self.plant.raw_state()
        s[13] -= self.origin[0]
        s[14] -= self.origin[1]
        s[15] -= self.origin[2]
        ep = self.load_link
        return self._load_frames.payload(int(round(self.plant.t * 1e6)), s,
                                         ep.next_seq(PAYLOAD_COMPID))

    def publish_load(self) -> None:
        """Send the load's ODOMETRY, and the tracker's HEARTBEAT when due, on the load link."""
        ep = self.load_link
        if ep is None:
            return
        ep.send_frame(self.load_frame())
        if self.plant.t + 1e-9 >= self._next["load_hb"]:
            self._next["load_hb"] += HEARTBEAT_PERIOD_S
            ep.send(payload_heartbeat(self._snapshot()), PAYLOAD_COMPID)

    def apply_actuators(self, msg: mavlink.MAVLink_message) -> None:
        """Take PX4's HIL_ACTUATOR_CONTROLS: motors when armed, off when not.

        Parameters
        ----------
        msg : MAVLink_message
            HIL_ACTUATOR_CONTROLS: ``controls[0..3]`` normalized motor commands in [0, 1]
            (clamped, NaN to 0), ``mode`` with the armed flag, ``flags`` bit 0 lockstep.
        """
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

    def _advance(self, conn: socket.socket) -> None:
        """One step, then its sensors to PX4 and the load's state to the offboard computer."""
        self.step()
        if self.lockstep and self.speed_factor > 0:
            self._wait_for_wall_clock()
        self._send(conn, self.sensor_messages())
        self.publish_load()

    def _wait_for_wall_clock(self) -> None:
        """Lockstep: sleep until the wall clock, at :attr:`speed_factor`, reaches simulated time
        (after a stall of more than half a second, start counting afresh rather than race)."""
        now = time.monotonic()
        if self._pace is None:
            self._pace = (now, self.plant.t)
        wall0, t0 = self._pace
        ahead = wall0 + (self.plant.t - t0) / self.speed_factor - now
        if ahead > 0:
            time.sleep(ahead)
        elif ahead < -0.5:
            self._pace = (now, self.plant.t)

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
        """Accept PX4, then simulate until it disconnects, ``duration`` passes or ``stop``.

        Parameters
        ----------
        duration : float, optional
            Simulated time to stop at, s; None: no limit.

        Returns
        -------
        int
            Exit status, 0 (a dropped connection ends the run too).
        """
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
                        self._advance(conn)
                if not self.lockstep and time.monotonic() >= next_wall:
                    self._advance(conn)
                    next_wall += self.dt
            return 0
        except (ConnectionError, OSError):
            return 0
        finally:
            if conn is not None:
                conn.close()
            self._server.close()
            if self.load_link is not None:
                self.load_link.close()
