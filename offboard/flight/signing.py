"""MAVLink 2 signing of the client's link: every frame sent is signed, only frames signed with
the same key are taken.

A signed frame carries a 48-bit time stamp (10 µs units since 2015-01-01 UTC) and a link id; a
receiver takes it only when its stamp is newer than the last one taken on the same *stream*
(link id, system, component). The client's stamps follow the wall clock (never behind it), so
a simulator or autopilot that refuses frames stamped before its own start takes them whenever
it was started. Received frames are checked signature first, stamp second, so that a forged
frame with a far-future stamp cannot lock the rightful sender out (pymavlink's own check
records the stamp before it looks at the signature); a new stream's first stamp may be at most
:data:`NEW_STREAM_SLACK_S` behind the client's start (as pymavlink allows).

The key is read from a file (:func:`mavwire.keyfile.read_key_file`: 64 hexadecimal digits or 32
raw bytes, mode 0600 or stricter); it is never logged.
"""

from __future__ import annotations

import hashlib
import time
from typing import Any

SIGNING_EPOCH = 1420070400  # 2015-01-01 00:00:00 UTC, Unix time
NEW_STREAM_SLACK_S = 60.0  # how far before the client's start a new stream's first stamp may be
LINK_ID = 0  # the client's one link
_SIG_LEN = 6
_STAMP = slice(-12, -6)
_LINK_AT = -13


def signing_now() -> int:
    """The current MAVLink signing time stamp.

    Returns
    -------
    int
        10 µs units since 2015-01-01 00:00:00 UTC.
    """
    return int((time.time() - SIGNING_EPOCH) * 1e5)


class LinkSigning:
    """The signing state of one link: the key, the outgoing stamp, the streams' last stamps.

    Parameters
    ----------
    key : bytes
        The 32-byte secret key.

    Attributes
    ----------
    rejected : int
        Signed frames refused so far (wrong key or altered, replayed, too old); unsigned ones
        pymavlink refuses on its own.
    """

    def __init__(self, key: bytes) -> None:
        if len(key) != 32:
            raise ValueError("a MAVLink signing key is 32 bytes")
        self.key = key
        self._oldest = signing_now() - int(NEW_STREAM_SLACK_S * 1e5)
        self._streams: dict[tuple[int, int, int], int] = {}
        self.rejected = 0

    def attach(self, sender: Any, receiver: Any) -> None:
        """Have a pymavlink encoder sign what it packs and a pymavlink parser check what it
        decodes (refusing unsigned frames).

        Parameters
        ----------
        sender, receiver : pymavlink ``MAVLink``
            The link's encoder and parser.
        """
        for mav in (sender, receiver):
            mav.signing.secret_key = self.key
            mav.signing.link_id = LINK_ID
            mav.signing.timestamp = signing_now()
        sender.signing.sign_outgoing = True
        receiver.signing.allow_unsigned_callback = None
        receiver.check_signature = self.check

    @staticmethod
    def stamp(sender: Any) -> None:
        """Bring the encoder's next stamp up to the wall clock (call before packing a frame).

        Parameters
        ----------
        sender : pymavlink ``MAVLink``
            The link's encoder.
        """
        now = signing_now()
        if sender.signing.timestamp < now:
            sender.signing.timestamp = now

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
            True when the signature is right and the stamp newer than its stream's last (and
            not older than the client's start less :data:`NEW_STREAM_SLACK_S` for a new
            stream); the stream's stamp then advances.
        """
        digest = hashlib.sha256(self.key + bytes(frame[:-_SIG_LEN])).digest()
        stamp = int.from_bytes(frame[_STAMP], "little")
        stream = (frame[_LINK_AT], src_system, src_component)
        last = self._streams.get(stream, self._oldest - 1)
        if digest[:_SIG_LEN] != bytes(frame[-_SIG_LEN:]) or stamp <= last:
            self.rejected += 1
            return False
        self._streams[stream] = stamp
        return True
