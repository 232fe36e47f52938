"""``sls fly``: fly a load trajectory over MAVLink, by default against the embedded simulator.

Without ``--connect`` the command starts ``sls sim --lockstep`` as a separate process on
loopback, on free UDP ports, and stops it at the end (:mod:`offboard.flight.simproc`). The
flight plan is :meth:`offboard.flight.client.MavlinkClient.fly`: take-off until the load hangs
settled, a smooth transfer from where the load is to the trajectory's start, the trajectory,
LAND, disarm. What is flown in OFFBOARD, with which controller and output stage:
:mod:`offboard.flight.guidance`.

Output in DIR: ``flight.jsonl`` (:mod:`offboard.flight.log`), ``flight.tlog`` (every MAVLink
frame, :mod:`offboard.flight.tlog`), ``summary.json`` (:mod:`offboard.flight.summary`, with the
flight's ``outcome``), PNG plots (:mod:`offboard.flight.plots`) and ``sim.log`` (the embedded
simulator's messages).

Every number of the command line is checked before anything starts (finite, in its range: a
setpoint within :data:`MAX_SETPOINT_DISTANCE_M` of the local origin and of home); a bad one is one
line naming the option, exit 2. ``--signing-key FILE`` signs the link (MAVLink 2,
:mod:`offboard.flight.signing`); the key is read from a file only its owner may read, and
neither it nor the file's path is logged.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from airframe import load_airframe
from mavwire.keyfile import KeyFileError, read_key_file
from mavwire.spin import lockstep_spin
from offboard.cli.args import ArgumentParser, finite_float
from offboard.flight.client import FlightError, MavlinkClient
from offboard.flight.guidance import (
    CascadedGuidance,
    MotorGuidance,
    controller_factory,
    make_plan,
    start_point,
)
from offboard.flight.link import UdpLink, parse_url
from offboard.flight.log import FlightLog, read_log
from offboard.flight.outputs import ActuatorOutput, PositionTargetOutput
from offboard.flight.simproc import SIM_START_S, sim_exit, start_sim, stop_sim
from offboard.flight.summary import format_summary, outcome, summarize

KINDS = ("figure8", "hold", "setpoint")
MIN_SETPOINT_HEIGHT = 0.5  # m above ground (NED z = 0) for --trajectory setpoint
MAX_SETPOINT_DISTANCE_M = 50.0  # m: farthest a setpoint may be from the local origin and home
MAX_DURATION_S = 3600.0
RATE_RANGE_HZ = (10.0, 1000.0)
PROGRESS_S = 0.1  # wall clock between updates of the progress line


def build_parser() -> ArgumentParser:
    """The ``sls fly`` command line.

    Returns
    -------
    ArgumentParser
        Its parser (bad input: one line, exit 2).
    """
    p = ArgumentParser(prog="sls fly", description="Fly a load trajectory over MAVLink "
                       "(default: against the embedded lockstep simulator).")
    p.add_argument("--trajectory", nargs="+", default=["figure8"], metavar="KIND",
                   help="figure8 (thesis 3.19 shape), hold, or setpoint X Y Z (m, NED; a step)")
    p.add_argument("--duration", type=finite_float, default=20.0,
                   help="seconds of the trajectory after the transfer (default 20)")
    p.add_argument("--controller", choices=("dea", "dea-learned", "geometric", "cascaded"),
                   default="dea")
    p.add_argument("--policy", metavar="PATH",
                   help="dea-learned: policy file of sls train (default the shipped policy)")
    p.add_argument("--connect", metavar="URL",
                   help="autopilot link, e.g. udpin://0.0.0.0:14540 (PX4 SITL); default: start "
                   "the embedded simulator")
    p.add_argument("--rate", type=finite_float, default=250.0,
                   help="control rate, Hz (default 250)")
    p.add_argument("--realtime", action="store_true",
                   help="embedded simulator in real time instead of lockstep")
    p.add_argument("--out", metavar="DIR", help="output folder (default runs/<timestamp>)")
    p.add_argument("--airframe", metavar="FILE", help="airframe TOML (default Table 3.1)")
    p.add_argument("--no-plots", action="store_true", help="write no PNG plots")
    p.add_argument("--signing-key", metavar="FILE",
                   help="sign the link (MAVLink 2) with the key in FILE: 64 hex digits or 32 "
                   "bytes, readable by its owner only (chmod 600); the embedded simulator "
                   "signs with it too")
    return p


def _parse(argv: Sequence[str]) -> tuple[argparse.Namespace, str, list[float] | None]:
    """The parsed options (with ``key``: the signing key's bytes or None), the trajectory kind
    and the setpoint target (or None)."""
    p = build_parser()
    ns = p.parse_args(list(argv))
    kind, *rest = ns.trajectory
    target = None
    if kind not in KINDS:
        p.error(f"--trajectory: unknown kind {kind!r} (figure8, hold, setpoint X Y Z)")
    if kind == "setpoint":
        try:
            target = [float(v) for v in rest]
        except ValueError:
            p.error(f"--trajectory setpoint needs 3 numbers, got {rest}")
        if len(target) != 3 or not all(math.isfinite(v) for v in target):
            p.error(f"--trajectory setpoint needs 3 finite numbers X Y Z, got {rest}")
        if target[2] > -MIN_SETPOINT_HEIGHT:
            p.error(f"--trajectory setpoint: Z = {target[2]} m (NED) is not "
                    f"{MIN_SETPOINT_HEIGHT} m above ground")
        if math.hypot(*target) > MAX_SETPOINT_DISTANCE_M:
            p.error(f"--trajectory setpoint: ({', '.join(rest)}) m is farther than "
                    f"{MAX_SETPOINT_DISTANCE_M:.0f} m from the local origin")
    elif rest:
        p.error(f"--trajectory {kind} takes no values, got {rest}")
    if not (math.isfinite(ns.duration) and 0.0 < ns.duration <= MAX_DURATION_S):
        p.error(f"--duration must be in (0, {MAX_DURATION_S:.0f}] s, got {ns.duration}")
    lo, hi = RATE_RANGE_HZ
    if not lo <= ns.rate <= hi:
        p.error(f"--rate must be in [{lo:.0f}, {hi:.0f}] Hz, got {ns.rate}")
    if ns.connect:
        try:
            parse_url(ns.connect)
        except ValueError as exc:
            p.error(str(exc))
    ns.key = None
    if ns.signing_key is not None:
        try:
            ns.key = read_key_file(ns.signing_key)
        except KeyFileError as exc:
            p.error(f"--signing-key: {exc}")
    return ns, kind, target


def _recorded_argv(argv: Sequence[str]) -> list[str]:
    """The command line as the log records it: the signing key file's path left out."""
    out, hide = [], False
    for a in argv:
        name, eq, _ = a.partition("=")
        if hide:
            out.append("<key file>")
            hide = False
        elif len(name) > 2 and "--signing-key".startswith(name):  # argparse takes prefixes
            out.append(f"{name}=<key file>" if eq else a)
            hide = not eq
        else:
            out.append(a)
    return out


class _Progress:
    """The live progress line (stderr, \\r, at most one update per :data:`PROGRESS_S`)."""

    def __init__(self) -> None:
        self._last = 0.0
        self.shown = False

    def __call__(self, t: float, mode: str, rec: dict) -> None:
        now = time.monotonic()
        if now - self._last < PROGRESS_S:
            return
        self._last = now
        thrust = f"{rec['u'][0]:6.2f} N" if "u" in rec else "   n/a"
        sys.stderr.write(f"\rt {t:7.2f} s  {mode:<9} load error {100 * rec['err']:6.2f} cm  "
                         f"thrust {thrust}")
        sys.stderr.flush()
        self.shown = True


class Signalled(BaseException):
    """SIGTERM or SIGHUP during a flight: hand over to LAND and stop, as for Ctrl-C.

    Parameters
    ----------
    signum : int
        The signal.
    """

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _raise_signalled(signum: int, frame: object) -> None:
    raise Signalled(signum)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``sls fly``.

    Parameters
    ----------
    argv : sequence of str, optional
        The arguments after ``sls fly`` (default: the process's).

    Returns
    -------
    int
        0 after a complete flight, 1 after an abort, 2 for bad input, 128 + the signal's
        number when stopped by SIGINT, SIGTERM or SIGHUP.
    """
    ns, kind, target = _parse(sys.argv[1:] if argv is None else argv)
    airframe = load_airframe(ns.airframe)
    out = Path(ns.out or Path("runs") / time.strftime("%Y%m%d-%H%M%S"))
    out.mkdir(parents=True, exist_ok=True)
    make = None if ns.controller == "cascaded" else controller_factory(ns.controller, airframe,
                                                                       ns.rate, ns.policy)
    if ns.controller in ("dea", "dea-learned"):
        from offboard.control.tracking import spec_gains

        print("DEA gains, closed-loop poles of the error dynamics (3.15):\n"
              + spec_gains().describe())
    if ns.connect:
        link, proc = UdpLink.from_url(ns.connect), None
    else:
        link = UdpLink(("127.0.0.1", 0), None)
        proc, port = start_sim(link.port, ns.rate, not ns.realtime, ns.airframe,
                               out / "sim.log", ns.signing_key)
        link.remote = ("127.0.0.1", port)
        link.spin_s = lockstep_spin(not ns.realtime)
    if ns.key is not None:
        link.sign(ns.key)
    log = FlightLog(out / "flight.jsonl")
    L = airframe.body.L
    log.write("header", math.nan, format="sls-flight-log/1", controller=ns.controller,
              trajectory=kind, target=target, duration=ns.duration, rate_hz=ns.rate,
              cable_length=L, airframe=airframe.name, connect=ns.connect,
              signing=ns.key is not None, sim_pid=proc.pid if proc else None,
              argv=_recorded_argv(sys.argv[1:] if argv is None else argv))
    client = MavlinkClient(link, log, L, ns.rate)
    plan_of = lambda p0, yaw: make_plan(kind, target, ns.duration, p0, yaw)  # noqa: E731
    if make is None:
        guidance = CascadedGuidance(plan_of, L, PositionTargetOutput(client))
    else:
        guidance = MotorGuidance(make, plan_of, airframe, ActuatorOutput(client))
    progress = _Progress()
    status, reason = 0, None
    for signum in (signal.SIGTERM, signal.SIGHUP):  # as Ctrl-C: land, stop the simulator, report
        signal.signal(signum, _raise_signalled)
    # everything built so far lives for the whole flight: keep it out of the garbage
    # collector's scans, which would otherwise stall the control loop now and then
    gc.freeze()

    def sim_running() -> None:
        if proc is not None and proc.poll() is not None:
            raise FlightError(sim_exit(proc, out / "sim.log"))

    try:
        client.connect(SIM_START_S, sim_running)
        start = start_point(kind, target)
        home = client.tel.home
        if target is not None and math.dist(target, home) > MAX_SETPOINT_DISTANCE_M:
            where = ", ".join(f"{v:.1f}" for v in home)
            raise FlightError(f"setpoint {tuple(target)} m is farther than "
                              f"{MAX_SETPOINT_DISTANCE_M:.0f} m from home ({where}) m")
        load_z = float(start[2]) if start is not None else float(home[2]) - 1.5
        client.fly(guidance, takeoff_rel_alt=float(home[2]) - load_z + L, progress=progress)
    except Exception as exc:  # noqa: BLE001 - whatever fails in flight, hand over to LAND
        status = 1
        if not isinstance(exc, FlightError):
            exc = FlightError(f"{type(exc).__name__}: {exc}")
        reason = str(exc)
        if progress.shown:
            sys.stderr.write("\n")
        print(f"sls fly: aborted: {exc}", file=sys.stderr)
        if proc is not None and proc.poll() is not None and not str(exc).startswith("the sim"):
            print(f"sls fly: {sim_exit(proc, out / 'sim.log')}", file=sys.stderr)
        if client.tel.sysid and client.abort(str(exc)):
            print("sls fly: the autopilot landed and disarmed", file=sys.stderr)
    except (KeyboardInterrupt, Signalled) as exc:
        signum = exc.signum if isinstance(exc, Signalled) else signal.SIGINT
        status = 128 + signum
        if progress.shown:
            sys.stderr.write("\n")
        name = signal.Signals(signum).name
        reason = name
        print(f"sls fly: stopped by {name}", file=sys.stderr)
        if client.tel.sysid and client.abort("interrupted" if signum == signal.SIGINT else name):
            print("sls fly: the autopilot landed and disarmed", file=sys.stderr)
    finally:
        for signum in (signal.SIGTERM, signal.SIGHUP):
            signal.signal(signum, signal.SIG_DFL)
        if proc is not None:
            stop_sim(proc)
        link.close()
    if progress.shown and status == 0:
        sys.stderr.write("\n")
    try:
        return _report(out, log, guidance, status, reason, ns.no_plots)
    finally:
        log.close()


def _report(out: Path, log: FlightLog, guidance: MotorGuidance | CascadedGuidance,
            status: int, reason: str | None, no_plots: bool) -> int:
    """Write the summary (log record, ``summary.json``, printed) and the plots; ``status``."""
    log.flush()
    records = read_log(log.path)
    metrics_from = guidance.plan.metrics_from if guidance.plan else 0.0
    summary = summarize(records, metrics_from)
    summary.update(outcome(status, reason, records))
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

