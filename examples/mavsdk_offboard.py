#!/usr/bin/env python3
"""Fly a short square in OFFBOARD with MAVSDK-Python (position NED setpoints) against ``sls sim``.

The emulated PX4 autopilot speaks to MAVSDK as a PX4 SITL does: connect, wait until it reports
a global position and home, arm, take off, stream position setpoints, start offboard, fly a
square, stop offboard and land. The flight is in real time.

Needs MAVSDK-Python's gRPC API with its bundled ``mavsdk_server``: ``pip install mavsdk-grpc``
(``pip install -e '.[test]'`` installs it; ``mavsdk<4``, the same API under its former name,
works too; ``mavsdk`` 4.x is a different API). Run:

    python examples/mavsdk_offboard.py [--side 2] [--duration 12] [--instance 17]

By default the script starts ``sls sim --instance 17`` itself and stops it at the end; with
``--connect URL`` it flies a vehicle that is already running instead (e.g. ``sls sim`` in
another terminal and ``--connect udpin://0.0.0.0:14540``).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import signal
import socket
import subprocess
import sys
import warnings

from mavwire.px4 import OFFBOARD_REMOTE_PORT
from offboard.cli.args import ArgumentParser
from offboard.flight.simproc import stop_sim

try:  # MAVSDK-Python's gRPC API: package mavsdk-grpc from 4.0 on
    from mavsdk_grpc import System
    from mavsdk_grpc.action import ActionError
    from mavsdk_grpc.offboard import OffboardError, PositionNedYaw
except ImportError:  # below 4 it is mavsdk, which notices its coming rename on import
    warnings.filterwarnings("ignore", message=".*renamed to 'mavsdk-grpc'", category=FutureWarning)
    from mavsdk import System
    from mavsdk.action import ActionError
    from mavsdk.offboard import OffboardError, PositionNedYaw

TAKEOFF_ALT_M = 3.0  # above home: the load (1 m below on its cable) leaves the ground
REACHED_M = 0.3  # a corner counts as reached within this distance


def start_sim(instance: int) -> subprocess.Popen:
    """Start ``sls sim --instance N`` (real time, no GCS link); the process.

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
                             "--no-gcs", "--quiet"], stdin=subprocess.DEVNULL)


