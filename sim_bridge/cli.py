"""``sls sim``: run the simulated slung-load vehicle behind its emulated PX4 autopilot.

The program owns the clock. In real time (the default) the autopilot ticks every control period
of wall-clock time and answers messages as they arrive. With ``--lockstep`` simulated time moves
only when the offboard link sends a *tick message* (SET_ACTUATOR_CONTROL_TARGET group 0 or
SET_POSITION_TARGET_LOCAL_NED): each one is applied, then the simulation advances one control
period and the telemetry due is sent; when the offboard side is silent for longer than the grace
period (wall clock) the simulation free-runs in real time until the next tick message, so that
failsafes still trigger. ``docs/sim.md`` states the protocol in full.

``--sitl`` serves the PX4 simulator API instead, for a real PX4 SITL (see :mod:`sim_bridge.sitl`).
"""

from __future__ import annotations

import argparse
import math
import select
import signal
import sys
import time
from collections.abc import Callable, Sequence

from airframe import load_airframe
from mavwire.spin import lockstep_spin, spin
from sim_bridge.autopilot import Autopilot, StartOptions
from sim_bridge.link import LOCALHOST, SIMULATOR_PORT, Endpoint, PortPlan, mavlink
from sim_bridge.telemetry import (
    AUTOPILOT_COMPID,
    ENCODERS,
    ODOMETRY_PAIR,
    PAYLOAD_COMPID,
    OdometryFrames,
    Snapshot,
    StreamTable,
)

_RESYNC_S = 0.5  # real time: if the simulation falls this far behind, stop catching up
MAX_OFFSET_M = 10000.0  # --position, --altitude: how far from the origin a start may be, m


class _ArgError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, no usage dump
        raise _ArgError(message)


def _number(text: str) -> float:
    """An option's finite number: NaN and infinities are refused at parsing, the option named."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def _numbers(names: str) -> Callable[[str], tuple[float, ...]]:
    """An option's comma-separated finite numbers, as many as ``names`` (e.g. ``"N,E"``) has."""
    count = len(names.split(","))

    def parse(text: str) -> tuple[float, ...]:
        try:
            parts = tuple(float(v) for v in text.split(","))
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {names} numbers, got {text!r}") from None
        if len(parts) != count:
            raise argparse.ArgumentTypeError(
                f"expected {count} comma-separated numbers, got {text!r}")
        if not all(math.isfinite(v) for v in parts):
            raise argparse.ArgumentTypeError(f"expected finite numbers, got {text!r}")
        return parts

    return parse


def _key(text: str) -> bytes:
    try:
        key = bytes.fromhex(text)
    except ValueError:
        raise argparse.ArgumentTypeError("signing key must be 64 hex digits") from None
    if len(key) != 32:
        raise argparse.ArgumentTypeError("signing key must be 64 hex digits (32 bytes)")
    return key


def build_parser() -> argparse.ArgumentParser:
    """The ``sls sim`` command line."""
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
    p.add_argument("--altitude", type=_number, default=1.5,
                   help="airborne start: load height above ground, m (default 1.5)")
    p.add_argument("--position", type=_numbers("N,E"), default=(0.0, 0.0), metavar="N,E",
                   help="where the vehicle (and home) starts, m north and east of the local "
                   "origin (default 0,0)")
    p.add_argument("--heading", type=_number, default=0.0, metavar="DEG",
                   help="start heading, degrees from north, positive east (default 0)")
    p.add_argument("--wind", type=_numbers("FX,FY,FZ"), default=(0.0, 0.0, 0.0),
                   metavar="FX,FY,FZ",
                   help="steady wind force on the vehicle, N, NED (default 0,0,0)")
    p.add_argument("--gust", type=_number, default=0.0, metavar="SIGMA",
                   help="gust force standard deviation, N (Gauss-Markov, 2 s; default 0)")
    p.add_argument("--seed", type=int, default=0, help="random seed (gusts; default 0)")
    p.add_argument("--rate", type=_number, default=250.0,
                   help="control rate = tick rate, Hz (default 250; lockstep period 1/rate)")
    p.add_argument("--physics-rate", type=_number, default=1000.0,
                   help="physics integration rate, Hz (default 1000)")
    p.add_argument("--lockstep", action="store_true",
                   help="simulated time advances one tick per offboard command (docs/sim.md)")
    p.add_argument("--grace", type=_number, default=0.2,
                   help="lockstep: wall-clock silence (s) after which time free-runs (0.2)")
    p.add_argument("--duration", type=_number, default=0.0,
                   help="stop after this much simulated time, s (default: run until stopped)")
    p.add_argument("--signing-key", type=_key, metavar="HEX",
                   help="MAVLink 2 signing key (64 hex digits): sign all, accept only signed")
    p.add_argument("--sitl", action="store_true",
                   help="serve the PX4 simulator API (TCP 4560+N) for a real PX4 SITL instead")
    p.add_argument("--quiet", action="store_true", help="no start-up line")
    return p


