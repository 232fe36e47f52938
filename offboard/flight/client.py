"""The offboard MAVLink client (pymavlink): link, telemetry, commands, output stages, flight plan.

The client is a companion computer (HEARTBEAT as ``MAV_TYPE_ONBOARD_CONTROLLER``, component
``MAV_COMP_ID_ONBOARD_COMPUTER``) on one UDP link to a PX4 autopilot or the emulated one. It
needs per control step: the vehicle's ODOMETRY (position, attitude, FRD velocity and body rates)
from the autopilot and the load's ODOMETRY (position, NED velocity) from the payload tracker
(component :data:`PAYLOAD_COMPID`); it asks for both at the control rate and turns the other
high-rate streams of its link off.

The loop is driven by the load samples: each new sample (its ``time_usec`` is the clock) gives
one control step and one command. Against a lockstep simulator each command advances simulated
time by one tick, so the same loop runs as fast as both sides compute; against a real-time
autopilot it runs at the telemetry rate.

:meth:`MavlinkClient.fly` is the flight plan: arm, take off (the load lifts off the ground),
stream the guidance's commands for :data:`PRESTREAM_S`, OFFBOARD, the guidance for its duration,
LAND, wait for the landed state, disarm. The link watchdog aborts to the autopilot's LAND when
its heartbeat is lost (:data:`HEARTBEAT_TIMEOUT_S`), the state goes stale
(:data:`STALE_S`), or the autopilot leaves OFFBOARD.

Output stages (how a command reaches the vehicle) are small swappable classes with a
``send(command)``: :class:`ActuatorOutput` (motor commands W̃ as SET_ACTUATOR_CONTROL_TARGET
group 0, the emulator's and PX4 ≤ 1.13's motor-level path; PX4 ≥ 1.14 needs uXRCE-DDS
ActuatorMotors instead) and :class:`PositionTargetOutput` (SET_POSITION_TARGET_LOCAL_NED).
"""

from __future__ import annotations

import math
import os
import select
import socket
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from mavwire.codec import Codec, record_type  # noqa: E402
from mavwire.px4 import (  # noqa: E402
    AUTOPILOT_COMPID,
    CLIENT_COMPID,
    MAIN_AUTO,
    MAIN_OFFBOARD,
    MODE_NAMES,
    PAYLOAD_COMPID,
    SUB_TAKEOFF,
)
from mavwire.spin import spin  # noqa: E402
from offboard.flight.estimation import Estimate, estimate_from_euler, euler_zyx, rotate  # noqa: E402
from offboard.flight.log import FlightLog  # noqa: E402
from offboard.flight.tlog import Tlog  # noqa: E402

HEARTBEAT_TIMEOUT_S = 3.0  # s without an autopilot heartbeat (autopilot clock), or without
#                            any autopilot message (wall clock): link lost
STALE_S = 0.5  # wall clock without a new load sample: state stale
RESEND_S = 0.05  # wall clock: repeat the last command when no sample came (lost datagram)
COMMAND_TIMEOUT_S = 0.5  # wall clock per COMMAND_LONG attempt
COMMAND_TRIES = 3
ARM_TRIES, ARM_RETRY_S = 20, 0.25  # arming retried while pre-arm checks fail (autopilot clock)
MODE_LAG_S = 0.3  # simulated s after the OFFBOARD ACK before a heartbeat must show it
PRESTREAM_S = 1.2  # simulated s of setpoints before OFFBOARD (PX4 needs > 2 Hz for 1 s)
TAKEOFF_TIMEOUT_S = 30.0  # simulated s
LAND_TIMEOUT_S = 40.0  # simulated s
SETTLE_SPEED = 0.15  # m/s: load counts as settled after take-off below this speed
SETTLE_S = 1.0  # ... for this long (simulated s)

