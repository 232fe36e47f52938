"""``sls fly``: fly a load trajectory over MAVLink, by default against the embedded simulator.

Without ``--connect`` the command starts ``sls sim --lockstep`` as a separate process on
loopback, on free UDP ports, and stops it at the end (:mod:`offboard.flight.simproc`); it flies
``--airframe``'s vehicle, or ``--sim-airframe``'s while the controller keeps ``--airframe``'s
model (a model mismatch). The flight plan is :meth:`offboard.flight.client.MavlinkClient.fly`:
take-off until the load hangs settled, a smooth transfer from where the load is to the
trajectory's start, the trajectory, LAND, disarm. What is flown in OFFBOARD, with which
controller and output stage: :mod:`offboard.flight.guidance`.

With ``--px4 DIR`` it starts a real PX4 SITL from DIR instead (:mod:`offboard.cli.fly_px4`),
flies through PX4 (its own estimate of the vehicle, the load from the simulator's load link;
``dea`` and ``geometric`` through the rate stage, :mod:`offboard.flight.rates`), stops both and
keeps PX4's ULog. ``--output`` picks the output stage of ``dea`` and ``geometric`` (``motors``,
the default without ``--px4``; ``rates``), ``--cable`` where the cable's direction comes from
(``geometry``, the default without ``--px4``: the vehicle's and the load's positions;
``dynamics``: the load's own motion, :mod:`offboard.flight.cable`).

Output in DIR: ``flight.jsonl`` (:mod:`offboard.flight.log`), ``flight.tlog`` (every MAVLink
frame, :mod:`offboard.flight.tlog`), ``summary.json`` (:mod:`offboard.cli.fly_report`, with the
flight's ``outcome`` and both airframes), PNG plots (:mod:`offboard.flight.plots`) and
``sim.log`` (the embedded simulator's messages); with ``--px4`` also ``px4.log`` (PX4's console)
and ``px4-*.ulg``.

The command line and its checks: :mod:`offboard.cli.fly_options` (a bad value is one line,
exit 2). ``--signing-key FILE`` signs the link (MAVLink 2, :mod:`offboard.flight.signing`); the
key is read from a file only its owner may read, and neither it nor the file's path is logged.
"""

from __future__ import annotations

import argparse
import gc
import math
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from airframe import Airframe, load_airframe
from mavwire.spin import lockstep_spin
from offboard.cli.fly_options import MAX_SETPOINT_DISTANCE_M, parse, recorded_argv
from offboard.cli.fly_px4 import PX4_START_S, configure_rates, start_px4, stop_px4
from offboard.cli.fly_report import Progress, airframe_record, report
from offboard.control.interface import Controller
from offboard.control.trajectory import Trajectory
from offboard.flight.cable import LoadCable
from offboard.flight.client import FlightError, MavlinkClient
from offboard.flight.guidance import (
    CascadedGuidance,
    MotorGuidance,
    controller_factory,
    make_plan,
    start_point,
)
from offboard.flight.link import UdpLink
from offboard.flight.log import FlightLog
from offboard.flight.outputs import ActuatorOutput, PositionTargetOutput
from offboard.flight.px4link import wait_ready
from offboard.flight.px4sitl import Px4SitlError
from offboard.flight.rates import RateGuidance, RateOutput
from offboard.flight.simproc import SIM_START_S, sim_exit, start_sim, stop_sim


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


def _embedded(ns: argparse.Namespace, out: Path) -> tuple[UdpLink, subprocess.Popen]:
    """Start the embedded simulator (``sls sim``, lockstep unless ``--realtime``) on loopback
    with the vehicle of ``--sim-airframe`` or ``--airframe``; the client's link to it."""
    link = UdpLink(("127.0.0.1", 0), None)
    proc, port = start_sim(link.port, ns.rate, not ns.realtime, ns.sim_airframe or ns.airframe,
                           out / "sim.log", ns.signing_key)
    link.remote = ("127.0.0.1", port)
    link.spin_s = lockstep_spin(not ns.realtime)
    return link, proc


