"""MAVLink 2 signing as the emulated autopilot checks it: one replay state for all its links.

A signed frame carries a 48-bit time stamp (10 µs units since 2015-01-01 UTC) and the link id
it was signed for; MAVLink accepts it only when the stamp is newer than the last one accepted on
the same *stream* (link id, system id, component id). :class:`SigningState` keeps that state once
for the whole simulator, not per link, so a frame accepted on the offboard link is refused when
it is replayed to the GCS link (same stream, stamp not newer); and it refuses every frame stamped
before the simulator started, so frames captured before a restart are refused after it, with
nothing persisted.

It checks the signature before it looks at the stamp, so that a frame with a wrong signature
cannot move a stream's stamp forward (pymavlink's own check records the stamp first: one forged
frame with a far-future stamp would lock the rightful sender out).
"""

from __future__ import annotations

import hashlib
import time

from pymavlink.dialects.v20 import common as mavlink

SIGNING_EPOCH = 1420070400  # 2015-01-01 00:00:00 UTC, Unix time
_SIG_LEN = 6  # the signature: the first 6 bytes of SHA-256(key + frame up to the signature)
_STAMP = slice(-12, -6)  # the 48-bit time stamp
_LINK_ID = -13


def signing_now() -> int:
    """The current MAVLink signing time stamp (10 µs units since 2015-01-01 00:00:00 UTC)."""
    return int((time.time() - SIGNING_EPOCH) * 1e5)


class _WallClockSigning(mavlink.MAVLinkSigning):
    """pymavlink's outgoing signing state, its time stamp never behind the wall clock (pymavlink
    adds 1 per frame, which falls behind it at fewer than 100 000 frames a second; a receiver
    then takes a long-running simulator's frames for a stale stream)."""

    @property  # type: ignore[override]
    def timestamp(self) -> int:
        return max(self._stamp, signing_now())

    @timestamp.setter
    def timestamp(self, value: int) -> None:
        self._stamp = value


class SigningState:
    """The key and the accepted-stamp table of one simulator, shared by all its links.

    Parameters
    ----------
    key : bytes
        The 32-byte secret key.
    start : int or None
        Frames stamped before this are refused (signing time stamp units); None: now.

    Attributes
    ----------
    start : int
        The simulator's start, as a signing time stamp.
    rejected : dict[str, int]
        Signed frames refused, by reason: ``signature`` (wrong key or altered frame),
        ``replayed`` (stamp not newer than the stream's last), ``before_start`` (stamped before
        the simulator started).
    """

    def __init__(self, key: bytes, start: int | None = None) -> None:
        if len(key) != 32:
            raise ValueError("a MAVLink signing key is 32 bytes")
        self.key = key
        self.start = signing_now() if start is None else start
        self._streams: dict[tuple[int, int, int], int] = {}
        self.rejected = {"signature": 0, "replayed": 0, "before_start": 0}

    def check(self, frame: bytearray, src_system: int, src_component: int) -> bool:
        """Accept one signed frame (pymavlink's ``MAVLink.check_signature`` interface).

        Parameters
        ----------
        frame : bytearray
            The whole frame, signature block included.
        src_system, src_component : int
            Its sender.

        Returns
        -------
        bool
            True when the signature is right and the stamp newer than the stream's last and
            not before the start; the stream's stamp is then advanced.
        """
        digest = hashlib.sha256(self.key + bytes(frame[:-_SIG_LEN])).digest()
        if digest[:_SIG_LEN] != bytes(frame[-_SIG_LEN:]):
            self.rejected["signature"] += 1
            return False
        stamp = int.from_bytes(frame[_STAMP], "little")
        if stamp < self.start:
            self.rejected["before_start"] += 1
            return False
        stream = (frame[_LINK_ID], src_system, src_component)
        last = self._streams.get(stream)
        if last is not None and stamp <= last:
            self.rejected["replayed"] += 1
            return False
        self._streams[stream] = stamp
        return True

    def attach_receiver(self, mav: mavlink.MAVLink) -> None:
        """Have the pymavlink parser ``mav`` verify signed frames with :meth:`check` and refuse
        unsigned ones.

        Parameters
        ----------
        mav : MAVLink
            A parser of one link.
        """
        mav.signing.secret_key = self.key
        mav.signing.timestamp = self.start
        mav.check_signature = self.check  # type: ignore[method-assign]

    def sender(self, link_id: int) -> mavlink.MAVLinkSigning:
        """The outgoing signing state of one link: its id, and one time stamp for all its
        components, from the start on, following the wall clock and growing with every frame.

        Parameters
        ----------
        link_id : int
            The link's id in its signatures (0..255).

        Returns
        -------
        MAVLinkSigning
            To be shared by the link's pymavlink encoders.
        """
        out = _WallClockSigning()
        out.secret_key = self.key
        out.sign_outgoing = True
        out.link_id = link_id
        out.timestamp = self.start
        return out
