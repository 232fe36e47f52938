"""``sls fly --px4 DIR``: start a real PX4 SITL for the flight, ready its rate loop, stop it.

PX4 starts from DIR on a free instance (or ``--px4-instance``) with ``sls sim --sitl`` as its
physics (:mod:`offboard.flight.px4sitl`), its working folder a new temporary one; the client
talks to it over PX4's link and the simulator's load link (:mod:`offboard.flight.px4link`). At
the end both stop, PX4's ULog is kept in the output folder and the temporary folder goes.
"""

from __future__ import annotations

import argparse
import shutil
import signal
import sys
import tempfile
from pathlib import Path

from airframe import Airframe
from offboard.cli.fly_options import MAX_INSTANCE
from offboard.flight.client import FlightError, MavlinkClient
from offboard.flight.params import read_params, set_param
from offboard.flight.px4link import PairedLink, px4_link
from offboard.flight.px4model import RATE_PARAMS, RateLoop
from offboard.flight.px4sitl import Px4Sitl, Px4SitlError, free_instance
from offboard.flight.rates import RateGuidance

PX4_START_S = 60.0  # wall s for PX4 to answer and get ready (a cold start takes about 5)
#: Set on a PX4 started by --px4 for the rate stage: PX4 1.17 and later low-pass the yaw torque
#: at MC_YAW_TQ_CUTOFF (2 Hz), a lag the law's torque does not expect (docs/px4-sitl.md)
PX4_RATE_STAGE_PARAMS = {"MC_YAW_TQ_CUTOFF": 0.0}


def start_px4(ns: argparse.Namespace, out: Path) -> tuple[Px4Sitl, Path, PairedLink] | int:
    """Start PX4 SITL from ``--px4`` with ``sls sim --sitl`` and open the client's links.

    Parameters
    ----------
    ns : argparse.Namespace
        The options of :func:`offboard.cli.fly_options.parse` (``px4``, ``px4_instance``,
        ``airframe``).
    out : Path
        The flight's output folder (PX4's and the simulator's consoles go there).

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


def stop_px4(px4: Px4Sitl, work: Path, out: Path) -> None:
    """Stop PX4 and its simulator, keep PX4's ULog in ``out``, remove the temporary folder.

    Parameters
    ----------
    px4 : Px4Sitl
        As :func:`start_px4` gave it.
    work : Path
        The temporary folder :func:`start_px4` made.
    out : Path
        The flight's output folder (PX4's ULogs are moved there as ``px4-*.ulg``).
    """
    if not px4.stop():
        print("sls fly: a process of PX4 or its simulator outlived its stop", file=sys.stderr)
    for ulog in px4.keep_ulogs(out):
        print(f"PX4's ULog: {ulog}")
    shutil.rmtree(work, ignore_errors=True)


def configure_rates(client: MavlinkClient, guidance: RateGuidance, airframe: Airframe,
                    px4: bool) -> None:
    """Give the rate stage the model of the autopilot's rate loop, from its parameters.

    The parameters read are logged as an ``event``; a PX4 started here first has its
    yaw-torque low-pass turned off (:data:`PX4_RATE_STAGE_PARAMS`, docs/px4-sitl.md).

    Parameters
    ----------
    client : MavlinkClient
        The connected client.
    guidance : RateGuidance
        The rate stage's guidance, configured in place.
    airframe : Airframe
        The controller's vehicle (its rotors give the thrust model).
    px4 : bool
        Whether the autopilot is a PX4 this command started.

    Raises
    ------
    FlightError
        When the parameters do not make a rate loop (one line).
    """
    if px4:
        for name, value in PX4_RATE_STAGE_PARAMS.items():
            set_param(client, name, value)
    params = read_params(client, RATE_PARAMS)
    client.log.write("event", client.tel.t, text="rate loop parameters", params=params)
    try:
        guidance.configure(RateLoop.from_params(params, airframe))
    except ValueError as exc:
        raise FlightError(f"rate stage: {exc}") from None