def _check(ns: argparse.Namespace) -> None:
    if not 0 <= ns.instance <= 100:
        raise _ArgError(f"--instance must be in 0..100, got {ns.instance}")
    for name in ("offboard_port", "offboard_remote", "gcs_port", "gcs_remote"):
        v = getattr(ns, name)
        if v is not None and not 1 <= v <= 65535:
            raise _ArgError(f"--{name.replace('_', '-')} must be a UDP port, got {v}")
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


def _send_due(ep: Endpoint, due: list[str], snap: Snapshot) -> None:
    """The streams ``due`` on one link, one datagram per component in :data:`ENCODERS` order:
    the autopilot's batch, then the payload tracker's own (a device of its own on a real rig).
    Each batch is encoded just before it goes out, so the client reads the first while the next
    is built."""
    batch: list[tuple[mavlink.MAVLink_message, int]] = []
    for name in due:
        _, comp, enc = ENCODERS[name]
        if batch and comp != batch[-1][1]:
            ep.send_batch(batch)
            batch = []
        batch.append((enc(snap), comp))
    ep.send_batch(batch)


def _start_options(ns: argparse.Namespace) -> StartOptions:
    """The start options of the command line (the heading turned into radians)."""
    return StartOptions(start=ns.start, load_altitude=ns.altitude, position=ns.position,
                        yaw=math.radians(ns.heading), wind=ns.wind, gust=ns.gust, seed=ns.seed)


class SimRunner:
    """The emulated autopilot on its links, with the real-time or lockstep clock."""

    def __init__(self, autopilot: Autopilot, endpoints: list[tuple[Endpoint, StreamTable]],
                 *, lockstep: bool, grace: float, duration: float) -> None:
        self.ap = autopilot
        self.links = endpoints
        self.lockstep = lockstep
        self.grace = grace
        self.duration = duration
        self.stop = False
        self.ticks = 0
        for ep, _ in endpoints:
            autopilot.link_counters.append(ep.counters)
        self._offboard = endpoints[0][0]
        # lockstep with a core to spare: wait for the next tick message by polling, not
        # sleeping (the client on the other core answers sooner than a wake-up takes)
        self.spin_s = lockstep_spin(lockstep)
        self._odometry = {ep: OdometryFrames(ep.sysid) for ep, _ in endpoints}
        self._poller = select.poll()  # for spinning: cheaper per call than select.select
        self._by_fd = {ep.fileno(): ep for ep, _ in endpoints}
        for fd in self._by_fd:
            self._poller.register(fd, select.POLLIN)

    def _send_pending_text(self) -> None:
        for severity, text in self.ap.statustext:
            msg = mavlink.MAVLink_statustext_message(severity, text.encode())
            for ep, _ in self.links:
                ep.send(msg, AUTOPILOT_COMPID)
        self.ap.statustext.clear()

    def _tick(self) -> None:
        """Advance one tick and send what is due at its end; while some stream is faster than
        the tick, also what is due at each physics substep within it, with that substep's
        state. The bookkeeping comes after the sends."""
        ap = self.ap
        ap.tick(self._publish if self._fine() else None)
        self._publish()
        self.ticks += 1
        if self.duration and ap.t >= self.duration - 1e-9:
            self.stop = True

    def _fine(self) -> bool:
        """Some link has a stream due more often than once a tick."""
        for _, streams in self.links:  # noqa: SIM110 (per tick: a third of any()'s cost)
            if streams.fine:
                return True
        return False

    def _publish(self) -> None:
        """Pending STATUSTEXT, then the telemetry due now on each link, the offboard link's
        first, from one snapshot of the vehicle now (a lockstep client's usual tick, the two
        ODOMETRY alone, straight from the plant's state)."""
        ap = self.ap
        if ap.statustext:
            self._send_pending_text()
        t = ap.t
        snap = None
        for ep, streams in self.links:
            due = streams.due(t)
            if due == ODOMETRY_PAIR and not ep.signs:
                s, t_us, frames = ap.plant.raw_state(), int(round(t * 1e6)), self._odometry[ep]
                ep.send_frame(frames.vehicle(t_us, s, ep.next_seq(AUTOPILOT_COMPID)))
                ep.send_frame(frames.payload(t_us, s, ep.next_seq(PAYLOAD_COMPID)))
            elif due:
                if snap is None:
                    snap = ap.snapshot()
                _send_due(ep, due, snap)

    def _service(self, ready: Sequence[Endpoint]) -> bool:
        """Handle what arrived, datagram by datagram; True if a lockstep tick message was among
        it. A tick message is answered before the next datagram is read."""
        ticked = False
        ap = self.ap
        for ep, streams in self.links:
            if ep not in ready:
                continue
            ticks_here = self.lockstep and ep is self._offboard
            while (msgs := ep.receive_datagram()) is not None:
                for msg in msgs:
                    for reply, comp in ap.handle(msg, streams):
                        ep.send(reply, comp)
                    if ticks_here and ap.is_tick_message(msg):
                        self._tick()
                        ticked = True
                    elif ap.statustext:
                        self._send_pending_text()
        return ticked

    def _spin(self) -> list[Endpoint]:
        """The links with data after polling for up to :attr:`spin_s` (:func:`mavwire.spin.spin`).
        """
        return [self._by_fd[fd] for fd, _ in spin(self._poller.poll, self.spin_s)]


    def run(self) -> int:
        """Serve until stopped (signal or ``duration``); the exit status."""
        dt = self.ap.tick_s
        socks = [ep for ep, _ in self.links]
        next_wall = time.monotonic()
        last_tick_msg = time.monotonic()
        while not self.stop:
            now = time.monotonic()
            free_run = not self.lockstep or now - last_tick_msg >= self.grace
            if free_run:
                timeout = max(0.0, next_wall - now)
            else:
                timeout = max(0.0, last_tick_msg + self.grace - now)
            ready = self._spin() if not free_run and self.spin_s > 0.0 else None
            if not ready:
                ready, _, _ = select.select(socks, [], [], timeout)
            if ready and self._service(ready):
                last_tick_msg = time.monotonic()
                next_wall = last_tick_msg + dt
                continue
            now = time.monotonic()
            if free_run and now >= next_wall:
                self._tick()
                next_wall += dt
                if now - next_wall > _RESYNC_S:
                    next_wall = now
            elif self.lockstep and not free_run and now - last_tick_msg >= self.grace:
                next_wall = now
        return 0


