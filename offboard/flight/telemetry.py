"""What the client knows of the vehicle and the load: the latest of each received message, from
the autopilot's system only.

**Who is believed.** The autopilot is the system of the first HEARTBEAT with autopilot
``MAV_AUTOPILOT_PX4`` from component :data:`mavwire.px4.AUTOPILOT_COMPID` (1); from then on only
that system is listened to, every other one on the link (a ground station, a second vehicle, a
stray sender) is ignored. Of that system: the vehicle's ODOMETRY, HEARTBEAT, EXTENDED_SYS_STATE,
HOME_POSITION and COMMAND_ACK from component 1, the load's ODOMETRY and COMMAND_ACK from the
payload tracker (:data:`mavwire.px4.PAYLOAD_COMPID`), STATUSTEXT from any component. A
COMMAND_ACK addressed to another system or component is ignored, and a copy of one already
taken (same source, sequence number, command and result: a duplicated datagram) too.

**Clock and ages.** Each ODOMETRY carries the autopilot's time (``time_usec``; simulated time
against a lockstep simulator). :attr:`Telemetry.now` is the newest such time of either source;
each new load sample is one control step. A sample not newer than the latest of its source (a
duplicate, or one overtaken on the way) is dropped. The age of the vehicle's state, of the load's
and of the heartbeat is ``now`` minus the time each was last refreshed
(:meth:`Telemetry.ages`), so ages are counted in the autopilot's clock.

The low-rate messages are also written to the flight log as ``tel`` records.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mavwire.px4 import AUTOPILOT_COMPID, CLIENT_COMPID, MAIN_AUTO, MODE_NAMES, PAYLOAD_COMPID
from offboard.flight.estimation import euler_zyx, rotate
from offboard.flight.link import mavlink
from offboard.flight.log import FlightLog

Vec3 = tuple[float, float, float]
_NAN3: Vec3 = (math.nan, math.nan, math.nan)
_BODY_FRAMES = (mavlink.MAV_FRAME_BODY_FRD, mavlink.MAV_FRAME_BODY_NED)  # velocity to rotate
_PX4 = mavlink.MAV_AUTOPILOT_PX4
_ACK_SOURCES = (AUTOPILOT_COMPID, PAYLOAD_COMPID)
DUPLICATE_ACK_S = 0.5  # wall s within which the same ACK frame again is a copy


@dataclass
class Telemetry:
    """The latest of everything the client listens to (SI units, NED/FRD; vectors as tuples of
    floats); :meth:`update` takes each received message.

    Parameters
    ----------
    log : FlightLog
        Where the low-rate messages are written as ``tel`` records.

    Attributes
    ----------
    t : float
        Time of the latest load sample, s (autopilot clock; NaN before one).
    now : float
        Newest autopilot time of any sample, s.
    ticks : int
        How many times :attr:`now` advanced.
    wake_on_vehicle : bool
        :meth:`update` is True for a vehicle sample that advances :attr:`now`.
    load_samples : int
        Load ODOMETRY samples taken.
    p_load, v_load : tuple of 3 float
        Load position (m) and velocity (m/s), NED.
    t_vehicle : float
        Time of the latest vehicle sample, s (autopilot clock).
    vehicle_samples : int
        Vehicle ODOMETRY samples taken.
    p_vehicle, v_vehicle : tuple of 3 float
        Vehicle position (m) and velocity (m/s), NED (a body-frame velocity is rotated).
    quat : tuple of 4 float
        Vehicle attitude (w, x, y, z), FRD → NED.
    rates : tuple of 3 float
        FRD body rates, rad/s.
    euler : tuple of 3 float
        ZYX Euler angles (φ, θ, ψ) of :attr:`quat`, rad.
    sysid : int
        The autopilot's system (0: not found yet); also ours once connected.
    heartbeat_t : float
        :attr:`now` at the latest autopilot heartbeat, s.
    heartbeats : int
        Autopilot heartbeats taken.
    custom_mode : int
        PX4 custom mode of the latest heartbeat (:meth:`set_custom_mode`).
    mode : tuple of 2 int
        PX4 (main, sub) mode of :attr:`custom_mode`.
    mode_name : str
        Readable flight mode.
    armed : bool
        The latest heartbeat says armed.
    landed_state : int
        MAV_LANDED_STATE of the latest EXTENDED_SYS_STATE.
    home : ndarray, shape (3,), or None
        Home position, m, NED (None before a HOME_POSITION).
    home_amsl : float
        Home altitude above mean sea level, m.
    acks : dict of (int, int) to int
        (command, source component) → MAV_RESULT of its latest COMMAND_ACK.
    statustext : list of str
        Texts of the autopilot, in order.
    """

    log: FlightLog = field(repr=False, compare=False)
    t: float = math.nan  # time of the latest load sample, s (autopilot clock)
    now: float = -math.inf  # newest autopilot time of any sample, s
    ticks: int = 0  # how many times `now` advanced
    wake_on_vehicle: bool = False  # update() is True for a vehicle sample that advances `now`
    load_samples: int = 0
    p_load: Vec3 = _NAN3  # NED, m
    v_load: Vec3 = _NAN3  # NED, m/s
    t_vehicle: float = math.nan
    vehicle_samples: int = 0
    p_vehicle: Vec3 = _NAN3  # NED, m
    v_vehicle: Vec3 = _NAN3  # NED, m/s
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)  # w, x, y, z; FRD -> NED
    rates: Vec3 = (0.0, 0.0, 0.0)  # FRD body rates, rad/s
    euler: Vec3 = (0.0, 0.0, 0.0)  # ZYX Euler angles (phi, theta, psi) of quat, rad
    sysid: int = 0  # the autopilot's system (0: not found yet); also ours once connected
    heartbeat_t: float = math.nan  # `now` at the latest autopilot heartbeat, s
    heartbeats: int = 0
    custom_mode: int = 0  # of the latest heartbeat; set with set_custom_mode
    mode: tuple[int, int] = (0, 0)  # PX4 (main, sub) mode of custom_mode
    mode_name: str = "mode(0, 0)"  # readable flight mode
    armed: bool = False
    landed_state: int = mavlink.MAV_LANDED_STATE_UNDEFINED
    home: np.ndarray | None = None
    home_amsl: float = math.nan
    #: (command, source component) -> MAV_RESULT of its latest COMMAND_ACK
    acks: dict[tuple[int, int], int] = field(default_factory=dict)
    statustext: list[str] = field(default_factory=list)  # texts of the autopilot, in order
    #: (source component, sequence number, command, result, wall time) of the ACKs taken lately
    _recent_acks: list[tuple[int, int, int, int, float]] = field(default_factory=list,
                                                                 repr=False)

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
        """Whether a load sample and a vehicle sample have both arrived.

        Returns
        -------
        bool
            True once both have.
        """
        return self.load_samples > 0 and self.vehicle_samples > 0

    def ages(self) -> tuple[float, float, float]:
        """How old the vehicle's state, the load's state and the heartbeat are.

        Returns
        -------
        tuple of 3 floats
            ``now`` minus the time of the latest vehicle sample, load sample and heartbeat,
            s of the autopilot clock (NaN for one that never came).
        """
        now = self.now
        return now - self.t_vehicle, now - self.t, now - self.heartbeat_t

    def update(self, msg: Any) -> bool:
        """Take one received message (and log it if it is a low-rate one).

        Parameters
        ----------
        msg : pymavlink message or :mod:`mavwire.codec` record
            As :meth:`offboard.flight.link.UdpLink.receive` gives it.

        Returns
        -------
        bool
            True for what the client waits on: a new load sample (one control step), a
            COMMAND_ACK taken, and with :attr:`wake_on_vehicle` a vehicle sample that advances
            :attr:`now`.
        """
        kind, src = msg.get_type(), msg.get_srcComponent()
        if msg.get_srcSystem() != self.sysid:
            if not (self.sysid == 0 and kind == "HEARTBEAT" and src == AUTOPILOT_COMPID
                    and msg.autopilot == _PX4):
                return False  # another system on the link
            self.sysid = msg.get_srcSystem()
        if kind == "ODOMETRY":
            ts = msg.time_usec * 1e-6
            if src == PAYLOAD_COMPID:
                if ts <= self.t:  # an old or repeated sample (False while t is NaN)
                    return False
                self.t, self.p_load, self.v_load = ts, (msg.x, msg.y, msg.z), (msg.vx, msg.vy,
                                                                                msg.vz)
                self.load_samples += 1
                if ts > self.now:
                    self.now = ts
                    self.ticks += 1
                return True
            if src != AUTOPILOT_COMPID or ts <= self.t_vehicle:
                return False
            q = tuple(msg.q)
            vel = (msg.vx, msg.vy, msg.vz)
            if msg.child_frame_id in _BODY_FRAMES:
                vel = rotate(q, vel)
            self.t_vehicle, self.p_vehicle, self.v_vehicle = ts, (msg.x, msg.y, msg.z), vel
            self.quat, self.rates, self.euler = q, (msg.rollspeed, msg.pitchspeed,
                                                    msg.yawspeed), euler_zyx(q)
            self.vehicle_samples += 1
            if ts > self.now:
                self.now = ts
                self.ticks += 1
                return self.wake_on_vehicle
            return False
        if kind == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
            text = text.split("\x00", 1)[0]
            self.statustext.append(text)
            self.log.write("tel", self.t, msg=kind, severity=msg.severity, text=text)
            return False
        if kind == "COMMAND_ACK":
            return src in _ACK_SOURCES and self._take_ack(msg)
        if src != AUTOPILOT_COMPID:
            return False
        t, log = self.t, self.log
        if kind == "HEARTBEAT":
            if msg.autopilot != _PX4:
                return False
            self.heartbeat_t = self.now
            self.heartbeats += 1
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
        return False

    def _take_ack(self, msg: Any) -> bool:
        """A COMMAND_ACK of this system: taken unless it is addressed elsewhere or a copy."""
        target_system = getattr(msg, "target_system", 0)
        target_component = getattr(msg, "target_component", 0)
        if target_system not in (0, self.sysid) or target_component not in (0, CLIENT_COMPID):
            return False
        wall = time.monotonic()
        key = (msg.get_srcComponent(), msg.get_seq(), msg.command, msg.result)
        recent = [r for r in self._recent_acks if wall - r[4] < DUPLICATE_ACK_S]
        if any(r[:4] == key for r in recent):
            return False  # the same frame again (a duplicated datagram)
        recent.append((*key, wall))
        self._recent_acks = recent
        self.acks[(msg.command, key[0])] = msg.result
        self.log.write("tel", self.t, msg="COMMAND_ACK", command=msg.command, result=msg.result,
                       component=key[0])
        return True
