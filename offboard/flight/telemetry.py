"""What the client knows of the vehicle and the load: the latest of each received message.

Per control step the vehicle's ODOMETRY (position, attitude, FRD or NED velocity, body rates;
component :data:`mavwire.px4.AUTOPILOT_COMPID`) and the load's ODOMETRY (position, NED velocity;
the payload tracker, :data:`mavwire.px4.PAYLOAD_COMPID`). The load's sample is the clock: its
``time_usec`` is the autopilot's time, and each new one is one control step. At low rate:
HEARTBEAT (mode, armed), EXTENDED_SYS_STATE (landed state), HOME_POSITION, COMMAND_ACK and
STATUSTEXT, each also written to the flight log as a ``tel`` record.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mavwire.px4 import AUTOPILOT_COMPID, MAIN_AUTO, MODE_NAMES, PAYLOAD_COMPID
from offboard.flight.estimation import euler_zyx, rotate
from offboard.flight.link import mavlink
from offboard.flight.log import FlightLog

Vec3 = tuple[float, float, float]
_NAN3: Vec3 = (math.nan, math.nan, math.nan)
_BODY_FRAMES = (mavlink.MAV_FRAME_BODY_FRD, mavlink.MAV_FRAME_BODY_NED)  # velocity to rotate
_OTHER_CLIENTS = (mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER)  # not the autopilot


@dataclass
class Telemetry:
    """The latest of everything the client listens to (SI units, NED/FRD; vectors as tuples of
    floats); :meth:`update` takes each received message.

    Parameters
    ----------
    log : FlightLog
        Where the low-rate messages are written as ``tel`` records.
    """

    log: FlightLog = field(repr=False, compare=False)
    t: float = math.nan  # time of the latest load sample, s (autopilot clock)
    load_samples: int = 0
    p_load: Vec3 = _NAN3  # NED, m
    v_load: Vec3 = _NAN3  # NED, m/s
    t_vehicle: float = math.nan
    p_vehicle: Vec3 = _NAN3  # NED, m
    v_vehicle: Vec3 = _NAN3  # NED, m/s
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)  # w, x, y, z; FRD -> NED
    rates: Vec3 = (0.0, 0.0, 0.0)  # FRD body rates, rad/s
    euler: Vec3 = (0.0, 0.0, 0.0)  # ZYX Euler angles (phi, theta, psi) of quat, rad
    sysid: int = 0
    autopilot_wall: float = -math.inf  # wall clock of the latest autopilot message, s
    heartbeat_t: float = math.nan  # autopilot clock (latest load sample) at the heartbeat, s
    custom_mode: int = 0  # of the latest heartbeat; set with set_custom_mode
    mode: tuple[int, int] = (0, 0)  # PX4 (main, sub) mode of custom_mode
    mode_name: str = "mode(0, 0)"  # readable flight mode
    armed: bool = False
    landed_state: int = mavlink.MAV_LANDED_STATE_UNDEFINED
    home: np.ndarray | None = None
    home_amsl: float = math.nan
    acks: dict[int, int] = field(default_factory=dict)  # command -> MAV_RESULT
    statustext: list[str] = field(default_factory=list)  # texts of the autopilot, in order

    def set_custom_mode(self, custom_mode: int) -> None:
        """Take a heartbeat's PX4 custom mode, with its (main, sub) mode and name (read on
        every control step, so worked out once here).

        Parameters
        ----------
        custom_mode : int
            HEARTBEAT ``custom_mode``: bits 16–23 main mode, 24–31 sub mode (AUTO only).
        """
        main = (custom_mode >> 16) & 0xFF
        sub = (custom_mode >> 24) & 0xFF if main == MAIN_AUTO else 0
        self.custom_mode, self.mode = custom_mode, (main, sub)
        self.mode_name = MODE_NAMES.get(self.mode, f"mode{self.mode}")

    def has_state(self) -> bool:
        """A load sample and a vehicle sample have both arrived."""
        return self.load_samples > 0 and math.isfinite(self.t_vehicle)

    def update(self, msg: Any) -> bool:
        """Take one received message (and log it if it is a low-rate one).

        Parameters
        ----------
        msg : pymavlink message or :mod:`mavwire.codec` record
            As :meth:`offboard.flight.link.UdpLink.receive` gives it.

        Returns
        -------
        bool
            True for a new load sample (one control step).
        """
        kind, src = msg.get_type(), msg.get_srcComponent()
        t = self.t
        if kind == "ODOMETRY":
            pos = (msg.x, msg.y, msg.z)
            vel = (msg.vx, msg.vy, msg.vz)
            ts = msg.time_usec * 1e-6
            if src == PAYLOAD_COMPID:
                if ts <= t:  # an old or repeated sample (False while t is NaN)
                    return False
                self.t, self.p_load, self.v_load = ts, pos, vel
                self.load_samples += 1
                return True
            if src == AUTOPILOT_COMPID:
                self.autopilot_wall = time.monotonic()
                q = tuple(msg.q)
                if msg.child_frame_id in _BODY_FRAMES:
                    vel = rotate(q, vel)
                rates = (msg.rollspeed, msg.pitchspeed, msg.yawspeed)
                self.t_vehicle, self.p_vehicle, self.v_vehicle = ts, pos, vel
                self.quat, self.rates, self.euler = q, rates, euler_zyx(q)
            return False
        if src != AUTOPILOT_COMPID and kind != "STATUSTEXT":
            return False
        self.autopilot_wall = time.monotonic()
        log = self.log
        if kind == "HEARTBEAT":
            if msg.type in _OTHER_CLIENTS:
                return False
            self.sysid = msg.get_srcSystem()
            self.heartbeat_t = t
            self.set_custom_mode(msg.custom_mode)
            self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            log.write("tel", t, msg=kind, mode=self.mode_name, armed=self.armed,
                      custom_mode=msg.custom_mode, system_status=msg.system_status)
        elif kind == "EXTENDED_SYS_STATE":
            self.landed_state = msg.landed_state
            log.write("tel", t, msg=kind, landed_state=msg.landed_state)
        elif kind == "HOME_POSITION":
            self.home = np.array([msg.x, msg.y, msg.z])
            self.home_amsl = msg.altitude * 1e-3
            log.write("tel", t, msg=kind, p=self.home, altitude=self.home_amsl)
        elif kind == "COMMAND_ACK":
            self.acks[msg.command] = msg.result
            log.write("tel", t, msg=kind, command=msg.command, result=msg.result)
        elif kind == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
            text = text.split("\x00", 1)[0]
            self.statustext.append(text)
            log.write("tel", t, msg=kind, severity=msg.severity, text=text)
        return False