def _run_sitl(ns: argparse.Namespace, airframe) -> int:
    from sim_bridge.sitl import SitlSimulator

    sim = SitlSimulator(airframe, port=SIMULATOR_PORT + ns.instance, rate_hz=ns.rate,
                        physics_rate_hz=ns.physics_rate, options=_start_options(ns))
    def _stop(signum: int, frame: object) -> None:
        sim.stop = True

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    if not ns.quiet:
        print(f"sls sim: PX4 simulator API on tcp {LOCALHOST}:{sim.port}, waiting for PX4",
              file=sys.stderr, flush=True)
    return sim.serve(duration=ns.duration or None)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``sls sim``; bad arguments give one line on stderr and status 2."""
    try:
        ns = build_parser().parse_args(list(sys.argv[1:] if argv is None else argv))
        _check(ns)
    except _ArgError as exc:
        print(f"sls sim: error: {exc}", file=sys.stderr)
        return 2
    links: list[tuple[Endpoint, StreamTable]] = []
    try:
        airframe = load_airframe(ns.airframe)
        if ns.sitl:
            return _run_sitl(ns, airframe)
        ports = PortPlan.for_instance(ns.instance)
        sysid = ns.sysid or ns.instance + 1
        tick = 1.0 / ns.rate
        ap = Autopilot(airframe, sysid=sysid, tick=tick, physics_rate_hz=ns.physics_rate,
                       options=_start_options(ns))
        substep = ap.plant.substep(tick)
        links.append((Endpoint("offboard", ns.offboard_port or ports.offboard_bind,
                               ns.offboard_remote or ports.offboard_remote, sysid,
                               signing_key=ns.signing_key),
                      StreamTable("offboard", tick, substep)))
        if not ns.no_gcs:
            links.append((Endpoint("gcs", ns.gcs_port or ports.gcs_bind,
                                   ns.gcs_remote or ports.gcs_remote, sysid,
                                   signing_key=ns.signing_key), StreamTable("gcs", tick, substep)))
    except (ValueError, OSError) as exc:
        print(f"sls sim: error: {exc}", file=sys.stderr)
        for ep, _ in links:
            ep.close()
        return 2
    runner = SimRunner(ap, links, lockstep=ns.lockstep, grace=ns.grace, duration=ns.duration)

    def _stop(signum: int, frame: object) -> None:
        runner.stop = True

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    if not ns.quiet:
        desc = ", ".join(f"{ep.name} udp {LOCALHOST}:{ep.sock.getsockname()[1]}" for ep, _ in links)
        print(f"sls sim: system {sysid}, {desc}, {'lockstep' if ns.lockstep else 'real time'}",
              file=sys.stderr, flush=True)
    try:
        return runner.run()
    finally:
        for ep, _ in links:
            ep.close()
