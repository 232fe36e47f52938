"""The flight log: JSON lines, one record per line, written incrementally, beside a ``.tlog``.

Every line is one JSON object with a ``kind`` and the simulated/autopilot time ``t`` (s):

- ``header``: what was flown (controller, trajectory, rate, cable length, command line).
- ``tel``: one low-rate telemetry message as received, decoded (HEARTBEAT, EXTENDED_SYS_STATE,
  HOME_POSITION, COMMAND_ACK, STATUSTEXT; see :mod:`offboard.flight.telemetry`).
- ``cmd``: one COMMAND_LONG sent: ``msg``, ``command`` and ``params``.
- ``step``: one control step: ``phase``, thesis state ``x`` (16,), load reference ``ref``
  (p1, p2, p3, ψ), tracking error ``err`` (m), controller input ``u`` (4,) or vehicle setpoint,
  motor commands ``W`` (4,), ``sat``, ``degraded``, ``status``, ``cable_angle`` (rad).
- ``event``: a phase change, a warning or an abort (``text``).
- ``summary``: the flight's figures, written last.

Every MAVLink frame received and sent — each telemetry sample (vehicle and load ODOMETRY at the
control rate) and each command (SET_ACTUATOR_CONTROL_TARGET, SET_POSITION_TARGET_LOCAL_NED) —
goes raw into the ``.tlog`` of the same name (:mod:`offboard.flight.tlog`), which MAVLink tools
read.

Numbers are written as the shortest text that reads back to the same float (so a log read back
holds exactly what the client computed), non-finite ones as ``null`` so that every line is strict
JSON. Records are encoded by orjson, which does that for floats, NumPy arrays and scalars alike,
in a few microseconds per control step.

Durability: records and frames are collected in memory and handed to the operating system
(written and flushed) at least every :data:`FLUSH_S` of wall-clock time, at once for ``header``,
``event`` and ``summary`` records (phase changes, aborts), and on :meth:`FlightLog.close`. An
exception, Ctrl-C, an abort or a dead simulator therefore loses nothing; a hard kill of the
client process itself (SIGKILL, SIGTERM without a handler, a power cut) loses at most the last
:data:`FLUSH_S` and can leave a torn last line or frame, which :func:`read_log` and
:func:`offboard.flight.tlog.read_tlog` skip.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import orjson

from offboard.flight.tlog import Tlog

FORMAT = "sls-flight-log/1"
FLUSH_S = 0.1  # wall-clock s: the longest a record waits in memory
_FLUSH_KINDS = frozenset({"header", "event", "summary"})  # handed to the OS at once
_OPTIONS = orjson.OPT_SERIALIZE_NUMPY  # arrays and NumPy scalars as numbers (NaN as null)


def encode(kind: str, t: float, fields: dict[str, Any]) -> bytes:
    """One record as a line of strict JSON (no newline).

    Parameters
    ----------
    kind : str
        The record's kind (``header``, ``tel``, ``cmd``, ``step``, ``event``, ``summary``).
    t : float
        Simulated/autopilot time, s.
    fields : dict of str to object
        The record's other fields: numbers, bools, strings, None, lists, tuples, dicts or
        NumPy arrays/scalars.

    Returns
    -------
    bytes
        The JSON object (non-finite numbers as ``null``).

    Raises
    ------
    TypeError
        A field of another type.
    """
    return orjson.dumps({"kind": kind, "t": t, **fields}, option=_OPTIONS)


class FlightLog:
    """An open log file; records go to the OS at least every :data:`FLUSH_S`.

    See the module docstring for what that guarantees. The raw MAVLink frames go to
    :attr:`tlog`, a :class:`~offboard.flight.tlog.Tlog` beside it with the suffix ``.tlog``.

    Parameters
    ----------
    path : str or Path
        The log file (created, with its parent folders; overwritten).
    flush_s : float
        Longest a record waits in memory, s of wall-clock time.
    """

    def __init__(self, path: str | Path, flush_s: float = FLUSH_S) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = self.path.open("wb")
        self.tlog = Tlog(self.path.with_suffix(".tlog"))  # the raw frames, flushed with it
        self._pending: list[bytes] = []
        self._flush_s = float(flush_s)
        self._next_flush = time.monotonic() + self._flush_s
        self.records = 0

    def write(self, kind: str, t: float, **fields: Any) -> None:
        """Append a record (ignored once closed).

        Parameters
        ----------
        kind : str
            The record's kind; ``header``, ``event`` and ``summary`` are flushed at once.
        t : float
            Simulated/autopilot time, s.
        **fields
            The record's fields (numbers, arrays, text; see :func:`encode`).
        """
        if self._f.closed:
            return
        self._pending.append(encode(kind, t, fields))
        self.records += 1
        if kind in _FLUSH_KINDS or time.monotonic() >= self._next_flush:
            self.flush()

    def flush(self) -> None:
        """Write and flush the records (and the tlog's frames) collected so far."""
        if self._pending and not self._f.closed:
            self._pending.append(b"")
            self._f.write(b"\n".join(self._pending))
            self._f.flush()
            self._pending.clear()
        self.tlog.flush()
        self._next_flush = time.monotonic() + self._flush_s

    def close(self) -> None:
        """Flush and close the files (further writes are ignored)."""
        if not self._f.closed:
            self.flush()
            self._f.close()
        self.tlog.close()

    def __enter__(self) -> FlightLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_log(path: str | Path) -> list[dict[str, Any]]:
    """All records of a log; a torn last line (the writer was killed mid-line) is skipped.

    Parameters
    ----------
    path : str or Path
        The log file.

    Returns
    -------
    list of dict
        The records in file order, each with ``kind`` and ``t`` (s).

    Raises
    ------
    ValueError
        Any other line is not a JSON object with a ``kind``.
    """
    lines = Path(path).read_bytes().split(b"\n")
    out = []
    for i, line in enumerate(lines):
        if not line:
            continue
        try:
            rec = orjson.loads(line)
        except orjson.JSONDecodeError:
            if i == len(lines) - 1:  # no newline yet: the last write was cut
                break
            raise ValueError(f"{path}: line {i + 1} is not JSON") from None
        if not isinstance(rec, dict) or "kind" not in rec:
            raise ValueError(f"{path}: line {i + 1} is not a log record")
        out.append(rec)
    return out


def column(records: list[dict[str, Any]], kind: str, key: str) -> np.ndarray:
    """``key`` of every record of ``kind`` as a float array (null → NaN).

    Parameters
    ----------
    records : list of dict
        Log records (:func:`read_log`).
    kind : str
        The records to take.
    key : str
        The field to take from each (missing → NaN).

    Returns
    -------
    ndarray, shape (N,) or (N, k)
        One row per record of ``kind`` (k for list-valued fields), in the field's own unit;
        shape (0,) when there is none.
    """
    vals = [r.get(key) for r in records if r["kind"] == kind]
    if not vals:
        return np.zeros(0)
    return np.array([[np.nan if x is None else x for x in v] if isinstance(v, list)
                     else (np.nan if v is None else v) for v in vals], dtype=float)
