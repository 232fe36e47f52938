"""MAVLink 2 endpoints over UDP, as a PX4 SITL instance opens them.

PX4 SITL instance ``N`` opens, on the local host, an offboard-API link (binds UDP ``14580 + N``,
sends to ``14540 + N``) and a ground-station link (binds ``18570 + N``, sends to ``14550``). Each
:class:`Endpoint` binds its port and sends to the configured remote port until a peer speaks.
The sender of the first valid datagram becomes the link's peer, and stays it, as PX4's receiver
latches onto its "partner": every datagram is parsed and its messages handled, whoever sent it,
but only the peer is answered, and only the peer drives a lockstep clock; datagrams from other
addresses are counted (:attr:`LinkCounters.foreign`). A client restarted on the same address and
port is the same peer; a silent peer is kept.

Every datagram is parsed on its own (UDP keeps frame boundaries), so a torn or corrupt datagram
cannot spoil the next one. What cannot be used is counted in :class:`LinkCounters` and dropped.
"""

from __future__ import annotations

import math
import os
import socket
from collections.abc import Callable
from dataclasses import dataclass

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from mavwire.codec import Codec  # noqa: E402
from mavwire.px4 import (  # noqa: E402, F401 (the ports are this module's too)
    GCS_BIND_PORT,
    GCS_REMOTE_PORT,
    OFFBOARD_BIND_PORT,
    OFFBOARD_REMOTE_PORT,
    SIMULATOR_PORT,
)
from sim_bridge.signing import SigningState  # noqa: E402

LOCALHOST = "127.0.0.1"
_MAX_DATAGRAM = 65535
BATCH_BYTES = 1200  # most bytes of telemetry frames put into one datagram
#: A covariance the autopilot does not know (MAVLink: NaN in the first element).
UNKNOWN_COVARIANCE = (math.nan,) + (0.0,) * 20
#: The per-tick messages, framed by :mod:`mavwire.codec` (the rest by pymavlink): the offboard
#: commands in, the two ODOMETRY out.
CODEC = Codec([mavlink.MAVLink_set_actuator_control_target_message,
               mavlink.MAVLink_set_position_target_local_ned_message,
               mavlink.MAVLink_odometry_message])


@dataclass
class LinkCounters:
    """What a link received and could not use; all monotonically increasing.

    Attributes
    ----------
    datagrams : int
        Datagrams received.
    messages : int
        Valid messages in them.
    bad_crc, bad_data, unknown_id, bad_signature : int
        Frames dropped: checksum wrong, malformed or torn, message id unknown, signature
        refused (unsigned, wrong key, replayed, stamped before the start).
    foreign : int
        Valid datagrams from another address than the peer's.
    """

    datagrams: int = 0
    messages: int = 0
    bad_crc: int = 0
    bad_data: int = 0
    unknown_id: int = 0
    bad_signature: int = 0
    foreign: int = 0  # valid datagrams from another address than the peer's

    def dropped(self) -> int:
        """Everything rejected at the framing level.

        Returns
        -------
        int
            Frames dropped, all reasons together.
        """
        return self.bad_crc + self.bad_data + self.unknown_id + self.bad_signature


@dataclass(frozen=True)
class PortPlan:
    """The UDP ports of one emulated instance (see the module docstring).

    Parameters
    ----------
    offboard_bind, offboard_remote : int
        The offboard link's port bound and the one it sends to until a peer speaks.
    gcs_bind, gcs_remote : int
        The same for the ground-station link.
    """

    offboard_bind: int
    offboard_remote: int
    gcs_bind: int
    gcs_remote: int

    @classmethod
    def for_instance(cls, instance: int) -> PortPlan:
        """PX4 SITL's ports for an instance (the GCS remote port is shared).

        Parameters
        ----------
        instance : int
            The instance number N (0 for the first).

        Returns
        -------
        PortPlan
            14580+N / 14540+N offboard, 18570+N / 14550 GCS.
        """
        return cls(
            OFFBOARD_BIND_PORT + instance,
            OFFBOARD_REMOTE_PORT + instance,
            GCS_BIND_PORT + instance,
            GCS_REMOTE_PORT,
        )


def _new_parser(sysid: int, compid: int) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.robust_parsing = True
    return mav