_UNUSED_CONTROLS = (0.0,) * 4  # controls[4..7] of SET_ACTUATOR_CONTROL_TARGET
#: What goes over the link every control step, framed by :mod:`mavwire.codec` (the rest by
#: pymavlink); ODOMETRY's covariances, which the estimate does not use, are left undecoded (the tlog
#: has the whole frames).
_CODEC = Codec([mavlink.MAVLink_odometry_message,
                mavlink.MAVLink_set_actuator_control_target_message,
                mavlink.MAVLink_set_position_target_local_ned_message],
               skip={mavlink.MAVLink_odometry_message: ("pose_covariance",
                                                        "velocity_covariance")})
_ActuatorTarget = record_type(mavlink.MAVLink_set_actuator_control_target_message)
_Odometry = record_type(mavlink.MAVLink_odometry_message)  # what _CODEC decodes it to
_IGNORE_ALL = 0x0DFF  # SET_POSITION_TARGET type_mask: no setpoint at all (a pure tick)
_PVA_YAW = 0b0000_1000_0000_0000  # position, velocity, acceleration, yaw; ignore yaw rate


class FlightError(RuntimeError):
    """The flight could not go on (link lost, stale state, command refused, unsafe command)."""


def parse_url(url: str) -> tuple[str, str, int]:
    """(mode, host, port) of ``udpin:HOST:PORT`` / ``udpin://HOST:PORT`` / ``udp://HOST:PORT``
    (listen, as MAVSDK's ``udp://``) or ``udpout:HOST:PORT`` / ``udpout://`` (send first)."""
    scheme, sep, rest = url.partition(":")
    rest = rest[2:] if rest.startswith("//") else rest
    host, _, port_s = rest.rpartition(":")
    modes = {"udpin": "in", "udp": "in", "udpout": "out"}
    if not sep or scheme not in modes or not port_s.isdigit() or not 0 < int(port_s) < 65536:
        raise ValueError(f"bad --connect URL {url!r}: expected udpin://HOST:PORT or "
                         "udpout://HOST:PORT")
    return modes[scheme], host or "0.0.0.0", int(port_s)


