"""``sls sim``: run the simulated slung-load vehicle behind its emulated PX4 autopilot.

The program owns the clock (:mod:`sim_bridge.runner`). In real time (the default) the autopilot
ticks every control period of wall-clock time and answers messages as they arrive. With
``--lockstep`` simulated time moves only when the offboard peer sends a *tick message*
(SET_ACTUATOR_CONTROL_TARGET group 0 or SET_POSITION_TARGET_LOCAL_NED): each one is applied,
then the simulation advances one control period and the telemetry due is sent; only when the
offboard peer has sent nothing at all for ``--grace`` seconds (wall clock) does the simulation
free-run in real time until the next tick message, so that failsafes still trigger.
``docs/sim.md`` states the protocol in full. Every number of the command line is checked (finite,
in range) and a bad one gives one line naming the option.

``--sitl`` serves the PX4 simulator API instead, for a real PX4 SITL (see :mod:`sim_bridge.sitl`).
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
from collections.abc import Sequence

from airframe import load_airframe
from mavwire.argtypes import finite_float, finite_floats
from mavwire.keyfile import KeyFileError, key_from_hex, read_key_file
from sim_bridge.autopilot import Autopilot, StartOptions
from sim_bridge.flight_ulog import FlightUlog
from sim_bridge.impair import ImpairedLink, ImpairSpec, parse_spec
from sim_bridge.link import LOCALHOST, SIMULATOR_PORT, Endpoint, PortPlan
from sim_bridge.runner import SimRunner  # noqa: F401 (the runner of sls sim, re-exported)
from sim_bridge.signing import SigningState
from sim_bridge.streams import StreamTable

MAX_OFFSET_M = 10000.0  # --position, --altitude: how far from the origin a start may be, m
MAX_FORCE_N = 1000.0  # --wind (each component), --gust: about 60 times the default weight
MAX_PHYSICS_RATE_HZ = 100000.0
MAX_DURATION_S = 1.0e7
MAX_GRACE_S = 60.0
GRACE_S = 2.0  # lockstep: wall s without any datagram from the offboard peer before free-running
MAX_SEED = 2**32 - 1


class _ArgError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, no usage dump
        raise _ArgError(message)


def _impair(text: str) -> tuple[ImpairSpec, int | None]:
    """An option's impairment SPEC (:func:`sim_bridge.impair.parse_spec`)."""
    try:
        return parse_spec(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def signing_key(text: str) -> tuple[bytes, bool]:
    """The key of ``--signing-key``: a key file (:mod:`mavwire.keyfile`), or 64 hex digits
    when no such file exists.

    Parameters
    ----------
    text : str
        The option's value.

    Returns
    -------
    tuple of (bytes, bool)
        The key, and whether it was given on the command line (where ``ps`` shows it).

    Raises
    ------
    ValueError
        Neither a usable key file nor 64 hex digits (the message never shows the key).
    """
    if not os.path.exists(text):
        stripped = text.strip()
        if len(stripped) == 64 and all(c in "0123456789abcdefABCDEF" for c in stripped):
            return key_from_hex(stripped), True
        raise ValueError("--signing-key: no such key file (nor 64 hex digits)")
    try:
        return read_key_file(text), False
    except KeyFileError as exc:
        raise ValueError(f"--signing-key: {exc}") from None


def build_parser() -> argparse.ArgumentParser:
    """The ``sls sim`` command line.

    Returns
    -------
    argparse.ArgumentParser
        The parser; its ``error`` raises instead of printing usage and exiting.
    """
    p = _Parser(prog="sls sim", description="Simulated slung-load vehicle with an emulated "
                "PX4 autopilot on MAVLink 2 / UDP (ports as PX4 SITL).")
    p.add_argument("--instance", type=int, default=0,
                   help="PX4 SITL instance N: ports offset by N, system id N+1 (default 0)")
    p.add_argument("--offboard-port", type=int, help="offboard link bind port (14580+N)")
    p.add_argument("--offboard-remote", type=int, help="offboard link remote port (14540+N)")
    p.add_argument("--gcs-port", type=int, help="GCS link bind port (18570+N)")
    p.add_argument("--gcs-remote", type=int, help="GCS link remote port (14550)")
    p.add_argument("--no-gcs", action="store_true", help="open no GCS link")
    p.add_argument("--sysid", type=int, help="MAVLink system id (N+1)")
    p.add_argument("--airframe", help="airframe TOML file (default: packaged Table 3.1 vehicle)")
    p.add_argument("--start", choices=("landed", "airborne"), default="landed",
                   help="landed (load on the ground beneath) or airborne (armed hover, taut "
                   "cable, Hold mode)")
    p.add_argument("--altitude", type=finite_float, default=1.5,
                   help="airborne start: load height above ground, m (default 1.5)")
    p.add_argument("--position", type=finite_floats("N,E"), default=(0.0, 0.0), metavar="N,E",
                   help="where the vehicle (and home) starts, m north and east of the local "
                   "origin (default 0,0)")
    p.add_argument("--heading", type=finite_float, default=0.0, metavar="DEG",
                   help="start heading, degrees from north, positive east (default 0)")
    p.add_argument("--wind", type=finite_floats("FX,FY,FZ"), default=(0.0, 0.0, 0.0),
                   metavar="FX,FY,FZ",
                   help="steady wind force on the vehicle, N, NED (default 0,0,0)")
    p.add_argument("--gust", type=finite_float, default=0.0, metavar="SIGMA",
                   help="gust force standard deviation, N (Gauss-Markov, 2 s; default 0)")
    p.add_argument("--seed", type=int, default=0,
                   help="random seed (gusts; --sitl: sensor noise and bias; default 0)")
    p.add_argument("--rate", type=finite_float, default=250.0,
                   help="control rate = tick rate, Hz (default 250; lockstep period 1/rate)")
    p.add_argument("--physics-rate", type=finite_float, default=1000.0,
                   help="physics integration rate, Hz (default 1000)")
    p.add_argument("--lockstep", action="store_true",
                   help="simulated time advances one tick per offboard command (docs/sim.md)")
    p.add_argument("--grace", type=finite_float, default=GRACE_S,
                   help="lockstep: wall-clock seconds without any datagram from the offboard "
                   f"peer after which time free-runs (default {GRACE_S:g})")
    p.add_argument("--duration", type=finite_float, default=0.0,
                   help="stop after this much simulated time, s (default: run until stopped)")
    p.add_argument("--signing-key", metavar="FILE",
                   help="MAVLink 2 signing key file (64 hex digits or 32 bytes, mode 0600): "
                   "sign all, accept only signed frames, refuse replays (64 hex digits in place "
                   "of FILE work too, but show in ps)")
    p.add_argument("--impair", type=_impair, metavar="SPEC",
                   help="impair both directions of every link, e.g. loss=0.2,delay=0.02,"
                   "jitter=0.005,dup=0.01,reorder=0.05,seed=1 (delays in the simulator's clock; "
                   "docs/sim.md)")
    p.add_argument("--impair-up", type=_impair, metavar="SPEC",
                   help="impair only what the vehicle receives (replaces --impair that way)")
    p.add_argument("--impair-down", type=_impair, metavar="SPEC",
                   help="impair only what the vehicle sends (replaces --impair that way)")
    p.add_argument("--sitl", action="store_true",
                   help="serve the PX4 simulator API (TCP 4560+N) for a real PX4 SITL instead")
    p.add_argument("--sensor-noise", type=finite_float, default=1.0, metavar="SCALE",
                   help="--sitl: sensor noise and bias times SCALE (default 1: near PX4's own "
                   "simulators; 0: ideal sensors, which PX4 refuses)")
    p.add_argument("--load-port", type=int,
                   help="--sitl: UDP port the load's state is sent to (14700+N)")
    p.add_argument("--speed-factor", type=finite_float, default=1.0, metavar="F",
                   help="--sitl: lockstep at most F times real time (default 1; 0: as fast as "
                   "PX4 goes)")
    p.add_argument("--log-dir", metavar="DIR",
                   help="write a ULog flight log (PX4's topics, simulated time) for each armed "
                   "period, as DIR/YYYY-MM-DD/HH_MM_SS.ulg (docs/sim.md; default: none)")
    p.add_argument("--quiet", action="store_true", help="no start-up and exit summary lines")
    return p


def _check(ns: argparse.Namespace) -> None:
    if not 0 <= ns.instance <= 100:
        raise _ArgError(f"--instance must be in 0..100, got {ns.instance}")
    for name in ("offboard_port", "offboard_remote", "gcs_port", "gcs_remote"):
        v = getattr(ns, name)
        if v is not None and not 1 <= v <= 65535:
            raise _ArgError(f"--{name.replace('_', '-')} must be a UDP port, got {v}")
    if ns.load_port is not None and not 1 <= ns.load_port <= 65535:
        raise _ArgError(f"--load-port must be a UDP port, got {ns.load_port}")
    for name in ("sensor_noise", "speed_factor"):
        if not getattr(ns, name) >= 0:
            raise _ArgError(f"--{name.replace('_', '-')} must be >= 0, got {getattr(ns, name)}")
    if ns.sysid is not None and not 1 <= ns.sysid <= 255:
        raise _ArgError(f"--sysid must be in 1..255, got {ns.sysid}")
    if not ns.physics_rate >= 1000.0:
        raise _ArgError(f"--physics-rate must be >= 1000 Hz, got {ns.physics_rate}")
    if not 10.0 <= ns.rate <= ns.physics_rate:
        raise _ArgError(f"--rate must be in [10, physics rate {ns.physics_rate}] Hz, got {ns.rate}")
    if not all(abs(v) <= MAX_OFFSET_M for v in ns.position):
        raise _ArgError(f"--position must be within {MAX_OFFSET_M:g} m of the origin, "
                        f"got {ns.position[0]:g},{ns.position[1]:g}")
    if not ns.altitude <= MAX_OFFSET_M:
        raise _ArgError(f"--altitude must be <= {MAX_OFFSET_M:g} m, got {ns.altitude:g}")
    for name, positive in (("grace", True), ("altitude", True), ("duration", False),
                           ("gust", False)):
        value = getattr(ns, name)
        if not (value > 0 if positive else value >= 0):
            raise _ArgError(f"--{name} must be {'>' if positive else '>='} 0, got {value}")
    for name, hi in (("physics_rate", MAX_PHYSICS_RATE_HZ), ("duration", MAX_DURATION_S),
                     ("grace", MAX_GRACE_S), ("gust", MAX_FORCE_N)):
        if not getattr(ns, name) <= hi:
            raise _ArgError(f"--{name.replace('_', '-')} must be <= {hi:g}, "
                            f"got {getattr(ns, name):g}")
    if not all(abs(v) <= MAX_FORCE_N for v in ns.wind):
        raise _ArgError(f"--wind components must be within {MAX_FORCE_N:g} N, "
                        f"got {','.join(f'{v:g}' for v in ns.wind)}")
    if not abs(ns.heading) <= 360.0:
        raise _ArgError(f"--heading must be within 360 degrees, got {ns.heading:g}")
    if not 0 <= ns.seed <= MAX_SEED:
        raise _ArgError(f"--seed must be in 0..{MAX_SEED}, got {ns.seed}")
    if ns.sitl and ns.log_dir is not None:
        raise _ArgError("--log-dir logs the emulated autopilot; with --sitl PX4 writes its own")
    if ns.sitl:
        for name in ("signing_key", "impair", "impair_up", "impair_down"):
            if getattr(ns, name) is not None:
                raise _ArgError(f"--{name.replace('_', '-')} applies to the MAVLink links, "
                                "not to --sitl")


def _impairment(ns: argparse.Namespace) -> tuple[ImpairSpec, ImpairSpec, int]:
    """The uplink and downlink impairments of the command line and their seed."""
    both = ns.impair or (ImpairSpec(), None)
    up, down = ns.impair_up or both, ns.impair_down or both
    seeds = [s for _, s in (up, down) if s is not None]
    return up[0], down[0], seeds[0] if seeds else ns.seed


def _start_options(ns: argparse.Namespace) -> StartOptions:
    """The start options of the command line (the heading turned into radians)."""
    return StartOptions(start=ns.start, load_altitude=ns.altitude, position=ns.position,
                        yaw=math.radians(ns.heading), wind=ns.wind, gust=ns.gust, seed=ns.seed)


def _run_sitl(ns: argparse.Namespace, airframe) -> int:
    """``--sitl``: serve the PX4 simulator API and the load link until PX4 leaves or a signal."""
    from sim_bridge.sensors import SensorModel, SensorNoise
    from sim_bridge.sitl import LOAD_PORT, SitlSimulator

    load_port = ns.load_port or LOAD_PORT + ns.instance
    sim = SitlSimulator(airframe, port=SIMULATOR_PORT + ns.instance, rate_hz=ns.rate,
                        physics_rate_hz=ns.physics_rate, options=_start_options(ns),
                        sensors=SensorModel(SensorNoise().scaled(ns.sensor_noise), ns.seed),
                        load_port=load_port, sysid=ns.sysid or ns.instance + 1,
                        speed_factor=ns.speed_factor)

    def _stop(signum: int, frame: object) -> None:
        sim.stop = True

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    if not ns.quiet:
        print(f"sls sim: PX4 simulator API on tcp {LOCALHOST}:{sim.port}, waiting for PX4; "
              f"load state to udp {LOCALHOST}:{load_port}", file=sys.stderr, flush=True)
    return sim.serve(duration=ns.duration or None)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``sls sim``; bad arguments give one line on stderr and status 2.

    Parameters
    ----------
    argv : sequence of str or None
        Command-line arguments after ``sim``; None takes ``sys.argv[1:]``.

    Returns
    -------
    int
        Exit status: 0, 1 when the simulation diverged, 2 on bad arguments or input
        (airframe, signing key, log directory, ports).
    """
    try:
        ns = build_parser().parse_args(list(sys.argv[1:] if argv is None else argv))
        _check(ns)
    except _ArgError as exc:
        print(f"sls sim: error: {exc}", file=sys.stderr)
        return 2
    links: list[tuple[Endpoint, StreamTable]] = []
    try:
        key, key_on_command_line = (None, False) if ns.signing_key is None else \
            signing_key(ns.signing_key)
        airframe = load_airframe(ns.airframe)
        if ns.sitl:
            return _run_sitl(ns, airframe)
        ports = PortPlan.for_instance(ns.instance)
        sysid = ns.sysid or ns.instance + 1
        tick = 1.0 / ns.rate
        ap = Autopilot(airframe, sysid=sysid, tick=tick, physics_rate_hz=ns.physics_rate,
                       options=_start_options(ns))
        substep = ap.plant.substep(tick)
        try:
            flight_log = None if ns.log_dir is None else FlightUlog(ap, ns.log_dir)
        except OSError as exc:
            raise ValueError(f"--log-dir: {exc}") from None
        signing = None if key is None else SigningState(key)  # one replay state for all links
        links.append((Endpoint("offboard", ns.offboard_port or ports.offboard_bind,
                               ns.offboard_remote or ports.offboard_remote, sysid,
                               signing=signing, link_id=0),
                      StreamTable("offboard", tick, substep)))
        if not ns.no_gcs:
            links.append((Endpoint("gcs", ns.gcs_port or ports.gcs_bind,
                                   ns.gcs_remote or ports.gcs_remote, sysid,
                                   signing=signing, link_id=1),
                          StreamTable("gcs", tick, substep)))
    except (ValueError, OSError) as exc:
        print(f"sls sim: error: {exc}", file=sys.stderr)
        for ep, _ in links:
            ep.close()
        return 2
    up, down, seed = _impairment(ns)
    impaired = {}
    if up.active or down.active:
        impaired = {ep: ImpairedLink(ep, up, down, seed, i) for i, (ep, _) in enumerate(links)}
    runner = SimRunner(ap, links, lockstep=ns.lockstep, grace=ns.grace, duration=ns.duration,
                       impaired=impaired, on_tick=None if flight_log is None else flight_log.update)

    def _stop(signum: int, frame: object) -> None:
        runner.stop = True

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    if not ns.quiet:
        desc = ", ".join(f"{ep.name} udp {LOCALHOST}:{ep.sock.getsockname()[1]}" for ep, _ in links)
        print(f"sls sim: system {sysid}, {desc}, {'lockstep' if ns.lockstep else 'real time'}",
              file=sys.stderr, flush=True)
        if key_on_command_line:
            print("sls sim: warning: a signing key on the command line shows in ps; "
                  "give a key file instead", file=sys.stderr, flush=True)
    try:
        status = runner.run()
    finally:
        for ep, _ in links:
            ep.close()
        if flight_log is not None:
            flight_log.close()
    if not ns.quiet:
        extra = ""
        if signing is not None:
            r = signing.rejected
            extra = (f"; signed frames refused: {r['signature']} bad signature, "
                     f"{r['replayed']} replayed, {r['before_start']} stamped before the start")
        print(f"sls sim: {runner.summary()}{extra}", file=sys.stderr, flush=True)
        if flight_log is not None:
            print(f"sls sim: ULog flight logs: {', '.join(map(str, flight_log.paths)) or 'none'}",
                  file=sys.stderr, flush=True)
    if runner.failure is not None:
        print(f"sls sim: error: {runner.failure}", file=sys.stderr, flush=True)
    return status