def free_tcp_port() -> int:
    """A free TCP port on loopback (for mavsdk_server's gRPC interface, default 50051)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


async def first(stream, pred=lambda _: True, timeout: float = 20.0):
    """The first item of a MAVSDK telemetry stream for which ``pred`` is true.

    Parameters
    ----------
    stream : async iterator
        A MAVSDK stream, e.g. ``drone.telemetry.in_air()``.
    pred : callable
        Condition on an item.
    timeout : float
        Seconds to wait (wall clock) before ``asyncio.TimeoutError``.

    Returns
    -------
    object
        The item.
    """
    async def scan():
        async for item in stream:
            if pred(item):
                return item
        raise RuntimeError("telemetry stream ended")

    return await asyncio.wait_for(scan(), timeout)


async def fly_to(drone: System, north: float, east: float, down: float, timeout: float) -> float:
    """Command a position setpoint and wait until the vehicle is within :data:`REACHED_M`.

    Parameters
    ----------
    drone : mavsdk_grpc.System
        The connected vehicle, in offboard.
    north, east, down : float
        Target vehicle position, m, NED (local frame of the autopilot).
    timeout : float
        Seconds to wait (wall clock); the setpoint stays in force after it.

    Returns
    -------
    float
        Distance from the target when the wait ended, m.
    """
    await drone.offboard.set_position_ned(PositionNedYaw(north, east, down, 0.0))
    distance = math.inf

    def near(pv) -> bool:
        nonlocal distance
        p = pv.position
        distance = math.dist((p.north_m, p.east_m, p.down_m), (north, east, down))
        return distance < REACHED_M

    with contextlib.suppress(asyncio.TimeoutError):  # not reached in time: report the miss
        await first(drone.telemetry.position_velocity_ned(), near, timeout)
    return distance


async def mission(url: str, side: float, duration: float) -> float:
    """Connect, take off, fly the square in offboard, land; the largest corner miss, m.

    Parameters
    ----------
    url : str
        MAVSDK connection URL, e.g. ``udpin://0.0.0.0:14557``.
    side : float
        Side of the square, m.
    duration : float
        Seconds of offboard flight for the whole square (a quarter per side).

    Returns
    -------
    float
        The largest distance from a corner when its quarter of ``duration`` ended, m.
    """
    drone = System(port=free_tcp_port())  # mavsdk_server is stopped when the script exits
    await drone.connect(system_address=url)
    await first(drone.core.connection_state(), lambda s: s.is_connected)
    print("connected")
    await first(drone.telemetry.health(),
                lambda h: h.is_global_position_ok and h.is_home_position_ok)
    print("healthy: global position and home set")
    await drone.action.set_takeoff_altitude(TAKEOFF_ALT_M)
    await drone.action.arm()
    await drone.action.takeoff()
    await first(drone.telemetry.position(),
                lambda p: p.relative_altitude_m > TAKEOFF_ALT_M - 0.3, 30.0)
    pv = await first(drone.telemetry.position_velocity_ned())
    n0, e0, d0 = pv.position.north_m, pv.position.east_m, pv.position.down_m
    print(f"took off: vehicle at N {n0:.2f} E {e0:.2f} D {d0:.2f} m")

    # PX4 (and the emulator) enter OFFBOARD only with a fresh setpoint (newer than
    # COM_OF_LOSS_T); MAVSDK repeats the latest setpoint at 20 Hz, so set one and let it stream
    # a moment before offboard.start().
    await drone.offboard.set_position_ned(PositionNedYaw(n0, e0, d0, 0.0))
    await asyncio.sleep(1.5)
    await drone.offboard.start()
    print("offboard started")
    worst = 0.0
    for n, e in [(n0 + side, e0), (n0 + side, e0 + side), (n0, e0 + side), (n0, e0)]:
        miss = await fly_to(drone, n, e, d0, duration / 4)
        print(f"corner N {n:.2f} E {e:.2f}: {miss:.2f} m away")
        worst = max(worst, miss)
    await drone.offboard.stop()
    await drone.action.land()
    await first(drone.telemetry.in_air(), lambda air: not air, 40.0)
    print("landed")
    return worst


def main(argv: list[str] | None = None) -> int:
    """Parse the command line, start the simulator unless ``--connect``, fly; exit status."""
    p = ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--side", type=float, default=2.0, help="side of the square, m (default 2)")
    p.add_argument("--duration", type=float, default=12.0,
                   help="seconds of offboard flight for the square (default 12)")
    p.add_argument("--instance", type=int, default=17,
                   help="sls sim instance to start (default 17: UDP 14557)")
    p.add_argument("--connect", metavar="URL", help="fly a running vehicle instead, e.g. "
                   "udpin://0.0.0.0:14540")
    args = p.parse_args(argv)
    if not (0 < args.side <= 20 and 0 < args.duration <= 600 and 0 <= args.instance <= 100):
        p.error("--side must be in (0, 20] m, --duration in (0, 600] s, --instance in 0..100")
    url = args.connect or f"udpin://127.0.0.1:{OFFBOARD_REMOTE_PORT + args.instance}"
    # SIGTERM as Ctrl-C: leave through the finally below, which stops the simulator
    signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum))
    proc = None if args.connect else start_sim(args.instance)
    try:
        worst = asyncio.run(asyncio.wait_for(mission(url, args.side, args.duration), 120.0))
    except (ActionError, OffboardError, RuntimeError, asyncio.TimeoutError) as exc:
        print(f"mavsdk_offboard: {str(exc) or 'timed out'}", file=sys.stderr)
        return 1
    finally:
        if proc is not None:
            stop_sim(proc)
    print(f"largest corner miss: {worst:.2f} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
