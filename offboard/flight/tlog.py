"""The MAVLink telemetry log (``.tlog``): every frame the client received and sent, raw.

The format QGroundControl and MAVProxy write: each frame preceded by the time it was received or
sent, microseconds since the Unix epoch as 8 bytes big-endian. pymavlink reads it
(``mavutil.mavlink_connection("flight.tlog")``, :func:`read_tlog`), as do MAVExplorer and
QGroundControl's log replay. The frames carry the autopilot's own clock (``time_usec``,
``time_boot_ms``); in lockstep that is simulated time.

The stamps are the wall clock's until :meth:`Tlog.follow` gives the log another clock, the
client's the autopilot's: from its first reading on, a frame is stamped with that clock anchored
to the wall clock of that moment (``wall at the anchor + clock - clock at the anchor``). Against a
lockstep simulator the stamps are then simulated time with a date of the flight, so that
MAVLink tools that time a flight from the stamps (``mavflighttime``, a replay's pace) count
simulated seconds; against a real-time autopilot both clocks run at the same pace.

Frames are collected in memory and written with the JSON-lines log (:class:`FlightLog` flushes
both), so a control cycle only appends bytes to a list.
"""

from __future__ import annotations

import math
import os
import struct
import time
from collections.abc import Callable
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

_STAMP = struct.Struct(">Q")


class Tlog:
    """An open ``.tlog`` file; :meth:`flush` writes what was collected.

    Parameters
    ----------
    path : str or Path
        The file (created or overwritten; its folder must exist).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._f = self.path.open("wb")
        self._pending: list[bytes] = []
        self.frames_logged = 0
        self._clock: Callable[[], float] | None = None
        self._anchor_us: int | None = None  # wall µs minus clock µs at the first reading

    def follow(self, clock: Callable[[], float]) -> None:
        """Stamp frames with ``clock`` from its first finite reading on (module docstring).

        Parameters
        ----------
        clock : callable
            Returns the time to stamp with, s (not finite while it has none yet: the wall
            clock stamps meanwhile); it must not go back.
        """
        self._clock, self._anchor_us = clock, None

    def _stamp(self) -> bytes:
        """The stamp of a frame logged now."""
        if self._clock is not None:
            t = self._clock()
            if math.isfinite(t):
                t_us = round(t * 1e6)
                if self._anchor_us is None:
                    self._anchor_us = int(time.time() * 1e6) - t_us
                return _STAMP.pack(self._anchor_us + t_us)
        return _STAMP.pack(int(time.time() * 1e6))

    def frames(self, data: bytes, spans: list[tuple[int, int]]) -> None:
        """Log several frames of one buffer, all stamped now (ignored once closed).

        Parameters
        ----------
        data : bytes
            The buffer holding the frames.
        spans : list of (int, int)
            Byte ranges ``(a, b)``: one frame is ``data[a:b]``.
        """
        if self._f.closed:
            return
        stamp = self._stamp()
        pending = self._pending
        for a, b in spans:
            pending.append(stamp)
            pending.append(data[a:b])
        self.frames_logged += len(spans)

    def frame(self, buf: bytes) -> None:
        """Log one frame, stamped now (ignored once closed).

        Parameters
        ----------
        buf : bytes
            The MAVLink frame as sent or received.
        """
        if self._f.closed:
            return
        self._pending.append(self._stamp())
        self._pending.append(bytes(buf))
        self.frames_logged += 1

    def flush(self) -> None:
        """Write and flush the frames collected so far."""
        if self._pending and not self._f.closed:
            self._f.write(b"".join(self._pending))
            self._f.flush()
            self._pending.clear()

    def close(self) -> None:
        """Flush and close the file (further frames are ignored)."""
        if not self._f.closed:
            self.flush()
            self._f.close()


def read_tlog(path: str | Path) -> list[tuple[float, object]]:
    """Every message of a ``.tlog``, in file order.

    A torn last frame (the writer was killed mid-write) is skipped, as is anything pymavlink
    reads as bad data.

    Parameters
    ----------
    path : str or Path
        The ``.tlog`` file.

    Returns
    -------
    list of (float, MAVLink_message)
        Each message's stamp (s since the Unix epoch) and the pymavlink message.
    """
    conn = mavutil.mavlink_connection(str(path), dialect="common", robust_parsing=True)
    out = []
    try:
        while True:
            msg = conn.recv_msg()
            if msg is None:
                return out
            if msg.get_type() != "BAD_DATA":
                out.append((float(getattr(msg, "_timestamp", 0.0)), msg))
    finally:
        conn.close()
