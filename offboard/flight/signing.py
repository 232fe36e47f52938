"""MAVLink 2 signing of the client's link: every frame sent is signed, only frames signed with
the same key are taken.

The client's stamps follow the wall clock (:class:`mavwire.signing.WallClockSigning`), so a
simulator or autopilot that refuses frames stamped before its own start takes them whenever it
was started. Received frames are checked signature first, stamp second
(:class:`mavwire.signing.SigningGuard`); a new stream's first stamp may be at most
:data:`NEW_STREAM_SLACK_S` behind the client's start (as pymavlink allows).

The key is read from a file (:func:`mavwire.keyfile.read_key_file`: 64 hexadecimal digits or 32
raw bytes, mode 0600 or stricter); it is never logged.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from mavwire.signing import STAMPS_PER_S, SigningGuard, signing_now

NEW_STREAM_SLACK_S = 60.0  # how far before the client's start a new stream's first stamp may be
LINK_ID = 0  # the client's one link


class LinkSigning(SigningGuard):
    """The signing state of the client's link: the key, the outgoing stamp, the streams' last
    stamps.

    Parameters
    ----------
    key : bytes
        The 32-byte secret key.

    Attributes
    ----------
    rejected : dict[str, int]
        Signed frames refused so far, by reason (:class:`~mavwire.signing.SigningGuard`);
        unsigned ones pymavlink refuses on its own.
    """

    def __init__(self, key: bytes) -> None:
        super().__init__(key, signing_now() - int(NEW_STREAM_SLACK_S * STAMPS_PER_S))

    def attach(self, sender: mavlink.MAVLink, receiver: mavlink.MAVLink) -> None:
        """Have a pymavlink encoder sign what it packs (link :data:`LINK_ID`) and a pymavlink
        parser check what it decodes (refusing unsigned frames).

        Parameters
        ----------
        sender, receiver : MAVLink
            The link's encoder and parser.
        """
        sender.signing = self.sender(LINK_ID)
        self.attach_receiver(receiver)