def _guidance(ns: argparse.Namespace, kind: str, target: list[float] | None, airframe: Airframe,
              make: Callable[[Trajectory], Controller] | None,
              client: MavlinkClient) -> MotorGuidance | CascadedGuidance:
    """What flies OFFBOARD: the controller ``make`` builds (None: ``cascaded``) through the
    output stage of ``--output``."""
    plan_of = lambda p0, yaw: make_plan(kind, target, ns.duration, p0, yaw)  # noqa: E731
    if make is None:
        return CascadedGuidance(plan_of, airframe.body.L, PositionTargetOutput(client))
    if ns.output == "rates":
        return RateGuidance(make, plan_of, airframe, RateOutput(client, tick=client.pure_ticks))
    return MotorGuidance(make, plan_of, airframe, ActuatorOutput(client))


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
    ns, kind, target = parse(sys.argv[1:] if argv is None else argv)
    airframe = load_airframe(ns.airframe)
    # the vehicle flown: the embedded simulator's (--sim-airframe, else the controller's), the
    # controller's under --px4 (its sls sim --sitl takes --airframe), unknown with --connect
    vehicle = None if ns.connect else ns.sim_vehicle or airframe
    airframes = {"airframe": airframe_record(airframe), "sim_airframe": airframe_record(vehicle)}
    out = Path(ns.out or Path("runs") / time.strftime("%Y%m%d-%H%M%S"))
    out.mkdir(parents=True, exist_ok=True)
    # built before anything starts: a policy file that does not load is one line, and the
    # law's first start (its derivation) does not run against a waiting autopilot
    make = None if ns.controller == "cascaded" else controller_factory(
        ns.controller, airframe, ns.rate, ns.policy, ns.estimate_mass)
    if ns.controller in ("dea", "dea-learned"):
        from offboard.control.tracking import spec_gains

        print("DEA gains, closed-loop poles of the error dynamics (3.15):\n"
              + spec_gains().describe())
    px4 = work = proc = None
    if ns.px4 is not None:
        started = start_px4(ns, out)
        if isinstance(started, int):
            return started
        px4, work, link = started
    elif ns.connect:
        link = UdpLink.from_url(ns.connect)
    else:
        link, proc = _embedded(ns, out)
        if ns.sim_vehicle is not None:
            print(f"the embedded simulator flies {vehicle.name} ({vehicle.source}); the "
                  f"controller's model is {airframe.name} ({airframe.source})")
    if ns.key is not None:
        link.sign(ns.key)
    log = FlightLog(out / "flight.jsonl")
    L = airframe.body.L
    log.write("header", math.nan, format="sls-flight-log/1", controller=ns.controller,
              trajectory=kind, target=target, duration=ns.duration, rate_hz=ns.rate,
              cable_length=L, airframe=airframe.name,
              estimate_mass=(ns.controller == "dea-learned" if ns.estimate_mass is None
                             else ns.estimate_mass),
              sim_airframe=airframes["sim_airframe"], connect=ns.connect,
              signing=ns.key is not None, output=ns.output, cable=ns.cable,
              sim_pid=proc.pid if proc else px4.sim.pid if px4 else None,
              px4=str(ns.px4) if px4 else None, px4_instance=px4.instance if px4 else None,
              px4_pid=px4.px4.pid if px4 else None,
              argv=recorded_argv(sys.argv[1:] if argv is None else argv))
    client = MavlinkClient(link, log, L, ns.rate, pure_ticks=px4 is None)
    if ns.cable == "dynamics":
        client.cable = LoadCable(airframe.body)
    guidance = _guidance(ns, kind, target, airframe, make, client)
    progress = Progress()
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
            configure_rates(client, guidance, airframe, px4 is not None)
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
            stop_px4(px4, work, out)
    if progress.shown and status == 0:
        sys.stderr.write("\n")
    try:
        return report(out, log, guidance, status, reason, ns.no_plots, airframes)
    finally:
        log.close()
