"""The flight's figures from its log: tracking errors after the transient, cable angle, mixer
saturation, thrust, degraded and singular steps; how the flight ended; and their few lines of
text."""

from __future__ import annotations

import math

import numpy as np


def summarize(records: list[dict], metrics_from: float) -> dict:
    """The flight's figures from its ``step`` records of the OFFBOARD phase.

    Parameters
    ----------
    records : list of dict
        The flight log's records (:func:`offboard.flight.log.read_log`).
    metrics_from : float
        From when on (s after OFFBOARD entry) the tracking figures count.

    Returns
    -------
    dict
        ``steps``, ``offboard_s``, ``metrics_from_s``, ``rms_error_m`` and ``max_error_m``
        (from ``metrics_from`` on), ``max_error_all_m``, ``max_cable_angle_deg``,
        ``saturated_pct``, ``min_thrust_n``, ``degraded_steps``, ``singular_steps``,
        ``finite``; only ``steps`` (0) when no OFFBOARD step was flown.
    """
    steps = [r for r in records if r["kind"] == "step" and r["phase"] == "offboard"]
    if not steps:
        return {"steps": 0}
    tau = np.array([r["tau"] for r in steps])
    err = np.array([np.nan if r["err"] is None else r["err"] for r in steps])
    win = err[tau >= metrics_from - 1e-9]
    thrust = [r["u"][0] for r in steps if r.get("u")]
    finite = all(all(v is not None for v in r["x"]) for r in steps)
    return {
        "steps": len(steps),
        "offboard_s": float(tau[-1]),
        "metrics_from_s": metrics_from,
        "rms_error_m": float(np.sqrt(np.mean(win**2))) if win.size else math.nan,
        "max_error_m": float(np.max(win)) if win.size else math.nan,
        "max_error_all_m": float(np.nanmax(err)),
        "max_cable_angle_deg": math.degrees(max(r["cable_angle"] for r in steps)),
        "saturated_pct": 100.0 * sum(r["sat"] for r in steps) / len(steps),
        "min_thrust_n": float(min(thrust)) if thrust else math.nan,
        "degraded_steps": sum(r["degraded"] for r in steps),
        "singular_steps": sum(r["singular"] for r in steps),
        "finite": finite and bool(np.all(np.isfinite(err))),
    }


def outcome(status: int, reason: str | None, records: list[dict]) -> dict:
    """How the flight ended, as its exit status says.

    Parameters
    ----------
    status : int
        ``sls fly``'s exit status: 0 complete, 1 aborted, 128 + N stopped by signal N.
    reason : str or None
        Why it was aborted or stopped (None for a complete flight).
    records : list of dict
        The flight log's records (:func:`offboard.flight.log.read_log`).

    Returns
    -------
    dict
        ``outcome`` (``complete``, ``aborted`` or ``interrupted``), ``reason``, ``landed``
        (the vehicle was seen landed and disarmed at the end, after an abort too),
        ``complete`` (the outcome is ``complete``) and ``status``.
    """
    kind = "complete" if status == 0 else "aborted" if status == 1 else "interrupted"
    landed = any(r["kind"] == "event" and r["text"] == "phase done" for r in records)
    return {"outcome": kind, "reason": None if kind == "complete" else reason,
            "landed": landed, "complete": kind == "complete", "status": status}


def format_outcome(s: dict) -> str:
    """One line of how the flight ended.

    Parameters
    ----------
    s : dict
        Holding :func:`outcome`'s fields.

    Returns
    -------
    str
        E.g. ``flight aborted: vehicle state stale: ...; landed and disarmed``.
    """
    down = "landed and disarmed" if s["landed"] else "landing not confirmed"
    if s["outcome"] == "complete":
        return f"flight complete; {down}"
    return f"flight {s['outcome']}: {s['reason']}; {down}"


def format_summary(s: dict) -> str:
    """The summary as a few lines of text (n/a where a figure does not apply).

    Parameters
    ----------
    s : dict
        As :func:`summarize` gives it.

    Returns
    -------
    str
        Two lines, or one when no OFFBOARD step was flown; after :func:`format_outcome`'s
        line when ``s`` holds :func:`outcome`'s fields.
    """
    if "outcome" in s:
        rest = {k: v for k, v in s.items() if k != "outcome"}
        return format_outcome(s) + "\n" + format_summary(rest)
    if not s.get("steps"):
        return "no OFFBOARD steps flown"

    def cm(v: float) -> str:
        return f"{100 * v:.2f} cm" if math.isfinite(v) else "n/a"

    thrust = f"{s['min_thrust_n']:.2f} N" if math.isfinite(s["min_thrust_n"]) else "n/a"
    if s["offboard_s"] < s["metrics_from_s"]:
        window = "none after the transient (OFFBOARD ended first)"
    else:
        window = f"RMS {cm(s['rms_error_m'])}, max {cm(s['max_error_m'])}"
    return (f"OFFBOARD {s['offboard_s']:.1f} s, {s['steps']} steps; from "
            f"{s['metrics_from_s']:.1f} s on: load error {window} "
            f"(whole OFFBOARD: max {cm(s['max_error_all_m'])})\n"
            f"max cable angle {s['max_cable_angle_deg']:.1f} deg, motor saturation "
            f"{s['saturated_pct']:.1f} % of steps, min thrust {thrust}, "
            f"degraded steps {s['degraded_steps']}, singular steps {s['singular_steps']}")
