"""The flight log: JSON lines, written and flushed record by record, so a crash loses nothing.

Every line is one JSON object with a ``kind`` and the simulated/autopilot time ``t`` (s):

- ``header``: what was flown (controller, trajectory, rate, cable length, command line).
- ``tel``: one telemetry message as received: ``msg`` (MAVLink name), ``src`` (component id) and
  its decoded fields in SI units (see :mod:`offboard.mavlink_client`).
- ``cmd``: one command sent: ``msg`` and its fields (motor commands ``W``, position targets,
  COMMAND_LONG ``command`` and ``params``).
- ``step``: one control step: ``phase``, thesis state ``x`` (16,), load reference ``ref``
  (p1, p2, p3, ψ), tracking error ``err`` (m), controller input ``u`` (4,) or vehicle setpoint,
  motor commands ``W`` (4,), ``sat``, ``degraded``, ``status``, ``cable_angle`` (rad).
- ``event``: a phase change, a warning or an abort (``text``).
- ``summary``: the flight's figures, written last.

Non-finite numbers are written as ``null`` so that every line is strict JSON.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

FORMAT = "sls-flight-log/1"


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


class FlightLog:
    """An open log file; :meth:`write` appends one record and flushes it to the OS."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = self.path.open("w", encoding="utf-8")
        self.records = 0

    def write(self, kind: str, t: float, **fields: Any) -> None:
        """Append a record of ``kind`` at time ``t`` (s) with ``fields`` (numbers, arrays, text)."""
        if self._f.closed:
            return
        rec = {"kind": kind, "t": t, **fields}
        self._f.write(json.dumps(_clean(rec), separators=(",", ":"), allow_nan=False) + "\n")
        self._f.flush()
        self.records += 1

    def close(self) -> None:
        """Close the file (further writes are ignored)."""
        if not self._f.closed:
            self._f.close()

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
