"""MAVLink 2 signing as the emulated autopilot checks it: one replay state for all its links.

:class:`SigningState` keeps the accepted-stamp table (:class:`mavwire.signing.SigningGuard`)
once for the whole simulator, not per link, so a frame accepted on the offboard link is refused
when it is replayed to the GCS link (same stream, stamp not newer); and it refuses every frame
stamped before the simulator started, so frames captured before a restart are refused after it,
with nothing persisted.
"""

from __future__ import annotations

from mavwire.signing import SigningGuard, signing_now


class SigningState(SigningGuard):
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
        The simulator's start, as a signing time stamp: every link signs from it on.
    rejected : dict[str, int]
        Signed frames refused, by reason (:class:`~mavwire.signing.SigningGuard`;
        ``before_start``: stamped before :attr:`start`).
    """

    def __init__(self, key: bytes, start: int | None = None) -> None:
        self.start = signing_now() if start is None else start
        super().__init__(key, self.start)