class UdpLink:
    """One UDP MAVLink 2 link: binds ``bind`` and sends to ``remote`` (or, listening, to the
    latest sender). Each datagram is parsed on its own. The per-step messages are framed by
    :mod:`mavwire.codec`, everything else by pymavlink."""

    def __init__(self, bind: tuple[str, int], remote: tuple[str, int] | None,
                 sysid: int = 1) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        try:
            self.sock.bind(bind)
        except OSError as exc:
            self.sock.close()
            raise OSError(f"cannot bind UDP {bind[0]}:{bind[1]} ({exc.strerror})") from None
        self.sock.setblocking(False)
        self._poller = select.poll()
        self._poller.register(self.sock, select.POLLIN)
        self.remote = remote
        self._follow = remote is None
        self.spin_s = 0.0  # see wait()
        self.tlog: Tlog | None = None  # where every valid frame received and sent goes
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=CLIENT_COMPID)
        self.mav.robust_parsing = True
        self._rx = mavlink.MAVLink(None)
        self._rx.robust_parsing = True

    @classmethod
    def from_url(cls, url: str) -> UdpLink:
        """A link for a ``--connect`` URL (see :func:`parse_url`)."""
        mode, host, port = parse_url(url)
        if mode == "in":
            return cls((host, port), None)
        return cls(("0.0.0.0", 0), (host, port))

    @property
    def port(self) -> int:
        """The local UDP port."""
        return int(self.sock.getsockname()[1])

    def send(self, msg: Any) -> None:
        """Encode and send a pymavlink message or a mavwire.codec record (dropped while no peer is
        known)."""
        if self.remote is None:
            return
        mav = self.mav
        buf = _CODEC.pack(msg, mav)
        mav.seq = (mav.seq + 1) & 0xFF
        try:  # noqa: SIM105 (per cycle: cheaper than contextlib.suppress)
            self.sock.sendto(buf, self.remote)
        except OSError:  # peer gone or buffer full: UDP drops it
            pass
        if self.tlog is not None:
            self.tlog.frame(buf)

    def wait(self, timeout: float) -> bool:
        """Block until a datagram is waiting or ``timeout`` s (wall) have passed; True if one
        is. With :attr:`spin_s` > 0 it first polls without sleeping for up to that long
        (:func:`mavwire.spin.spin`)."""
        poll = self._poller.poll
        if self.spin_s > 0.0:
            if spin(poll, min(self.spin_s, timeout)):
                return True
            timeout -= self.spin_s
        return bool(poll(max(0.0, timeout) * 1e3))

    def receive(self, timeout: float) -> list[mavlink.MAVLink_message]:
        """The valid messages of the next datagram to arrive within ``timeout`` s (wall), empty
        when none did. One datagram at a time: the caller acts on each as it comes (the vehicle's
        sample while the load's is on its way) and stops reading once it has what it waits for."""
        if not self.wait(timeout):
            return []
        try:
            data, addr = self.sock.recvfrom(65535)
        except OSError:  # a spurious wake-up, or an ICMP error of an earlier send
            return []
        good = self._parse(data)
        if good and self._follow:
            self.remote = addr
        return good

    def _parse(self, data: bytes) -> list[mavlink.MAVLink_message]:
        """The valid messages of one datagram. A datagram of whole MAVLink 2 frames (what PX4
        and the emulator send) is cut at the frame lengths and each frame decoded (the
        per-step types by :mod:`mavwire.codec` as named-tuple records, the others by pymavlink);
        anything else goes through pymavlink's byte-stream parser."""
        p = self._rx
        fast = _CODEC.decode if p.signing.secret_key is None else None  # pymavlink verifies
        if fast is not None:
            m = fast(data)  # a datagram of one frame of a per-step type (a sample, as it comes)
            if m is not None:
                if self.tlog is not None:
                    self.tlog.frame(data)
                return [m]
        frames = _frames(data)
        if frames is None:
            p.buf, p.buf_index = bytearray(), 0
            p.expected_length = mavlink.HEADER_LEN_V1 + 2
            try:
                msgs = p.parse_buffer(data) or []
            except mavlink.MAVError:
                return []
            good = [m for m in msgs
                    if m.get_type() != "BAD_DATA" and not isinstance(m, mavlink.MAVLink_unknown)]
            if self.tlog is not None:
                for m in good:
                    self.tlog.frame(m.get_msgbuf())
            return good
        good, spans = [], []
        for span in frames:
            frame = data[span[0]:span[1]]
            m = fast(frame) if fast is not None else None
            if m is None:
                try:
                    m = p.decode(bytearray(frame))
                except mavlink.MAVError:
                    continue
                if isinstance(m, mavlink.MAVLink_unknown):
                    continue
            good.append(m)
            spans.append(span)
        if self.tlog is not None:
            self.tlog.frames(data, spans)
        return good

    def close(self) -> None:
        """Release the socket."""
        self.sock.close()


_V2, _V2_OVERHEAD = mavlink.PROTOCOL_MARKER_V2, mavlink.HEADER_LEN_V2 + 2
_SIGNED, _SIGNATURE = mavlink.MAVLINK_IFLAG_SIGNED, mavlink.MAVLINK_SIGNATURE_BLOCK_LEN


def _frames(data: bytes) -> list[tuple[int, int]] | None:
    """(start, end) of each frame when ``data`` is whole MAVLink 2 frames back to back, by
    their length fields; None otherwise (MAVLink 1, a torn frame, garbage)."""
    out = []
    i, n = 0, len(data)
    while i < n:
        if n - i < _V2_OVERHEAD or data[i] != _V2 or data[i + 2] & ~_SIGNED:
            return None
        end = i + _V2_OVERHEAD + data[i + 1] + (_SIGNATURE if data[i + 2] else 0)
        if end > n:
            return None
        out.append((i, end))
        i = end
    return out


Vec3 = tuple[float, float, float]
_NAN3: Vec3 = (math.nan, math.nan, math.nan)


