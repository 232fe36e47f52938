"""Thrust-stand CSV files (RCbenchmark/Tyto exports or plain columns) read into SI points."""

from __future__ import annotations

import csv
import io
import math
import re
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

G0 = 9.80665  # standard gravity, m/s², for gram-force and kilogram-force
THRUST_UNITS = {"gf": G0 * 1e-3, "kgf": G0, "n": 1.0, "lbf": 4.4482216152605,
                "ozf": 0.27801385095378125}
MIN_POINTS = 4


class CalibrationError(ValueError):
    """Bad calibration input; the message says what and where, on one line."""


@dataclass(frozen=True)
class StandData:
    """One stand run, sorted by command.

    Attributes
    ----------
    source : str
        Where the run came from (file name, or several joined by `` + ``).
    pwm_us : ndarray, shape (n,)
        ESC commands, µs.
    thrust_n : ndarray, shape (n,)
        Thrust, N.
    torque_nm : ndarray, shape (n,), or None
        Torque, N·m, NaN in a row without it; None where the run has no torque column.
    """

    source: str
    pwm_us: np.ndarray
    thrust_n: np.ndarray
    torque_nm: np.ndarray | None


_HEADER = re.compile(r"^(?P<name>[^()]*?)\s*\((?P<unit>[^()]*)\)\s*$")


def _column_kind(header: str, source: str) -> tuple[str, float] | None:
    """('pwm'|'thrust'|'torque', factor to SI) for a recognized header, else None."""
    h = header.strip()
    plain = {"pwm_us": ("pwm", 1.0), "thrust_n": ("thrust", 1.0), "torque_nm": ("torque", 1.0)}
    if h.lower() in plain:
        return plain[h.lower()]
    m = _HEADER.match(h)
    if not m:
        return None
    name, unit = m["name"].strip().lower(), m["unit"].strip()
    if name == "esc signal":
        if unit in ("µs", "μs", "us"):
            return ("pwm", 1.0)
        raise CalibrationError(f"{source}: column {h!r}: unknown unit {unit!r} (expected µs)")
    if name == "thrust":
        if unit.lower() in THRUST_UNITS:
            return ("thrust", THRUST_UNITS[unit.lower()])
        raise CalibrationError(f"{source}: column {h!r}: unknown unit {unit!r} "
                               "(expected gf, kgf, N, lbf or ozf)")
    if name == "torque":
        if re.sub(r"[\s·.*⋅]", "", unit).lower() == "nm":
            return ("torque", 1.0)
        raise CalibrationError(f"{source}: column {h!r}: unknown unit {unit!r} (expected N·m)")
    return None


# Plausible magnitudes: an ESC command is a pulse of at most a few ms; the largest stands measure
# about 1.5 kN and 100 N·m. Beyond these a value is a corrupt cell, and it would overflow the fits.
PWM_RANGE_US = (0.0, 10_000.0)
THRUST_LIMIT_N = 1e5
TORQUE_LIMIT_NM = 1e4


def _number(cell: str, where: str) -> float:
    try:
        v = float(cell)
    except ValueError:
        raise CalibrationError(f"{where}: not a number: {cell.strip()!r}") from None
    if not math.isfinite(v):
        raise CalibrationError(f"{where}: not a finite number: {cell.strip()!r}")
    return v


def _check_range(values: np.ndarray, lo: float, hi: float, unit: str, lines: np.ndarray,
                 source: str, column: str) -> None:
    """Refuse the first of ``values`` (SI, shape (n,)) outside [lo, hi], naming its line."""
    bad = np.flatnonzero((values < lo) | (values > hi))
    if bad.size:
        i = int(bad[0])
        raise CalibrationError(f"{source}: line {int(lines[i])}, {column}: {values[i]:g} {unit} "
                               f"is outside the plausible range {lo:g} to {hi:g} {unit}")


