"""MAVLink 2 signing as both ends of the link apply it: the signing clock, an outgoing time stamp
that follows the wall clock, and the acceptance rule for received frames.

A signed frame carries a 48-bit time stamp (10 µs units since 2015-01-01 UTC) and the link id it
was signed for; a receiver takes it only when its stamp is newer than the last one taken on the
same *stream* (link id, system id, component id). pymavlink signs what it packs
(:class:`WallClockSigning` keeps its stamp up with the wall clock) and refuses unsigned frames.
Its check of signed frames records the stamp before it looks at the signature, so that one
forged frame with a far-future stamp would lock the rightful sender out: :class:`SigningGuard`
checks the signature first and the stamp second, and refuses every frame stamped before its
oldest stamp.
"""

from __future__ import annotations

import hashlib
import time

from pymavlink.dialects.v20 import common as mavlink

SIGNING_EPOCH = 1420070400  # 2015-01-01 00:00:00 UTC, Unix time
STAMPS_PER_S = 100_000  # signing time stamps are 10 µs units
_SIG_LEN = 6  # the signature: the first 6 bytes of SHA-256(key + frame up to the signature)
_STAMP = slice(-12, -6)  # the 48-bit time stamp
_LINK_ID = -13


def signing_now() -> int:
    """The current MAVLink signing time stamp.

    Returns
    -------
    int
        10 µs units since 2015-01-01 00:00:00 UTC.
    """
    return int((time.time() - SIGNING_EPOCH) * STAMPS_PER_S)


class WallClockSigning(mavlink.MAVLinkSigning):
    """pymavlink's outgoing signing state, its time stamp never behind the wall clock (pymavlink
    adds 1 per frame, which falls behind it at fewer than 100 000 frames a second; a receiver
    then takes a long-running sender's frames for a stale stream). One instance may be shared by
    the encoders of all components on a link: one time stamp for all of them.

    Parameters
    ----------
    key : bytes
        The 32-byte secret key.
    link_id : int
        The link id in the signatures (0..255).
    start : int
        The first time stamp (signing time stamp units); the wall clock when that is later.
    """

    def __init__(self, key: bytes, link_id: int, start: int = 0) -> None:
        super().__init__()
        self.secret_key = key
        self.sign_outgoing = True
        self.link_id = link_id
        self.timestamp = start

    @property  # type: ignore[override]
    def timestamp(self) -> int:
        """The next frame's time stamp: the one counted up, or the wall clock when later."""
        return max(self._stamp, signing_now())

    @timestamp.setter
    def timestamp(self, value: int) -> None:
        self._stamp = value


class SigningGuard:
    """A key and the table of the streams' last accepted stamps: what decides whether a signed
    frame is taken (see the module docstring).

    Parameters
    ----------
    key : bytes
        The 32-byte secret key.
    oldest : int
        Frames stamped before this are refused, on any stream (signing time stamp units).

    Attributes
    ----------
    rejected : dict[str, int]
        Signed frames refused, by reason: ``signature`` (wrong key or altered frame),
        ``replayed`` (stamp not newer than the stream's last), ``before_start`` (stamped before
        :attr:`oldest`).
    """

    def __init__(self, key: bytes, oldest: int) -> None:
        if len(key) != 32:
            raise ValueError("a MAVLink signing key is 32 bytes")
        self.key = key
        self.oldest = oldest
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
            True when the signature is right, the stamp not before :attr:`oldest` and newer
            than the stream's last; the stream's stamp is then advanced.
        """
        digest = hashlib.sha256(self.key + bytes(frame[:-_SIG_LEN])).digest()
        if digest[:_SIG_LEN] != bytes(frame[-_SIG_LEN:]):
            self.rejected["signature"] += 1
            return False
        stamp = int.from_bytes(frame[_STAMP], "little")
        if stamp < self.oldest:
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
        mav.signing.timestamp = self.oldest
        mav.signing.allow_unsigned_callback = None
        mav.check_signature = self.check  # type: ignore[method-assign]

    def sender(self, link_id: int) -> WallClockSigning:
        """The outgoing signing state of one link, from :attr:`oldest` on (the wall clock when
        later).

        Parameters
        ----------
        link_id : int
            The link's id in its signatures (0..255).

        Returns
        -------
        WallClockSigning
            To be shared by the link's pymavlink encoders.
        """
        return WallClockSigning(self.key, link_id, self.oldest)
