#!/usr/bin/env python3
"""Fly the thesis' figure-8 with the DEA controller over MAVLink (pymavlink) against ``sls sim``.

The script is what ``sls fly --connect`` does, spelled out with the library's pieces: a UDP link
to the autopilot, the MAVLink client and its flight plan (arm, take off until the load hangs
settled, stream, OFFBOARD, the trajectory, LAND, disarm), the DEA controller and the mixer
behind the motor-level output stage, and the flight log with its summary.

Run:

    python examples/fly_figure8_pymavlink.py [--duration 8] [--instance 17] [--out DIR]

By default it starts ``sls sim --instance 17 --lockstep`` itself (lockstep: simulated time
advances one tick per command, so the flight runs as fast as both sides compute) and stops it
at the end. With ``--connect URL`` it flies a vehicle already running, e.g. ``sls sim
--lockstep`` in another terminal and ``--connect udpin://0.0.0.0:14540``.
"""

from __future__ import annotations

import math
import signal
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

from airframe import load_airframe
from mavwire.px4 import OFFBOARD_REMOTE_PORT
from mavwire.spin import lockstep_spin
from offboard.cli.args import ArgumentParser
from offboard.control.trajectory import THESIS_CENTER
from offboard.flight.client import FlightError, MavlinkClient
from offboard.flight.guidance import MotorGuidance, controller_factory, make_plan
from offboard.flight.link import UdpLink
from offboard.flight.log import FlightLog, read_log
from offboard.flight.outputs import ActuatorOutput
from offboard.flight.simproc import stop_sim
from offboard.flight.summary import format_summary, summarize

RATE_HZ = 250.0  # control rate = the simulator's tick rate (its default)


def start_sim(instance: int) -> subprocess.Popen:
    """Start ``sls sim --instance N --lockstep`` (no GCS link); the process.

    Parameters
    ----------
    instance : int
        PX4 SITL instance number: the simulator sends to UDP port 14540 + N.

    Returns
    -------
    subprocess.Popen
        The simulator's process; stop it with :func:`offboard.flight.simproc.stop_sim`.
    """
    return subprocess.Popen([sys.executable, "-m", "sim_bridge", "--instance", str(instance),
                             "--lockstep", "--rate", repr(RATE_HZ), "--no-gcs", "--quiet"],
                            stdin=subprocess.DEVNULL)


def fly_figure8(link: UdpLink, duration: float, out: Path,
                check: Callable[[], None] | None = None) -> dict:
    """Fly the figure-8 on ``link``; the flight's summary.

    Parameters
    ----------
    link : UdpLink
        The link to the autopilot.
    duration : float
        Seconds of figure-8 after the transfer to its centre.
    out : Path
        Folder for ``flight.jsonl`` and ``flight.tlog``.
    check : callable, optional
        Called while waiting for the autopilot; raises :class:`FlightError` to give up (e.g.
        when the simulator's process has exited).

    Returns
    -------
    dict
        The summary of :func:`offboard.flight.summary.summarize` (``max_error_all_m``: largest
        load error in OFFBOARD, m), with ``complete`` (landed and disarmed) added.
    """
    airframe = load_airframe()  # the thesis' vehicle (Table 3.1)
    L = airframe.body.L
    log = FlightLog(out / "flight.jsonl")
    client = MavlinkClient(link, log, cable_length=L, rate_hz=RATE_HZ)
    # the DEA controller (its law derived and compiled now, or loaded from the cache), behind
    # the mixer, its motor commands sent as SET_ACTUATOR_CONTROL_TARGET
    make = controller_factory("dea", airframe, RATE_HZ)
    guidance = MotorGuidance(make, lambda p0, yaw: make_plan("figure8", None, duration, p0, yaw),
                             airframe, ActuatorOutput(client))
    complete = False
    try:
        client.connect(timeout=20.0, check=check)
        home_z = float(client.tel.home[2])
        # take off to where the load hangs at the figure-8's centre height
        client.fly(guidance, takeoff_rel_alt=home_z - THESIS_CENTER[2] + L)
        complete = True
    except (FlightError, KeyboardInterrupt) as exc:
        reason = str(exc) or "interrupted"
        print(f"aborted: {reason}", file=sys.stderr)
        if client.tel.sysid:  # hand the vehicle to the autopilot's LAND
            client.abort(reason)
    log.flush()
    metrics_from = guidance.plan.metrics_from if guidance.plan else 0.0
    summary = summarize(read_log(log.path), metrics_from)
    log.close()
    summary["complete"] = complete
    return summary


def main(argv: list[str] | None = None) -> int:
    """Parse the command line, start the simulator unless ``--connect``, fly; exit status."""
    p = ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=8.0,
                   help="seconds of figure-8 after the transfer (default 8, one period)")
    p.add_argument("--instance", type=int, default=17,
                   help="sls sim instance to start (default 17: UDP 14557)")
    p.add_argument("--connect", metavar="URL", help="fly a running vehicle instead, e.g. "
                   "udpin://0.0.0.0:14540")
    p.add_argument("--out", type=Path, help="folder for the flight log (default: a new "
                   "temporary folder)")
    args = p.parse_args(argv)
    if not (0 < args.duration <= 600 and 0 <= args.instance <= 100):
        p.error("--duration must be in (0, 600] s and --instance in 0..100")
    url = args.connect or f"udpin://127.0.0.1:{OFFBOARD_REMOTE_PORT + args.instance}"
    try:
        link = UdpLink.from_url(url)
    except (ValueError, OSError) as exc:
        p.error(str(exc))
    link.spin_s = lockstep_spin(args.connect is None)  # lockstep: poll briefly, do not sleep
    out = args.out or Path(tempfile.mkdtemp(prefix="figure8-"))
    out.mkdir(parents=True, exist_ok=True)
    # SIGTERM as Ctrl-C: leave through the finally below, which stops the simulator
    signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum))
    proc = None if args.connect else start_sim(args.instance)

    def sim_running() -> None:
        if proc is not None and proc.poll() is not None:
            raise FlightError(f"the simulator exited ({proc.returncode})")

    try:
        summary = fly_figure8(link, args.duration, out, sim_running)
    finally:
        link.close()
        if proc is not None:
            stop_sim(proc)
    print(format_summary(summary))
    worst = summary.get("max_error_all_m", math.nan)
    print(f"largest load error in OFFBOARD: {100 * worst:.2f} cm")
    print(f"flight log: {out / 'flight.jsonl'}")
    return 0 if summary["complete"] and math.isfinite(worst) else 1


if __name__ == "__main__":
    sys.exit(main())
