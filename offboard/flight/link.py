"""The client's UDP MAVLink 2 link: transport, frame splitting, parsing, framing of what it sends.

One socket, one peer: the given one, or when listening, the latest sender until a PX4
autopilot's HEARTBEAT (autopilot ``MAV_AUTOPILOT_PX4``, component 1) comes, and that sender from
then on (a second sender on the port cannot divert the client's commands).

Each datagram is parsed on its own: a datagram of whole MAVLink 2 frames (what PX4 and the
emulator send) is cut at the frames' length fields and each frame decoded, the per-step
types (:data:`CODEC`) by :mod:`mavwire.codec` as named-tuple records, the others by pymavlink
(the usual datagram, a single per-step frame, is decoded whole without being cut first);
anything else (MAVLink 1, a torn frame) goes through pymavlink's byte-stream parser. On a
signing link (:meth:`UdpLink.sign`, :mod:`offboard.flight.signing`) everything goes through
pymavlink, which signs what is sent and refuses what is not signed with the key. Every valid
frame received and sent goes into the tlog when one is attached.
"""

from __future__ import annotations

import os
import select
import socket
from abc import ABC, abstractmethod
from collections.abc import Iterable
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from mavwire.codec import Codec  # noqa: E402
from mavwire.px4 import AUTOPILOT_COMPID, CLIENT_COMPID  # noqa: E402
from mavwire.spin import wait_events  # noqa: E402
from offboard.flight.signing import LinkSigning  # noqa: E402
from offboard.flight.tlog import Tlog  # noqa: E402

#: What goes over the link every control step, framed by :mod:`mavwire.codec` (the rest by
#: pymavlink); ODOMETRY's covariances, which the estimate does not use, are left undecoded (the tlog
#: has the whole frames).
CODEC = Codec([mavlink.MAVLink_odometry_message,
               mavlink.MAVLink_set_actuator_control_target_message,
               mavlink.MAVLink_set_position_target_local_ned_message],
              skip={mavlink.MAVLink_odometry_message: ("pose_covariance", "velocity_covariance")})

# MAVLink 2 frame layout: magic, payload length, incompat flags, ... ; header + checksum around
# the payload, and a signature block after it when incompat flags has the SIGNED bit
_V2 = mavlink.PROTOCOL_MARKER_V2
_LEN_AT, _INCOMPAT_AT = 1, 2  # byte offsets in the header
_V2_OVERHEAD = mavlink.HEADER_LEN_V2 + 2
_SIGNED, _SIGNATURE = mavlink.MAVLINK_IFLAG_SIGNED, mavlink.MAVLINK_SIGNATURE_BLOCK_LEN


def parse_url(url: str) -> tuple[str, str, int]:
    """Split a ``--connect`` URL.

    Parameters
    ----------
    url : str
        ``udpin:HOST:PORT``, ``udpin://HOST:PORT`` or ``udp://HOST:PORT`` (listen, as MAVSDK's
        ``udp://``), or ``udpout:HOST:PORT`` / ``udpout://HOST:PORT`` (send first).

    Returns
    -------
    tuple of (str, str, int)
        Mode (``"in"`` or ``"out"``), host (``0.0.0.0`` when empty) and port.

    Raises
    ------
    ValueError
        For any other form, in one line.
    """
    scheme, sep, rest = url.partition(":")
    rest = rest[2:] if rest.startswith("//") else rest
    host, _, port_s = rest.rpartition(":")
    modes = {"udpin": "in", "udp": "in", "udpout": "out"}
    if not sep or scheme not in modes or not port_s.isdigit() or not 0 < int(port_s) < 65536:
        raise ValueError(f"bad --connect URL {url!r}: expected udpin://HOST:PORT or "
                         "udpout://HOST:PORT")
    return modes[scheme], host or "0.0.0.0", int(port_s)


class PolledLink(ABC):
    """What the client receives on: sockets polled together, read one datagram at a time.

    Parameters
    ----------
    socks : iterable of socket.socket
        The sockets polled.

    Attributes
    ----------
    spin_s : float
        Wall s to poll without sleeping before each wait sleeps (:func:`mavwire.spin.spin`;
        0: sleep at once).
    """

    def __init__(self, socks: Iterable[socket.socket]) -> None:
        self._poller = select.poll()
        for sock in socks:
            self._poller.register(sock, select.POLLIN)
        self.spin_s = 0.0

    def wait(self, timeout: float) -> bool:
        """Block until a datagram is waiting or ``timeout`` has passed (first polling without
        sleeping for up to :attr:`spin_s`).

        Parameters
        ----------
        timeout : float
            Wall-clock seconds.

        Returns
        -------
        bool
            True if a datagram is waiting.
        """
        return bool(wait_events(self._poller.poll, self.spin_s, timeout))

    def receive(self, timeout: float) -> list[Any]:
        """The valid messages of the next datagram to arrive. One datagram at a time: the caller
        acts on each as it comes (the vehicle's sample while the load's is on its way) and stops
        reading once it has what it waits for.

        Parameters
        ----------
        timeout : float
            Wall-clock seconds to wait for a datagram.

        Returns
        -------
        list
            Its valid messages (pymavlink messages and :mod:`mavwire.codec` records); empty when
            none came.
        """
        ready = wait_events(self._poller.poll, self.spin_s, timeout)
        return self._read(ready) if ready else []

    @abstractmethod
    def _read(self, ready: list[tuple[int, int]]) -> list[Any]:
        """The valid messages of a datagram waiting on one of the ``ready`` descriptors."""