class Endpoint:
    """One UDP MAVLink 2 link of the emulated autopilot: receive, classify, send.

    Messages are encoded with one pymavlink encoder per source component (each component keeps
    its own sequence number), so the autopilot and the payload tracker can share the link.
    With ``signing`` (or ``signing_key``) everything sent is signed with link id ``link_id``,
    one time stamp for all components, and only signed frames that ``signing`` accepts are
    taken (:class:`~sim_bridge.signing.SigningState`: one replay state for all links).

    Parameters
    ----------
    name : str
        The link's name (messages, the exit summary).
    bind_port, remote_port : int
        The UDP port bound, and the one sent to until a peer speaks (0 binds a free port).
    sysid : int
        The vehicle's MAVLink system id.
    signing_key : bytes or None
        A 32-byte key: sign and verify with a replay state of this link's own.
    signing : SigningState or None
        Sign and verify with this (shared) state instead.
    link_id : int
        The link id in this link's signatures.
    host : str
        The address bound and sent to.

    Attributes
    ----------
    from_peer : bool
        The latest datagram with a valid message came from the peer.
    peer_datagrams : int
        Datagrams with a valid message from the peer so far.
    """

    def __init__(
        self,
        name: str,
        bind_port: int,
        remote_port: int,
        sysid: int,
        *,
        signing_key: bytes | None = None,
        signing: SigningState | None = None,
        link_id: int = 0,
        host: str = LOCALHOST,
    ) -> None:
        self.name = name
        self.sysid = sysid
        self.counters = LinkCounters()
        if signing is None and signing_key is not None:
            signing = SigningState(signing_key)
        self._key = None if signing is None else signing.key
        self._parser = _new_parser(sysid, 1)
        self._tx_signing = None
        if signing is not None:
            signing.attach_receiver(self._parser)
            self._tx_signing = signing.sender(link_id)
        self._encoders: dict[int, mavlink.MAVLink] = {}
        self._remote: tuple[str, int] = (host, remote_port)
        self.peer_seen = False
        self.from_peer = False
        self.peer_datagrams = 0
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        try:
            self.sock.bind((host, bind_port))
        except OSError as exc:
            self.sock.close()
            raise OSError(
                f"{name} link: cannot bind UDP {host}:{bind_port} ({exc.strerror})") from None
        self.sock.setblocking(False)

    def fileno(self) -> int:
        """The socket's descriptor, for ``select``.

        Returns
        -------
        int
            The file descriptor.
        """
        return self.sock.fileno()

    def encoder(self, compid: int) -> mavlink.MAVLink:
        """The encoder that stamps messages as coming from one component.

        Parameters
        ----------
        compid : int
            The MAVLink component id.

        Returns
        -------
        MAVLink
            Its pymavlink encoder (own sequence number; the link's signing).
        """
        enc = self._encoders.get(compid)
        if enc is None:
            enc = _new_parser(self.sysid, compid)
            if self._tx_signing is not None:
                enc.signing = self._tx_signing
            self._encoders[compid] = enc
        return enc

    def receive(self) -> list[mavlink.MAVLink_message]:
        """All complete, valid messages waiting on the socket (never blocks).

        Returns
        -------
        list of MAVLink_message
            In the order they came; empty when nothing waits.
        """
        out: list[mavlink.MAVLink_message] = []
        while (msgs := self.receive_datagram()) is not None:
            out.extend(msgs)
        return out

    def receive_datagram(self) -> list[mavlink.MAVLink_message] | None:
        """The valid messages of the next waiting datagram (never blocks). Lets the caller act
        on a datagram before reading on.

        Returns
        -------
        list of MAVLink_message or None
            Its valid messages (possibly none); None when the socket is empty.
        """
        recvfrom = self.sock.recvfrom
        while True:
            try:
                data, addr = recvfrom(_MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return None
            except OSError:  # e.g. ICMP port unreachable reported on a later call
                continue
            self.counters.datagrams += 1
            msgs = self._parse(data)
            if msgs:
                if addr == self._remote and self.peer_seen:
                    self.from_peer = True
                    self.peer_datagrams += 1
                elif not self.peer_seen:  # the first valid datagram: its sender is the peer
                    self._remote = addr
                    self.peer_seen = self.from_peer = True
                    self.peer_datagrams += 1
                else:
                    self.from_peer = False
                    self.counters.foreign += 1
            return msgs

    def _parse(self, data: bytes) -> list[mavlink.MAVLink_message]:
        p = self._parser
        c = self.counters
        # a datagram of exactly one per-tick command: decoded by mavwire.codec, unless the link
        # verifies signatures; everything else by pymavlink's stream parser
        if self._key is None and (m := CODEC.decode(data)) is not None:
            c.messages += 1
            return [m]
        p.buf, p.buf_index = bytearray(), 0
        p.expected_length = mavlink.HEADER_LEN_V1 + 2
        sig_before = p.signing.badsig_count + p.signing.reject_count
        try:
            parsed = p.parse_buffer(data) or []
        except mavlink.MAVError:
            c.bad_data += 1
            return []
        c.bad_signature += p.signing.badsig_count + p.signing.reject_count - sig_before
        if len(p.buf) > p.buf_index:  # a frame torn at the datagram's end: never completed
            c.bad_data += 1
        good = []
        for m in parsed:
            kind = m.get_type()
            if kind == "BAD_DATA":
                if "crc" in str(getattr(m, "reason", "")).lower():
                    c.bad_crc += 1
                else:
                    c.bad_data += 1
            elif kind == "UNKNOWN" or isinstance(m, mavlink.MAVLink_unknown):
                c.unknown_id += 1
            else:
                c.messages += 1
                good.append(m)
        return good

    @property
    def signs(self) -> bool:
        """Frames on this link are signed (so they must come from pymavlink's encoder)."""
        return self._key is not None

    def send_frame(self, frame: bytes) -> None:
        """Send a frame the caller packed (unsigned links).

        Parameters
        ----------
        frame : bytes
            The whole MAVLink 2 frame, its sequence number from :meth:`next_seq`.
        """
        self._sendto(frame)

    def next_seq(self, compid: int) -> int:
        """Take the sequence number of the next frame from a component.

        Parameters
        ----------
        compid : int
            The component whose frame the number is for (its counter moves on).

        Returns
        -------
        int
            The number, 0..255.
        """
        enc = self._encoders.get(compid) or self.encoder(compid)
        seq = enc.seq
        enc.seq = (seq + 1) % 256
        return seq

    def send(self, msg: mavlink.MAVLink_message, compid: int = 1) -> None:
        """Encode a message and send it to the current peer.

        Parameters
        ----------
        msg : MAVLink_message or record
            A pymavlink message or a :mod:`mavwire.codec` record.
        compid : int
            The component it comes from.
        """
        enc = self._encoders.get(compid) or self.encoder(compid)
        buf = CODEC.pack(msg, enc)
        enc.seq = (enc.seq + 1) % 256
        self._sendto(buf)

    def send_batch(self, items: list[tuple[mavlink.MAVLink_message, int]]) -> None:
        """Encode messages and send them in as few datagrams as fit in :data:`BATCH_BYTES`
        each, in order (as PX4 fills its UDP packets).

        Parameters
        ----------
        items : list of (MAVLink_message, int)
            Each message and the component it comes from.
        """
        frames: list[bytes] = []
        size = 0
        for msg, compid in items:
            enc = self._encoders.get(compid) or self.encoder(compid)
            buf = CODEC.pack(msg, enc)
            enc.seq = (enc.seq + 1) % 256
            if frames and size + len(buf) > BATCH_BYTES:
                self._sendto(b"".join(frames))
                frames, size = [], 0
            frames.append(buf)
            size += len(buf)
        if frames:
            self._sendto(b"".join(frames))

    def interpose(self, outlet: Callable[[bytes], None]) -> Callable[[bytes], None]:
        """Route every datagram this link sends through ``outlet`` (an impairment).

        Parameters
        ----------
        outlet : callable
            Takes each datagram's bytes instead of the socket.

        Returns
        -------
        callable
            What puts a datagram on the socket (for ``outlet`` to call).
        """
        send = self._sendto
        self._sendto = outlet  # type: ignore[method-assign]
        return send

    def _sendto(self, data: bytes) -> None:
        # nobody listening yet (port unreachable) or a full buffer: UDP drops it
        try:  # noqa: SIM105 (per cycle: cheaper than contextlib.suppress)
            self.sock.sendto(data, self._remote)
        except OSError:
            pass

    def close(self) -> None:
        """Release the socket."""
        self.sock.close()