def _parse(lines: Iterable[str], source: str) -> StandData:
    """Read CSV ``lines`` (header first; blank rows skipped) one row at a time."""
    reader = csv.reader(lines)
    isfinite = math.isfinite
    try:
        header = next((r for r in reader if any(c.strip() for c in r)), None)
        if header is None:
            raise CalibrationError(f"{source}: empty file")
        header[0] = header[0].lstrip("\ufeff")
        cols: dict[str, tuple[int, float, str]] = {}
        for i, name in enumerate(header):
            kind = _column_kind(name, source)
            if kind is None:
                continue
            if kind[0] in cols:
                raise CalibrationError(f"{source}: more than one {kind[0]} column "
                                       f"({cols[kind[0]][2]!r}, {name.strip()!r})")
            cols[kind[0]] = (i, kind[1], name.strip())
        for need, expect in (("pwm", "'ESC signal (µs)' or 'pwm_us'"),
                             ("thrust", "'Thrust (gf|kgf|N)' or 'thrust_N'")):
            if need not in cols:
                found = ", ".join(repr(h.strip()) for h in header if h.strip()) or "none"
                raise CalibrationError(f"{source}: no {need} column (expected {expect}; "
                                       f"found {found})")
        ip, it = cols["pwm"][0], cols["thrust"][0]
        iq = cols["torque"][0] if "torque" in cols else None
        where = {k: f"column {name!r}" for k, (_, _, name) in cols.items()}
        pwm: list[float] = []
        thrust: list[float] = []
        torque: list[float] = []
        lineno: list[int] = []
        for row in reader:
            n = len(row)
            cp = row[ip].strip() if ip < n else ""
            ct = row[it].strip() if it < n else ""
            if not cp or not ct:
                continue
            cq = row[iq].strip() if iq is not None and iq < n else ""
            try:
                vp, vt, vq = float(cp), float(ct), (float(cq) if cq else 0.0)
                ok = isfinite(vp) and isfinite(vt) and isfinite(vq)
            except ValueError:
                ok = False
            if not ok:  # say which cell, in column order of the checks
                at = f"{source}: line {reader.line_num}"
                _number(cp, f"{at}, {where['pwm']}")
                _number(ct, f"{at}, {where['thrust']}")
                if cq:
                    _number(cq, f"{at}, {where['torque']}")
            pwm.append(vp)
            thrust.append(vt)
            torque.append(vq if cq else math.nan)
            lineno.append(reader.line_num)
    except csv.Error as exc:
        raise CalibrationError(f"{source}: line {reader.line_num}: not readable as CSV "
                               f"({exc})") from None
    if len(pwm) < MIN_POINTS:
        raise CalibrationError(f"{source}: only {len(pwm)} usable rows (need at least "
                               f"{MIN_POINTS} with both ESC signal and thrust)")
    lines_a = np.asarray(lineno)
    w = np.asarray(pwm)
    T = np.asarray(thrust) * cols["thrust"][1]
    tq = np.asarray(torque)
    _check_range(w, *PWM_RANGE_US, "µs", lines_a, source, where["pwm"])
    _check_range(T, -THRUST_LIMIT_N, THRUST_LIMIT_N, "N", lines_a, source, where["thrust"])
    if iq is not None:
        _check_range(np.nan_to_num(tq), -TORQUE_LIMIT_NM, TORQUE_LIMIT_NM, "N·m", lines_a,
                     source, where["torque"])
    order = np.argsort(w, kind="stable")
    tq = tq[order]
    return StandData(source, w[order], T[order], tq if np.isfinite(tq).any() else None)


def parse_stand_csv(text: str, source: str) -> StandData:
    """Parse an RCbenchmark/Tyto export or a plain ``pwm_us,thrust_N[,torque_Nm]`` CSV.

    Parameters
    ----------
    text : str
        The whole file, decoded (a leading byte-order mark is ignored).
    source : str
        Name used in error messages and in the result.

    Returns
    -------
    StandData
        The usable rows, sorted by command. Time and memory are linear in the file size.

    Raises
    ------
    CalibrationError
        One line naming the file and, for a bad cell, its line and column.
    """
    return _parse(io.StringIO(text.lstrip("\ufeff")), source)


def read_stand_csv(path: str | Path) -> StandData:
    """Read one stand file (UTF-8, with or without BOM) row by row.

    Parameters
    ----------
    path : str or Path
        The CSV file.

    Returns
    -------
    StandData
        As :func:`parse_stand_csv`; ``source`` is the file name.

    Raises
    ------
    CalibrationError
        Missing, unreadable or non-UTF-8 file, or bad content (one line).
    """
    p = Path(path)
    try:
        with p.open(encoding="utf-8-sig", newline="") as f:
            return _parse(f, p.name)
    except FileNotFoundError:
        raise CalibrationError(f"{p}: no such file") from None
    except UnicodeDecodeError:
        raise CalibrationError(f"{p}: not UTF-8 text (expected a CSV export)") from None
    except OSError as exc:
        raise CalibrationError(f"{p}: cannot read ({exc.strerror})") from None