class UdpLink(PolledLink):
    """One UDP MAVLink 2 link (see the module docstring).

    Parameters
    ----------
    bind : tuple of (str, int)
        Local address to bind (port 0: any free port).
    remote : tuple of (str, int) or None
        Where to send; None: to the latest sender until a PX4 autopilot's heartbeat comes,
        then to that sender (nothing is sent before one is known).
    sysid : int
        Our MAVLink system id (the client takes the autopilot's once it is found).
    """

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
        super().__init__([self.sock])
        self.remote = remote
        self._follow = remote is None
        self.tlog: Tlog | None = None  # where every valid frame received and sent goes
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=CLIENT_COMPID)
        self.mav.robust_parsing = True
        self._rx = mavlink.MAVLink(None)
        self._rx.robust_parsing = True
        self.signing: LinkSigning | None = None

    @classmethod
    def from_url(cls, url: str) -> UdpLink:
        """A link for a ``--connect`` URL (see :func:`parse_url`).

        Parameters
        ----------
        url : str
            The URL.

        Returns
        -------
        UdpLink
            Bound to HOST:PORT (``udpin``) or to any port, sending to HOST:PORT (``udpout``).
        """
        mode, host, port = parse_url(url)
        if mode == "in":
            return cls((host, port), None)
        return cls(("0.0.0.0", 0), (host, port))

    def sign(self, key: bytes) -> None:
        """Sign every frame sent from now on and take only frames signed with ``key``.

        Parameters
        ----------
        key : bytes
            The 32-byte MAVLink 2 secret key (never logged).
        """
        self.signing = LinkSigning(key)
        self.signing.attach(self.mav, self._rx)

    @property
    def port(self) -> int:
        """The local UDP port."""
        return int(self.sock.getsockname()[1])

    def send(self, msg: Any) -> None:
        """Encode and send a pymavlink message or a :mod:`mavwire.codec` record (dropped while no
        peer is known).

        Parameters
        ----------
        msg : pymavlink message or record
            What to send; it takes the link's system and component ids and sequence number.
        """
        if self.remote is None:
            return
        mav = self.mav
        buf = CODEC.pack(msg, mav)
        mav.seq = (mav.seq + 1) & 0xFF
        try:  # noqa: SIM105 (per cycle: cheaper than contextlib.suppress)
            self.sock.sendto(buf, self.remote)
        except OSError:  # peer gone or buffer full: UDP drops it
            pass
        if self.tlog is not None:
            self.tlog.frame(buf)

    def _read(self, ready: list[tuple[int, int]]) -> list[Any]:
        """The valid messages of the datagram waiting on the socket (see the module docstring)."""
        try:
            data, addr = self.sock.recvfrom(65535)
        except OSError:  # a spurious wake-up, or an ICMP error of an earlier send
            return []
        good = self._parse(data)
        if good and self._follow:
            self.remote = addr
            if any(m.get_type() == "HEARTBEAT" and m.get_srcComponent() == AUTOPILOT_COMPID
                   and m.autopilot == mavlink.MAV_AUTOPILOT_PX4 for m in good):
                self._follow = False  # the autopilot: its address from now on
        return good

    def _parse(self, data: bytes) -> list[Any]:
        """The valid messages of one datagram (see the module docstring)."""
        p = self._rx
        decode = CODEC.decode if p.signing.secret_key is None else None  # pymavlink verifies
        if decode is not None:
            # the usual datagram, one frame of a per-step type (a sample, as it comes): decoded
            # whole, about 0.5 µs sooner than split first (the codec checks its length field)
            m = decode(data)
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
            start, end = span
            frame = data[start:end]
            m = decode(frame) if decode is not None else None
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


def _frames(data: bytes) -> list[tuple[int, int]] | None:
    """(start, end) of each frame when ``data`` is whole MAVLink 2 frames back to back, by
    their length fields; None otherwise (MAVLink 1, a torn frame, garbage)."""
    out = []
    i, n = 0, len(data)
    while i < n:
        if n - i < _V2_OVERHEAD or data[i] != _V2 or data[i + _INCOMPAT_AT] & ~_SIGNED:
            return None
        signature = _SIGNATURE if data[i + _INCOMPAT_AT] else 0
        end = i + _V2_OVERHEAD + data[i + _LEN_AT] + signature
        if end > n:
            return None
        out.append((i, end))
        i = end
    return out
