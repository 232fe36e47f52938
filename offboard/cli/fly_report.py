"""What ``sls fly`` shows and leaves: the live progress line, and the report after the flight.

The report is the ``summary`` record of the flight log (:mod:`offboard.flight.summary`, with
the flight's ``outcome`` and the airframes flown), the same record as ``summary.json``, a few
printed lines, and the PNG plots (:mod:`offboard.flight.plots`).
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path
from typing import Any

from airframe import Airframe
from offboard.flight.guidance import CascadedGuidance, MotorGuidance
from offboard.flight.log import FlightLog, read_log
from offboard.flight.summary import format_summary, outcome, summarize

PROGRESS_S = 0.1  # wall clock between updates of the progress line


class Progress:
    """The live progress line (stderr, ``\\r``, at most one update per :data:`PROGRESS_S`).

    Attributes
    ----------
    shown : bool
        Whether a line has been written (the caller ends it with a newline).
    """

    def __init__(self) -> None:
        self._last = 0.0
        self.shown = False

    def __call__(self, t: float, mode: str, rec: dict[str, Any]) -> None:
        """Show the flight's state, unless the last update is too recent.

        Parameters
        ----------
        t : float
            Flight time, s.
        mode : str
            The autopilot's mode.
        rec : dict
            The step's record: ``err`` the load's position error, m; ``u`` (when there)
            [ubar (N), tau (N m)].
        """
        now = time.monotonic()
        if now - self._last < PROGRESS_S:
            return
        self._last = now
        thrust = f"{rec['u'][0]:6.2f} N" if "u" in rec else "   n/a"
        sys.stderr.write(f"\rt {t:7.2f} s  {mode:<9} load error {100 * rec['err']:6.2f} cm  "
                         f"thrust {thrust}")
        sys.stderr.flush()
        self.shown = True


def airframe_record(airframe: Airframe | None) -> dict[str, str] | None:
    """An airframe as the flight's records name it.

    Parameters
    ----------
    airframe : Airframe or None
        The airframe, or None where it is not known (another autopilot's vehicle).

    Returns
    -------
    dict or None
        ``name`` and ``source`` (the file, or ``<packaged default.toml>``); None for None.
    """
    return None if airframe is None else {"name": airframe.name, "source": airframe.source}


def report(out: Path, log: FlightLog, guidance: MotorGuidance | CascadedGuidance, status: int,
           reason: str | None, no_plots: bool, airframes: dict[str, Any]) -> int:
    """Write the summary (log record, ``summary.json``, printed) and the plots.

    Parameters
    ----------
    out : Path
        The flight's output folder.
    log : FlightLog
        The flight's log (flushed and read back here; the caller closes it).
    guidance : MotorGuidance, RateGuidance or CascadedGuidance
        What flew OFFBOARD (its plan says from when the figures count, s).
    status : int
        The flight's exit status.
    reason : str or None
        Why the flight ended early, or None.
    no_plots : bool
        Write no PNG plots.
    airframes : dict
        ``airframe`` (the controller's) and ``sim_airframe`` (the simulated vehicle's, None
        where not known), as :func:`airframe_record` gives them, added to the summary.

    Returns
    -------
    int
        ``status``.
    """
    log.flush()
    records = read_log(log.path)
    metrics_from = guidance.plan.metrics_from if guidance.plan else 0.0
    summary = summarize(records, metrics_from)
    summary.update(outcome(status, reason, records))
    summary.update(airframes)
    log.write("summary", records[-1]["t"] if records else math.nan, **summary)
    written = read_log(log.path)[-1]  # as logged: strict JSON, non-finite figures as null
    (out / "summary.json").write_text(json.dumps(written, indent=1) + "\n")
    print(format_summary(summary))
    if not no_plots:
        from offboard.flight.plots import plot_flight

        for path in plot_flight(records, log.tlog.path, out):
            print(f"wrote {path}")
    print(f"log: {out / 'flight.jsonl'}, MAVLink frames: {log.tlog.path}")
    return status
