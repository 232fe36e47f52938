"""The flight log: JSON lines, one record per line, written incrementally, beside a ``.tlog``.

Every line is one JSON object with a ``kind`` and the simulated/autopilot time ``t`` (s):

- ``header``: what was flown (controller, trajectory, rate, cable length, command line).
- ``tel``: one low-rate telemetry message as received, decoded (HEARTBEAT, EXTENDED_SYS_STATE,
  HOME_POSITION, COMMAND_ACK, STATUSTEXT; see :mod:`offboard.mavlink_client`).
- ``cmd``: one COMMAND_LONG sent: ``msg``, ``command`` and ``params``.
- ``step``: one control step: ``phase``, thesis state ``x`` (16,), load reference ``ref``
  (p1, p2, p3, ψ), tracking error ``err`` (m), controller input ``u`` (4,) or vehicle setpoint,
  motor commands ``W`` (4,), ``sat``, ``degraded``, ``status``, ``cable_angle`` (rad).
- ``event``: a phase change, a warning or an abort (``text``).
- ``summary``: the flight's figures, written last.

Every MAVLink frame received and sent — each telemetry sample (vehicle and load ODOMETRY at the
control rate) and each command (SET_ACTUATOR_CONTROL_TARGET, SET_POSITION_TARGET_LOCAL_NED) —
goes raw into the ``.tlog`` of the same name (:mod:`offboard.tlog`), which MAVLink tools read.

Non-finite numbers are written as ``null`` so that every line is strict JSON. The per-cycle
``step`` records are formatted by the fast path (:meth:`FlightLog.record` with
:func:`numbers`): numbers with 10 significant digits — the telemetry and the commands travel
as float32 (about 7 digits) on the wire.

Durability: records and frames are collected in memory and handed to the operating system
(written and flushed) at least every :data:`FLUSH_S` of wall-clock time, at once for ``header``,
``event`` and ``summary`` records (phase changes, aborts), and on :meth:`FlightLog.close`. An
exception, Ctrl-C, an abort or a dead simulator therefore loses nothing; a hard kill of the
client process itself (SIGKILL, SIGTERM without a handler, a power cut) loses at most the last
:data:`FLUSH_S` and can leave a torn last line or frame, which :func:`read_log` and
:func:`offboard.tlog.read_tlog` skip.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from offboard.tlog import Tlog

FORMAT = "sls-flight-log/1"
FLUSH_S = 0.1  # wall-clock s: the longest a record waits in memory
_FLUSH_KINDS = frozenset({"header", "event", "summary"})  # handed to the OS at once


def _clean(v: Any) -> Any:
    """``v`` with arrays as lists and non-finite floats as None."""
    t = type(v)
    if t is float:
        return v if math.isfinite(v) else None
    if t in _PLAIN:
        return v
    if t is np.ndarray:
        v, t = v.tolist(), list
    if t is list or t is tuple:
        return [(x if math.isfinite(x) else None) if type(x) is float else _clean(x) for x in v]
    if t is dict:
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, np.generic):
        return _clean(v.item())
    return v


_PLAIN = (int, bool, str, type(None))


@lru_cache(maxsize=64)
def _format(n: int) -> str:
    """%-format of n numbers with 10 significant digits, as a JSON array."""
    return "[" + ",".join(["%.10g"] * n) + "]"


def numbers(values: Sequence[float]) -> str:
    """A JSON array of floats (10 significant digits; NaN and ±inf as ``null``)."""
    out = _format(len(values)) % tuple(values)
    if "n" in out:  # "nan" or "inf": only non-finite values contain an n
        out = "[" + ",".join(map(number, values)) + "]"
    return out


def number(value: float) -> str:
    """One float as JSON (10 significant digits; NaN and ±inf as ``null``)."""
    return f"{value:.10g}" if math.isfinite(value) else "null"


@lru_cache(maxsize=256)
def text(value: str) -> str:
    """A string as JSON (cached: the fast path logs the same few mode and status names)."""
    return json.dumps(value)


def _generic(value: Any) -> str:
    return json.dumps(_clean(value), separators=(",", ":"), allow_nan=False)


def _array(value: np.ndarray) -> str:
    return numbers(value.tolist()) if value.ndim == 1 and value.dtype.kind == "f" else \
        _generic(value)


def _sequence(value: Sequence[Any]) -> str:
    if all(type(v) is float for v in value):
        return numbers(value)
    return _generic(value)


_ENCODERS = {float: number, bool: lambda v: "true" if v else "false", int: str, str: text,
             np.ndarray: _array, list: _sequence, tuple: _sequence}


_NUMBER, _BOOL, _TEXT, _NONE, _ARRAY, _SEQUENCE = range(6)


@dataclass(frozen=True)
class _Template:
    """A record as one %-format: ``fmt`` with a slot for t and for each number, and per field
    how its value fills the slots (``how``, and the length of arrays and sequences)."""

    fmt: str
    fields: tuple[tuple[int, int], ...]

    def render(self, t: float, values: Iterable[Any]) -> str | None:
        """The record's line, or None where the values do not fit (another length, an element
        that is not a number) or a number is not finite (JSON wants ``null`` there)."""
        flat: list[Any] = [t]
        for (how, n), v in zip(self.fields, values):
            if how == _NUMBER:
                flat.append(v)
            elif how in (_ARRAY, _SEQUENCE):
                seq = v.tolist() if how == _ARRAY else v
                if len(seq) != n:
                    return None
                flat += seq
            elif how == _BOOL:
                flat.append("true" if v else "false")
            elif how == _TEXT:
                flat.append(text(v))
        try:
            line = self.fmt % tuple(flat)
        except TypeError:
            return None
        # non-finite numbers print as nan/inf (a text holding those letters only costs the
        # slow path)
        return None if "nan" in line or "inf" in line else line


def _template(kind: str, fields: dict[str, Any]) -> _Template | None:
    """The template for a record of ``kind`` with these fields, or None when one of them is
    of a kind the template does not handle."""
    def esc(v: str) -> str:
        return v.replace("%", "%%")

    parts = [esc(f'{{"kind":{text(kind)},"t":') + "%.10g"]
    how: list[tuple[int, int]] = []
    for key, v in fields.items():
        name = esc(f'"{key}":')
        t = type(v)
        if t is float or t is int:
            parts.append(name + ("%.10g" if t is float else "%d"))
            how.append((_NUMBER, 1))
        elif t is bool or t is str:
            parts.append(name + "%s")
            how.append((_BOOL if t is bool else _TEXT, 1))
        elif v is None:
            parts.append(name + "null")
            how.append((_NONE, 0))
        elif t is np.ndarray and v.ndim == 1 and v.dtype.kind == "f":
            parts.append(name + _format(v.size))
            how.append((_ARRAY, v.size))
        elif (t is list or t is tuple) and all(type(x) is float for x in v):
            parts.append(name + _format(len(v)))
            how.append((_SEQUENCE, len(v)))
        else:
            return None
    return _Template(",".join(parts) + "}", tuple(how))


class FlightLog:
    """An open log file; records go to the OS at least every :data:`FLUSH_S` (see the module
    docstring for what that guarantees)."""

    def __init__(self, path: str | Path, flush_s: float = FLUSH_S) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = self.path.open("w", encoding="utf-8")
        self.tlog = Tlog(self.path.with_suffix(".tlog"))  # the raw frames, flushed with it
        self._pending: list[str] = []
        self._templates: dict[tuple, _Template | None] = {}  # see record()
        self._flush_s = float(flush_s)
        self._next_flush = time.monotonic() + self._flush_s
        self.records = 0

    def write(self, kind: str, t: float, **fields: Any) -> None:
        """Append a record of ``kind`` at time ``t`` (s) with ``fields`` (numbers, arrays, text)."""
        rec = {"kind": kind, "t": t, **fields}
        line = json.dumps(_clean(rec), separators=(",", ":"), allow_nan=False)
        self.line(line, flush=kind in _FLUSH_KINDS)

    def record(self, kind: str, t: float, **fields: Any) -> None:
        """:meth:`write` for the per-cycle records, without the generic JSON encoder: fields
        are floats, ints, bools, strings, None or 1-D float arrays/lists/tuples (anything else
        goes through the generic encoder). The record is one ``%`` format of a template made
        once per kind, field names and types (see :func:`_template`)."""
        values = fields.values()
        key = (kind, *fields, *map(type, values))
        tpl = self._templates.get(key)
        if tpl is None:
            tpl = self._templates[key] = _template(kind, fields)
        line = tpl.render(t, values) if tpl is not None else None
        if line is None:
            line = self._format_record(kind, t, fields)
        self.line(line, flush=kind in _FLUSH_KINDS)

    def _format_record(self, kind: str, t: float, fields: dict[str, Any]) -> str:
        """One record field by field (non-finite numbers, shapes the template does not fit)."""
        parts = [f'{{"kind":{text(kind)},"t":{number(t)}']
        for key, value in fields.items():
            encode = _ENCODERS.get(type(value), _generic)
            parts.append(f'"{key}":{encode(value)}')
        return ",".join(parts) + "}"

    def line(self, line: str, flush: bool = False) -> None:
        """Append one record already formatted as a JSON object (no newline); ``flush``: hand
        it and everything before it to the OS now."""
        if self._f.closed:
            return
        self._pending.append(line)
        self.records += 1
        if flush or time.monotonic() >= self._next_flush:
            self.flush()

    def flush(self) -> None:
        """Write and flush the records (and the tlog's frames) collected so far."""
        if self._pending and not self._f.closed:
            self._pending.append("")
            self._f.write("\n".join(self._pending))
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

    Raises ValueError if any other line is not a JSON object with a ``kind``.
    """
    lines = Path(path).read_text(encoding="utf-8").split("\n")
    out = []
    for i, line in enumerate(lines):
        if not line:
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            if i == len(lines) - 1:  # no newline yet: the last write was cut
                break
            raise ValueError(f"{path}: line {i + 1} is not JSON") from None
        if not isinstance(rec, dict) or "kind" not in rec:
            raise ValueError(f"{path}: line {i + 1} is not a log record")
        out.append(rec)
    return out


def column(records: list[dict[str, Any]], kind: str, key: str) -> np.ndarray:
    """``key`` of every record of ``kind`` as a float array (null → NaN); shape (N,) or (N, k)."""
    vals = [r.get(key) for r in records if r["kind"] == kind]
    if not vals:
        return np.zeros(0)
    return np.array([[np.nan if x is None else x for x in v] if isinstance(v, list)
                     else (np.nan if v is None else v) for v in vals], dtype=float)
