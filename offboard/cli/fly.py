"""``sls fly``: fly a load trajectory over MAVLink, by default against the embedded simulator.

Without ``--connect`` the command starts ``sls sim --lockstep`` as a separate process on
loopback, on free UDP ports, and stops it at the end (:mod:`offboard.flight.simproc`). The
flight plan is :meth:`offboard.flight.client.MavlinkClient.fly`: take-off until the load hangs
settled, a smooth transfer from where the load is to the trajectory's start, the trajectory,
LAND, disarm. What is flown in OFFBOARD, with which controller and output stage:
:mod:`offboard.flight.guidance`.

With ``--px4 DIR`` it starts a real PX4 SITL from DIR instead, on a free instance, with ``sls sim
--sitl`` as its physics (:mod:`offboard.flight.px4sitl`), flies through PX4 (its own estimate of
the vehicle, the load from the simulator's load link: :mod:`offboard.flight.px4link`; ``dea`` and
``geometric`` through the rate stage, :mod:`offboard.flight.rates`), stops both and keeps PX4's
ULog. ``--output`` picks the output stage of ``dea`` and ``geometric`` (``motors``, the default
without ``--px4``; ``rates``), ``--cable`` where the cable's direction comes from (``geometry``,
the default without ``--px4``: the vehicle's and the load's positions; ``dynamics``: the load's
own motion, :mod:`offboard.flight.cable`).

Output in DIR: ``flight.jsonl`` (:mod:`offboard.flight.log`), ``flight.tlog`` (every MAVLink
frame, :mod:`offboard.flight.tlog`), ``summary.json`` (:mod:`offboard.flight.summary`, with the
flight's ``outcome``), PNG plots (:mod:`offboard.flight.plots`) and ``sim.log`` (the embedded
simulator's messages); with ``--px4`` also ``px4.log`` (PX4's console) and ``px4-*.ulg``.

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
import shutil
import signal
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

from airframe import Airframe, load_airframe
from mavwire.keyfile import KeyFileError, read_key_file
from mavwire.spin import lockstep_spin
from offboard.cli.args import ArgumentParser, finite_float
from offboard.flight.cable import LoadCable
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
from offboard.flight.px4link import PairedLink, px4_link, wait_ready
from offboard.flight.px4sitl import Px4Sitl, Px4SitlError, check_build, free_instance
from offboard.flight.rates import (
    RATE_PARAMS,
    RateGuidance,
    RateLoop,
    RateOutput,
    read_params,
    set_param,
)
from offboard.flight.simproc import SIM_START_S, sim_exit, start_sim, stop_sim
from offboard.flight.summary import format_summary, outcome, summarize

KINDS = ("figure8", "hold", "setpoint")
MIN_SETPOINT_HEIGHT = 0.5  # m above ground (NED z = 0) for --trajectory setpoint
MAX_SETPOINT_DISTANCE_M = 50.0  # m: farthest a setpoint may be from the local origin and home
MAX_DURATION_S = 3600.0
RATE_RANGE_HZ = (10.0, 1000.0)
MAX_INSTANCE = 99  # PX4 SITL instances searched (its ports are clear of each other up to here)
PX4_START_S = 60.0  # wall s for PX4 to answer and get ready (a cold start takes about 5)
#: Set on a PX4 started by --px4 for the rate stage: PX4 1.17 and later low-pass the yaw torque
#: at MC_YAW_TQ_CUTOFF (2 Hz), a lag the law's torque does not expect (docs/px4-sitl.md)
PX4_RATE_STAGE_PARAMS = {"MC_YAW_TQ_CUTOFF": 0.0}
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
    p.add_argument("--px4", metavar="DIR",
                   help="fly through a real PX4 SITL started from DIR (a folder with run.sh, or "
                   "a PX4 build folder with bin/px4 and etc/), with sls sim --sitl as its physics")
    p.add_argument("--px4-instance", type=int, metavar="N",
                   help=f"--px4: PX4 instance N (default: the first free one in 0..{MAX_INSTANCE})")
    p.add_argument("--output", choices=("motors", "rates"),
                   help="dea, geometric: motor commands (default without --px4) or body rates "
                   "and thrust (SET_ATTITUDE_TARGET; the default and only choice with --px4)")
    p.add_argument("--cable", choices=("geometry", "dynamics"),
                   help="the cable's direction from the vehicle's and the load's positions "
                   "(default without --px4) or from the load's own motion (default with --px4)")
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
    if ns.px4 is None:
        if ns.px4_instance is not None:
            p.error("--px4-instance needs --px4")
    else:
        for given, name in ((ns.connect, "--connect"), (ns.realtime, "--realtime"),
                            (ns.signing_key, "--signing-key")):
            if given:
                p.error(f"--px4 and {name} exclude each other")
        if ns.output == "motors":
            p.error("--px4: a PX4 >= 1.14 has no motor-level MAVLink path; use --output rates")
        if ns.px4_instance is not None and not 0 <= ns.px4_instance <= MAX_INSTANCE:
            p.error(f"--px4-instance must be in [0, {MAX_INSTANCE}], got {ns.px4_instance}")
        try:
            ns.px4 = check_build(ns.px4)
        except Px4SitlError as exc:
            p.error(f"--px4: {exc}")
    if ns.controller == "cascaded" and ns.output is not None:
        p.error("--output applies to dea, dea-learned and geometric (cascaded sends position "
                "setpoints)")
    ns.output = ns.output or ("rates" if ns.px4 else "motors")
    ns.cable = ns.cable or ("dynamics" if ns.px4 else "geometry")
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
    px4 = work = None
    if ns.px4 is not None:
        started = _start_px4(ns, out)
        if isinstance(started, int):
            return started
        px4, work, link = started
        proc = None
    elif ns.connect:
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
              signing=ns.key is not None, output=ns.output, cable=ns.cable,
              sim_pid=proc.pid if proc else px4.sim.pid if px4 else None,
              px4=str(ns.px4) if px4 else None, px4_instance=px4.instance if px4 else None,
              px4_pid=px4.px4.pid if px4 else None,
              argv=_recorded_argv(sys.argv[1:] if argv is None else argv))
    client = MavlinkClient(link, log, L, ns.rate, pure_ticks=px4 is None)
    if ns.cable == "dynamics":
        client.cable = LoadCable(airframe.body)
    plan_of = lambda p0, yaw: make_plan(kind, target, ns.duration, p0, yaw)  # noqa: E731
    if make is None:
        guidance = CascadedGuidance(plan_of, L, PositionTargetOutput(client))
    elif ns.output == "rates":
        guidance = RateGuidance(make, plan_of, airframe,
                                RateOutput(client, tick=client.pure_ticks))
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
        if px4 is not None:
            try:
                px4.check()
            except Px4SitlError as exc:
                raise FlightError(str(exc)) from None

    try:
        client.connect(PX4_START_S if px4 else SIM_START_S, sim_running)
        if px4 is not None:
            ready = wait_ready(client, PX4_START_S)
            client.log.write("event", ready, text="PX4 ready for take-off")
        if isinstance(guidance, RateGuidance):
            _configure_rates(client, guidance, airframe, px4 is not None)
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
        if px4 is not None:
            try:
                px4.check()
            except Px4SitlError as gone:
                if str(gone) != str(exc):
                    print(f"sls fly: {gone}", file=sys.stderr)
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
        if px4 is not None:
            _stop_px4(px4, work, out)
    if progress.shown and status == 0:
        sys.stderr.write("\n")
    try:
        return _report(out, log, guidance, status, reason, ns.no_plots)
    finally:
        log.close()


def _start_px4(ns: argparse.Namespace, out: Path) -> tuple[Px4Sitl, Path, PairedLink] | int:
    """Start PX4 SITL from ``--px4`` with ``sls sim --sitl`` on a free instance (or
    ``--px4-instance``), PX4's working folder a new temporary one, and open the client's links.

    Returns
    -------
    tuple of (Px4Sitl, Path, PairedLink) or int
        PX4 and its simulator, the temporary folder, the links; or the exit status after a
        failure (1, said in one line) or Ctrl-C (130), with nothing left running.
    """
    work = Path(tempfile.mkdtemp(prefix="sls-px4-"))
    px4, link, status = None, None, 1
    try:
        n = ns.px4_instance
        if n is None:
            n = free_instance(0, MAX_INSTANCE)
        px4 = Px4Sitl(ns.px4, n, out, work / "px4",
                      ["--airframe", ns.airframe] if ns.airframe else [])
        link = px4_link(px4.offboard_port, px4.load_port)
        print(f"PX4 SITL instance {n} from {ns.px4}, sls sim --sitl as its physics; consoles "
              f"{px4.px4_log}, {px4.sim_log}")
        px4.start()
        return px4, work, link
    except (Px4SitlError, OSError) as exc:
        print(f"sls fly: {exc}", file=sys.stderr)
    except KeyboardInterrupt:
        print("sls fly: stopped by SIGINT", file=sys.stderr)
        status = 128 + signal.SIGINT
    if link is not None:
        link.close()
    if px4 is not None:
        px4.stop()
    shutil.rmtree(work, ignore_errors=True)
    return status


def _stop_px4(px4: Px4Sitl, work: Path, out: Path) -> None:
    """Stop PX4 and its simulator, keep PX4's ULog in ``out``, remove the temporary folder."""
    if not px4.stop():
        print("sls fly: a process of PX4 or its simulator outlived its stop", file=sys.stderr)
    for ulog in px4.keep_ulogs(out):
        print(f"PX4's ULog: {ulog}")
    shutil.rmtree(work, ignore_errors=True)


def _configure_rates(client: MavlinkClient, guidance: RateGuidance, airframe: Airframe,
                     px4: bool) -> None:
    """Give the rate stage the model of the autopilot's rate loop, from its parameters
    (logged as an ``event``); a PX4 started here first has its yaw-torque low-pass turned off
    (:data:`PX4_RATE_STAGE_PARAMS`, docs/px4-sitl.md)."""
    if px4:
        for name, value in PX4_RATE_STAGE_PARAMS.items():
            set_param(client, name, value)
    params = read_params(client, RATE_PARAMS)
    client.log.write("event", client.tel.t, text="rate loop parameters", params=params)
    try:
        guidance.configure(RateLoop.from_params(params, airframe))
    except ValueError as exc:
        raise FlightError(f"rate stage: {exc}") from None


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

