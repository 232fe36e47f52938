"""PNG plots of a flight log (matplotlib, Agg): path, tracking error, motor commands, modes.

The vehicle's and the load's positions come from the ODOMETRY frames of the ``.tlog``
(:mod:`offboard.flight.tlog`); errors, references and motor commands from the ``step`` records of
:mod:`offboard.flight.log`, the flight mode from its HEARTBEAT records. Axes are in the
autopilot's clock (s) and NED metres (plotted with "up" upwards).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from mavwire.px4 import AUTOPILOT_COMPID, PAYLOAD_COMPID  # noqa: E402
from offboard.flight.log import column  # noqa: E402
from offboard.flight.tlog import read_tlog  # noqa: E402


def _save(fig: plt.Figure, path: Path) -> Path:
    """Write ``fig`` as a PNG at ``path`` and close it."""
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _tel(records: list[dict], msg: str) -> list[dict]:
    return [r for r in records if r["kind"] == "tel" and r["msg"] == msg]


def odometry_positions(tlog: Path) -> dict[int, np.ndarray]:
    """Positions of the ODOMETRY frames in a ``.tlog``, per source component.

    Parameters
    ----------
    tlog : Path
        The ``.tlog`` file.

    Returns
    -------
    dict of int to ndarray, shape (N, 3)
        Positions, m NED, by source component id (the autopilot's for the vehicle, the payload
        tracker's for the load).
    """
    out: dict[int, list[tuple[float, float, float]]] = {}
    for _, msg in read_tlog(tlog):
        if msg.get_type() == "ODOMETRY":
            out.setdefault(msg.get_srcComponent(), []).append((msg.x, msg.y, msg.z))
    return {c: np.array(p, dtype=float).reshape(-1, 3) for c, p in out.items()}


def plot_path(records: list[dict], tlog: Path, path: Path) -> Path:
    """3-D path of vehicle and load, with the load reference, NED shown as (N, E, up).

    Parameters
    ----------
    records : list of dict
        The flight log's records (:func:`offboard.flight.log.read_log`).
    tlog : Path
        The flight's ``.tlog`` (vehicle and load positions).
    path : Path
        The PNG to write.

    Returns
    -------
    Path
        ``path``.
    """
    pos = odometry_positions(tlog)
    none = np.zeros((0, 3))
    pv, pl = pos.get(AUTOPILOT_COMPID, none), pos.get(PAYLOAD_COMPID, none)
    ref = column(records, "step", "ref")
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    ax.plot(pv[:, 0], pv[:, 1], -pv[:, 2], lw=0.8, label="vehicle")
    ax.plot(pl[:, 0], pl[:, 1], -pl[:, 2], lw=0.8, label="load")
    if ref.size:
        ax.plot(ref[:, 0], ref[:, 1], -ref[:, 2], "k--", lw=0.6, label="load reference")
    ax.set_xlabel("north (m)")
    ax.set_ylabel("east (m)")
    ax.set_zlabel("up (m)")
    ax.legend()
    return _save(fig, path)


def plot_errors(records: list[dict], path: Path) -> Path:
    """Load tracking error per axis and its norm (cm), and the cable angle (deg), over time.

    Parameters
    ----------
    records : list of dict
        The flight log's records (:func:`offboard.flight.log.read_log`).
    path : Path
        The PNG to write.

    Returns
    -------
    Path
        ``path``.
    """
    t = column(records, "step", "t")
    x = column(records, "step", "x")
    ref = column(records, "step", "ref")
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    if t.size:
        e = 100 * (x[:, :3] - ref[:, :3])
        for i, name in enumerate("NED"):
            a1.plot(t, e[:, i], lw=0.8, label=f"e_{name}")
        a1.plot(t, np.linalg.norm(e, axis=1), "k", lw=1.0, label="|e|")
        a2.plot(t, np.degrees(column(records, "step", "cable_angle")), lw=0.8)
    a1.set_ylabel("load error (cm)")
    a1.legend(ncol=4)
    a1.grid(alpha=0.3)
    a2.set_ylabel("cable angle (deg)")
    a2.set_xlabel("t (s)")
    a2.grid(alpha=0.3)
    return _save(fig, path)


def plot_motors(records: list[dict], path: Path) -> Path:
    """Motor commands W̃1..4 (or, flown by the autopilot's controller, the vehicle setpoint).

    Parameters
    ----------
    records : list of dict
        The flight log's records (:func:`offboard.flight.log.read_log`).
    path : Path
        The PNG to write.

    Returns
    -------
    Path
        ``path``.
    """
    steps = [r for r in records if r["kind"] == "step"]
    t = np.array([r["t"] for r in steps], dtype=float)
    fig, ax = plt.subplots(figsize=(8, 4))
    if steps and steps[0].get("W") is not None:
        W = column(records, "step", "W")
        for i in range(4):
            ax.plot(t, W[:, i], lw=0.7, label=f"motor {i + 1}")
        sat = np.array([r["sat"] for r in steps], dtype=bool)
        if sat.any():
            ax.plot(t[sat], np.ones(sat.sum()), "r|", label="saturated")
        ax.set_ylabel("W̃ (normalized)")
        ax.set_ylim(-0.02, 1.05)
    elif steps:
        sp = column(records, "step", "setpoint")
        for i, name in enumerate("NED"):
            ax.plot(t, sp[:, i], lw=0.8, label=f"vehicle setpoint {name}")
        ax.set_ylabel("position setpoint (m, NED)")
    ax.set_xlabel("t (s)")
    ax.legend(ncol=3, fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_modes(records: list[dict], path: Path) -> Path:
    """Flight mode and armed state over time (from the autopilot's heartbeats).

    Parameters
    ----------
    records : list of dict
        The flight log's records (:func:`offboard.flight.log.read_log`).
    path : Path
        The PNG to write.

    Returns
    -------
    Path
        ``path``.
    """
    hb = [r for r in _tel(records, "HEARTBEAT") if r["t"] is not None]
    names = sorted({r["mode"] for r in hb})
    fig, (ax, aa) = plt.subplots(2, 1, figsize=(8, 3.5), sharex=True,
                                 gridspec_kw={"height_ratios": [3, 1]})
    if hb:
        t = [r["t"] for r in hb]
        ax.step(t, [names.index(r["mode"]) for r in hb], where="post")
        aa.step(t, [int(r["armed"]) for r in hb], where="post", color="C1")
    ax.set_yticks(range(len(names)), names)
    ax.set_ylabel("flight mode")
    aa.set_yticks([0, 1], ["disarmed", "armed"])
    aa.set_xlabel("t (s)")
    for a in (ax, aa):
        a.grid(alpha=0.3)
    return _save(fig, path)


def plot_flight(records: list[dict], tlog: Path, out: Path) -> list[Path]:
    """All plots of a flight into a folder.

    Parameters
    ----------
    records : list of dict
        The flight log's records (:func:`offboard.flight.log.read_log`).
    tlog : Path
        The flight's ``.tlog``.
    out : Path
        The folder (must exist): ``path3d.png``, ``errors.png``, ``motors.png``, ``modes.png``.

    Returns
    -------
    list of Path
        The four PNGs written.
    """
    out = Path(out)
    return [plot_path(records, tlog, out / "path3d.png"),
            plot_errors(records, out / "errors.png"),
            plot_motors(records, out / "motors.png"), plot_modes(records, out / "modes.png")]