@dataclass
class Telemetry:
    """The latest of everything the client listens to (SI units, NED/FRD; vectors as tuples of
    floats)."""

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
    acks: dict[int, int] = field(default_factory=dict)

    def set_custom_mode(self, custom_mode: int) -> None:
        """Take a heartbeat's PX4 custom mode, with its (main, sub) mode and name (read on
        every control step, so worked out once here)."""
        main = (custom_mode >> 16) & 0xFF
        sub = (custom_mode >> 24) & 0xFF if main == MAIN_AUTO else 0
        self.custom_mode, self.mode = custom_mode, (main, sub)
        self.mode_name = MODE_NAMES.get(self.mode, f"mode{self.mode}")

    def has_state(self) -> bool:
        """A load sample and a vehicle sample have both arrived."""
        return self.load_samples > 0 and math.isfinite(self.t_vehicle)


class OutputStage(Protocol):
    """How a command reaches the vehicle."""

    def send(self, command: np.ndarray) -> None: ...


class ActuatorOutput:
    """Motor commands W̃ (4,) in [0, 1], PX4 motor order → SET_ACTUATOR_CONTROL_TARGET group 0.

    Non-finite commands are refused (:class:`FlightError`); rounding just outside [0, 1] is
    clipped. This is the one piece to swap for PX4 ≥ 1.14 (uXRCE-DDS ActuatorMotors).
    """

    name = "SET_ACTUATOR_CONTROL_TARGET"

    def __init__(self, client: MavlinkClient) -> None:
        self.client = client

    def send(self, command: Sequence[float] | np.ndarray) -> None:
        """Send W̃ (4,): a list of 4 floats (the mixer's) or any array-like of 4 numbers."""
        if type(command) is list and len(command) == 4:
            W = command
        else:
            W = np.asarray(command, dtype=float).reshape(4).tolist()
        try:
            ok = math.isfinite(sum(W)) and min(W) >= -1e-6 and max(W) <= 1 + 1e-6
        except TypeError:  # not numbers
            ok = False
        if not ok:
            raise FlightError(f"refusing to send motor commands {W}")
        if min(W) < 0.0 or max(W) > 1.0:
            W = [min(max(w, 0.0), 1.0) for w in W]
        c = self.client
        c.link.send(_ActuatorTarget(c.time_usec(), 0, c.target_system, AUTOPILOT_COMPID,
                                    (*W, *_UNUSED_CONTROLS)))


class PositionTargetOutput:
    """Vehicle setpoint (10,) = [position (3) m, velocity (3) m/s, acceleration (3) m/s², yaw
    rad], NED → SET_POSITION_TARGET_LOCAL_NED (PX4's own cascaded controller flies it)."""

    name = "SET_POSITION_TARGET_LOCAL_NED"

    def __init__(self, client: MavlinkClient) -> None:
        self.client = client

    def send(self, command: np.ndarray) -> None:
        """Send the setpoint (10,)."""
        s = np.asarray(command, dtype=float).reshape(10)
        if not np.all(np.isfinite(s)):
            raise FlightError(f"refusing to send a non-finite setpoint {s}")
        self.client.position_target(s, _PVA_YAW)


class Guidance(Protocol):
    """What the flight plan flies: a reference of ``duration`` s after OFFBOARD entry."""

    duration: float
    output: OutputStage

    def start(self, est: Estimate) -> None:
        """Fix the reference from the state when the pre-stream begins."""

    def step(self, tau: float, est: Estimate) -> Any:
        """One control step at reference time ``tau`` (s since OFFBOARD; 0 while
        pre-streaming): the command for ``output`` (nothing more, it goes out at once)."""

    def record(self) -> dict:
        """What to log of the latest step, worked out after its command was sent: ``err``
        (m) and ``ref`` (4,) at least."""

    def prepare(self, tau: float) -> None:
        """Work for the step expected at reference time ``tau`` that needs no measurement
        (the reference itself), done while the autopilot computes the next sample."""


Progress = Callable[[float, str, dict], None]


class MavlinkClient:
    """The companion computer on one link (see the module docstring)."""

    def __init__(self, link: UdpLink, log: FlightLog, cable_length: float,
                 rate_hz: float = 250.0) -> None:
        self.link = link
        self.log = log
        self.L = float(cable_length)
        self.rate_hz = float(rate_hz)
        self.tel = Telemetry()
        self.target_system = 1
        self._last_hb_sent = -math.inf
        self._resend: Callable[[], None] | None = None
        self.statustext: list[str] = []
        self.phase = "connect"
        link.tlog = log.tlog

    # ------------------------------------------------------------------ wire
    def time_usec(self) -> int:
        """The autopilot clock of the latest sample, µs (0 before any)."""
        t = self.tel.t
        return int(round(t * 1e6)) if math.isfinite(t) else 0

    def send(self, msg: mavlink.MAVLink_message, **logged: object) -> None:
        """Send ``msg`` (its frame goes into the tlog) and, when ``logged`` fields are given,
        a ``cmd`` record of them into the JSON-lines log."""
        self.link.send(msg)
        if logged:
            self.log.write("cmd", self.tel.t, msg=msg.get_type(), **logged)

    def heartbeat(self) -> None:
        """Our HEARTBEAT (1 Hz wall clock, as a companion computer)."""
        now = time.monotonic()
        if now - self._last_hb_sent >= 1.0:
            self._last_hb_sent = now
            self.link.send(mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                mavlink.MAV_STATE_ACTIVE, 3))

    def position_target(self, s: np.ndarray, type_mask: int) -> None:
        """SET_POSITION_TARGET_LOCAL_NED from [p (3), v (3), a (3), yaw] (10,)."""
        self.send(mavlink.MAVLink_set_position_target_local_ned_message(
            int(self.time_usec() // 1000) & 0xFFFFFFFF, self.target_system, AUTOPILOT_COMPID,
            mavlink.MAV_FRAME_LOCAL_NED, type_mask, *(float(v) for v in s[:9]), float(s[9]),
            0.0))

    def keepalive(self) -> None:
        """A SET_POSITION_TARGET_LOCAL_NED with everything ignored: no setpoint, but it keeps a
        lockstep simulator's clock moving while the autopilot flies (take-off, land)."""
        self.position_target(np.zeros(10), _IGNORE_ALL)

    def _handle(self, msg: mavlink.MAVLink_message) -> bool:
        """Update the telemetry from one message and log it; True for a new load sample."""
        if type(msg) is _Odometry:  # each sample: no method calls for what the record holds
            kind, src = "ODOMETRY", msg.src_component
        else:
            kind, src = msg.get_type(), msg.get_srcComponent()
        tel, t = self.tel, self.tel.t
        if kind == "ODOMETRY":
            pos = (msg.x, msg.y, msg.z)
            vel = (msg.vx, msg.vy, msg.vz)
            ts = msg.time_usec * 1e-6
            if src == PAYLOAD_COMPID:
                if ts <= tel.t:  # an old or repeated sample (False while tel.t is NaN)
                    return False
                tel.t, tel.p_load, tel.v_load = ts, pos, vel
                tel.load_samples += 1
                return True
            if src == AUTOPILOT_COMPID:
                tel.autopilot_wall = time.monotonic()
                q = tuple(msg.q)
                if msg.child_frame_id in (mavlink.MAV_FRAME_BODY_FRD, mavlink.MAV_FRAME_BODY_NED):
                    vel = rotate(q, vel)
                rates = (msg.rollspeed, msg.pitchspeed, msg.yawspeed)
                tel.t_vehicle, tel.p_vehicle, tel.v_vehicle = ts, pos, vel
                tel.quat, tel.rates, tel.euler = q, rates, euler_zyx(q)
            return False
        if src != AUTOPILOT_COMPID and kind != "STATUSTEXT":
            return False
        tel.autopilot_wall = time.monotonic()
        if kind == "HEARTBEAT":
            if msg.type in (mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER):
                return False
            tel.sysid = msg.get_srcSystem()
            tel.heartbeat_t = t
            tel.set_custom_mode(msg.custom_mode)
            tel.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            self.log.write("tel", t, msg=kind, mode=tel.mode_name, armed=tel.armed,
                           custom_mode=msg.custom_mode, system_status=msg.system_status)
        elif kind == "EXTENDED_SYS_STATE":
            tel.landed_state = msg.landed_state
            self.log.write("tel", t, msg=kind, landed_state=msg.landed_state)
        elif kind == "HOME_POSITION":
            tel.home = np.array([msg.x, msg.y, msg.z])
            tel.home_amsl = msg.altitude * 1e-3
            self.log.write("tel", t, msg=kind, p=tel.home, altitude=tel.home_amsl)
        elif kind == "COMMAND_ACK":
            tel.acks[msg.command] = msg.result
            self.log.write("tel", t, msg=kind, command=msg.command, result=msg.result)
        elif kind == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
            text = text.split("\x00", 1)[0]
            self.statustext.append(text)
            self.log.write("tel", t, msg=kind, severity=msg.severity, text=text)
        return False

    def poll(self, timeout: float) -> bool:
        """Receive for up to ``timeout`` s (wall); True as soon as a new load sample came."""
        self.heartbeat()
        fresh = False
        deadline = time.monotonic() + timeout
        while True:
            for m in self.link.receive(deadline - time.monotonic()):
                fresh = self._handle(m) or fresh
            if fresh:
                return True
            # past the deadline, what has arrived is still read (the sample may be waiting)
            if time.monotonic() >= deadline and not self.link.wait(0.0):
                return False

    def check_link(self) -> None:
        """Raise :class:`FlightError` when the autopilot's heartbeat is lost."""
        tel = self.tel
        if (time.monotonic() - tel.autopilot_wall > HEARTBEAT_TIMEOUT_S
                or tel.t - tel.heartbeat_t > HEARTBEAT_TIMEOUT_S):
            raise FlightError("autopilot heartbeat lost")

    def next_sample(self) -> None:
        """Wait for the next load sample, repeating the last command every :data:`RESEND_S`;
        raise :class:`FlightError` when none comes for :data:`STALE_S` or the link is lost."""
        start = time.monotonic()
        while not self.poll(RESEND_S):
            self.check_link()
            if time.monotonic() - start > STALE_S:
                raise FlightError(f"state stale: no load sample for {STALE_S} s")
            if self._resend is not None:
                self._resend()

    def command(self, cmd: int, *params: float, accept_rejected: bool = False) -> int:
        """COMMAND_LONG to the autopilot, resent up to :data:`COMMAND_TRIES` times; the
        MAV_RESULT. Raises :class:`FlightError` when no COMMAND_ACK comes."""
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        for confirmation in range(COMMAND_TRIES):
            self.tel.acks.pop(cmd, None)
            self.send(mavlink.MAVLink_command_long_message(
                self.target_system, AUTOPILOT_COMPID, cmd, confirmation, *p),
                command=cmd, params=p)
            deadline = time.monotonic() + COMMAND_TIMEOUT_S
            while time.monotonic() < deadline:
                self.poll(deadline - time.monotonic())
                if cmd in self.tel.acks:
                    return self.tel.acks[cmd]
        raise FlightError(f"no COMMAND_ACK for command {cmd}")

    def require(self, what: str, cmd: int, *params: float) -> None:
        """:meth:`command`, raising :class:`FlightError` unless it is ACCEPTED."""
        result = self.command(cmd, *params)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            why = f" ({self.statustext[-1]})" if self.statustext else ""
            raise FlightError(f"{what} refused: MAV_RESULT {result}{why}")

    # ------------------------------------------------------------------ set-up
    def connect(self, timeout: float = 15.0, check: Callable[[], None] | None = None) -> None:
        """Wait for the autopilot's heartbeat, set the message intervals, get the home
        position and a first state (kicking a lockstep clock with keep-alives). ``check`` is
        called while waiting for the heartbeat and may raise :class:`FlightError` (e.g. when
        the simulator's process has exited)."""
        deadline = time.monotonic() + timeout
        while self.tel.sysid == 0:
            if check is not None:
                check()
            if time.monotonic() > deadline:
                raise FlightError(f"no autopilot heartbeat within {timeout:.0f} s")
            self.poll(0.2)  # sends our own heartbeat; the autopilot's comes at 1 Hz
        self.target_system = self.tel.sysid
        self.link.mav.srcSystem = self.tel.sysid
        self.log.write("event", self.tel.t, text=f"autopilot system {self.tel.sysid} found")
        period_us = 1e6 / self.rate_hz
        C = mavlink
        intervals = [(C.MAVLINK_MSG_ID_ODOMETRY, period_us), (C.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
                     1e5)] + [(m, -1) for m in (
                         C.MAVLINK_MSG_ID_ATTITUDE, C.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
                         C.MAVLINK_MSG_ID_LOCAL_POSITION_NED, C.MAVLINK_MSG_ID_HIGHRES_IMU,
                         C.MAVLINK_MSG_ID_GLOBAL_POSITION_INT)]
        for msg_id, us in intervals:
            self.command(C.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, us)
        self._payload_interval(period_us)
        self.command(C.MAV_CMD_REQUEST_MESSAGE, C.MAVLINK_MSG_ID_HOME_POSITION)
        self._resend = self.keepalive
        self.keepalive()
        deadline = time.monotonic() + timeout
        while not self.tel.has_state() or self.tel.home is None:
            if time.monotonic() > deadline:
                raise FlightError("no vehicle ODOMETRY or HOME_POSITION from the autopilot")
            self.next_sample()
            self.keepalive()

    def _payload_interval(self, period_us: float) -> None:
        self.send(mavlink.MAVLink_command_long_message(
            self.target_system, PAYLOAD_COMPID, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
            mavlink.MAVLINK_MSG_ID_ODOMETRY, period_us, 0, 0, 0, 0, 0),
            command=mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, target=PAYLOAD_COMPID)

    def estimate(self) -> Estimate:
        """The thesis state from the latest samples."""
        t = self.tel
        return estimate_from_euler(t.euler, t.rates, t.p_vehicle, t.v_vehicle, t.p_load,
                                   t.v_load, self.L)

    # ------------------------------------------------------------------ flight plan
    def _phase(self, name: str) -> None:
        self.phase = name
        self.log.write("event", self.tel.t, text=f"phase {name}")

    def _fly_autopilot(self, done: Callable[[], bool], timeout: float, what: str) -> None:
        """Keep the clock moving with keep-alives until ``done()`` (simulated ``timeout`` s)."""
        t0 = self.tel.t
        self._resend = self.keepalive
        while not done():
            if self.tel.t - t0 > timeout:
                raise FlightError(f"{what} not reached within {timeout:.0f} s")
            self.keepalive()
            self.next_sample()
            self.check_link()

    def fly(self, guidance: Guidance, takeoff_rel_alt: float,
            progress: Progress | None = None) -> None:
        """The flight plan (see the module docstring); raises :class:`FlightError` on abort
        after handing the vehicle to the autopilot's LAND (see :meth:`abort`)."""
        C = mavlink
        self._phase("arm")
        for _ in range(ARM_TRIES):
            if self.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 1) == C.MAV_RESULT_ACCEPTED:
                break
            self._fly_autopilot(lambda t0=self.tel.t: self.tel.t - t0 >= ARM_RETRY_S, 5.0,
                                "arming retry")
        else:
            raise FlightError("arming refused" + (f": {self.statustext[-1]}"
                                                  if self.statustext else ""))
        self._phase("takeoff")
        alt = self.tel.home_amsl + takeoff_rel_alt
        self.require("take-off", C.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan,
                     alt)
        settled = [math.inf]

        def airborne() -> bool:
            tel = self.tel
            lifted = (tel.mode != (MAIN_AUTO, SUB_TAKEOFF)
                      and tel.landed_state == C.MAV_LANDED_STATE_IN_AIR
                      and not self.estimate().slack
                      and math.hypot(*tel.v_load) < SETTLE_SPEED)
            if not lifted:
                settled[0] = math.inf
                return False
            settled[0] = min(settled[0], tel.t)
            return tel.t - settled[0] >= SETTLE_S

        self._fly_autopilot(airborne, TAKEOFF_TIMEOUT_S, "take-off (load lifted, settled)")
        self._phase("prestream")
        guidance.start(self.estimate())
        t_stream = self.tel.t
        self._resend = None
        while self.tel.t - t_stream < PRESTREAM_S:
            self._step(guidance, 0.0, progress)
        self.require("OFFBOARD", C.MAV_CMD_DO_SET_MODE, C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                     MAIN_OFFBOARD)
        self._phase("offboard")
        t_off = self.tel.t
        dt = 1.0 / self.rate_hz
        next_t = t_off
        while self.tel.t - t_off < guidance.duration - 1e-9:
            if self.tel.t >= next_t - 1e-9:
                # the next sample's time as the autopilot stamps it (whole µs), when it
                # answers every control period as a lockstep simulator does
                t_next = round(self.tel.t * 1e6 + 1e6 * dt) * 1e-6
                self._step(guidance, self.tel.t - t_off, progress, t_next - t_off)
                next_t += dt
            else:  # the autopilot ticks faster than we control: hold the last command
                self._resend()
                self.next_sample()
            if self.tel.heartbeat_t > t_off + MODE_LAG_S and self.tel.mode != (MAIN_OFFBOARD, 0):
                raise FlightError(f"autopilot left OFFBOARD ({self.tel.mode_name})")
        self.land()

    def _step(self, guidance: Guidance, tau: float, progress: Progress | None,
              next_tau: float | None = None) -> None:
        """One control step; the command goes out first, the bookkeeping (log, progress, the
        reference for ``next_tau``) overlaps the autopilot's work on the next sample."""
        est = self.estimate()
        cmd = guidance.step(tau, est)
        guidance.output.send(cmd)
        self._resend = lambda: guidance.output.send(cmd)
        rec = guidance.record()
        self.log.write("step", self.tel.t, phase=self.phase, tau=tau, x=est.values,
                      cable_angle=est.cable_angle, slack=est.slack, singular=est.singular,
                      mode=self.tel.mode_name, **rec)
        if progress is not None:
            progress(self.tel.t, self.tel.mode_name, rec)
        if next_tau is not None:
            guidance.prepare(next_tau)
        self.check_link()  # before the wait, which checks it again when no sample comes
        self.next_sample()

    def land(self) -> None:
        """LAND, wait for the landed state (EXTENDED_SYS_STATE), disarm."""
        C = mavlink
        self._phase("land")
        if not self.tel.armed and self.tel.landed_state == C.MAV_LANDED_STATE_ON_GROUND:
            self._phase("done")  # already down (never took off, or the autopilot landed)
            return
        self.require("LAND", C.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan,
                     math.nan)
        self._fly_autopilot(lambda: self.tel.landed_state == C.MAV_LANDED_STATE_ON_GROUND,
                            LAND_TIMEOUT_S, "landed state")
        self._phase("disarm")
        if self.tel.armed:
            result = self.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 0)
            if result != C.MAV_RESULT_ACCEPTED and self.tel.armed:
                raise FlightError(f"disarm refused: MAV_RESULT {result}")
        self._fly_autopilot(lambda: not self.tel.armed, 5.0, "disarmed heartbeat")
        self._phase("done")

    def abort(self, reason: str) -> bool:
        """Hand the vehicle to the autopilot's LAND and see it down; True if it landed and
        disarmed. Never raises."""
        self.log.write("event", self.tel.t, text=f"abort: {reason}")
        try:
            self.land()
            return True
        except FlightError as exc:
            self.log.write("event", self.tel.t, text=f"abort: landing not confirmed: {exc}")
            return False
