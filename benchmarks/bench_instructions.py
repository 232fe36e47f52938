"""Instructions per lockstep control cycle: a cost that does not drift with the machine.

Run:  .venv/bin/python benchmarks/bench_instructions.py [--cycles 250]

Wall-clock speed-ups on a shared virtual machine swing by a factor of two and more within
minutes (``bench_flight.py``); instruction counts do not. This flies what ``sls fly`` flies (DEA,
figure-8, 250 Hz) against the emulated autopilot in one process: whenever the client waits for a
sample, the emulator first handles what the client sent, as ``sls sim --lockstep`` would on its
own core (and ticks once if nothing did, as it free-runs when the client is silent). The flight
runs twice under valgrind's callgrind with figure-8 durations ``--cycles`` control periods
apart; the difference of the two instruction totals over the difference of their OFFBOARD steps
is the cost of one control cycle, client and simulator together, without the start-up. The same
is done for the simulator alone (``bench_sim_tick.py``'s tick), which gives the client's share.
Needs valgrind (Debian package ``valgrind``); takes a few minutes.
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from mixer.airframe import load_airframe
from offboard import fly
from offboard.flight_log import FlightLog
from offboard.mavlink_client import ActuatorOutput, MavlinkClient, UdpLink
from sim_bridge.autopilot import Autopilot
from sim_bridge.cli import SimRunner
from sim_bridge.link import LOCALHOST, Endpoint
from sim_bridge.telemetry import StreamTable

RATE_HZ = 250.0
BASE_S = 1.0  # figure-8 seconds of the shorter flight


def fly_in_process(figure8_s: float) -> int:
    """One flight of client and emulator in this process; the OFFBOARD steps flown."""
    airframe = load_airframe(None)
    tick = 1.0 / RATE_HZ
    ap = Autopilot(airframe, sysid=1, tick=tick)
    ep = Endpoint("offboard", 0, 9, 1)
    runner = SimRunner(ap, [(ep, StreamTable("offboard", tick, ap.plant.substep(tick)))],
                       lockstep=True, grace=0.2, duration=0.0)
    link = UdpLink((LOCALHOST, 0), (LOCALHOST, ep.sock.getsockname()[1]))
    ep._remote = (LOCALHOST, link.port)
    wait = link.wait

    def emulator_then_wait(timeout: float) -> bool:
        if not runner._service([ep]):
            runner._tick()
        return wait(timeout)

    link.wait = emulator_then_wait
    steps = [0]

    def count(t: float, mode: str, rec: dict) -> None:
        steps[0] += client.phase == "offboard"

    with tempfile.TemporaryDirectory(prefix="bench-instructions-") as out:
        log = FlightLog(Path(out) / "flight.jsonl")
        client = MavlinkClient(link, log, airframe.body.L, RATE_HZ)
        plan = lambda p0, yaw: fly.make_plan("figure8", None, figure8_s, p0, yaw)  # noqa: E731
        guidance = fly.MotorGuidance(fly.controller_factory("dea", airframe, RATE_HZ), plan,
                                     airframe, ActuatorOutput(client))
        try:
            client.connect(10.0)
            home = client.tel.home
            client.fly(guidance, takeoff_rel_alt=float(home[2]) + 3.0 + airframe.body.L,
                       progress=count)
        finally:
            log.close()
            link.close()
            ep.close()
    return steps[0]


def simulator_ticks(ticks: int) -> int:
    """``ticks`` lockstep ticks of the emulator alone, as ``bench_sim_tick.py`` times them."""
    sys.path.insert(0, str(Path(__file__).parent))
    import bench_sim_tick as b

    runner, ep, client, hover = b.setup(RATE_HZ, 1000.0, False)
    frames = [client.pack(b.actuator_target([w + 1e-4 * ((i + k) % 7 - 3)
                                             for k, w in enumerate(hover)])) for i in range(64)]
    for i in range(ticks):
        client.sock.sendto(frames[i % 64], client.remote)
        b.serve(runner, ep)
        client.drain()
    return ticks


def _callgrind(args: list[str]) -> tuple[int, int]:
    """(instructions, the child's count) of this script run with ``args`` under callgrind."""
    cmd = ["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null", sys.executable,
           __file__, *args]
    res = subprocess.run(cmd, capture_output=True, text=True)
    found = re.search(r"Collected : (\d+)", res.stderr)
    if res.returncode != 0 or found is None:
        tail = res.stderr.strip().splitlines()[-1:] or ["no output"]
        raise SystemExit(f"bench_instructions: the run under valgrind failed: {tail[0]}")
    return int(found.group(1)), int(res.stdout.split()[-1])


def _per_cycle(kind: str, a: float, b: float) -> float:
    """Instructions per cycle from two runs of ``kind`` with sizes ``a`` < ``b``."""
    (i1, n1), (i2, n2) = (_callgrind([f"--{kind}", repr(v)]) for v in (a, b))
    if n2 <= n1:
        raise SystemExit(f"bench_instructions: {kind}: no more cycles in the longer run")
    return (i2 - i1) / (n2 - n1)


def main(argv: list[str] | None = None) -> int:
    """Print the instructions per control cycle: all, the simulator's, the client's."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cycles", type=int, default=250, help="cycles between the two runs")
    ap.add_argument("--flight", type=float, help=argparse.SUPPRESS)  # child: figure-8 seconds
    ap.add_argument("--sim", type=float, help=argparse.SUPPRESS)  # child: simulator ticks
    ns = ap.parse_args(argv)
    if ns.flight is not None:
        print(fly_in_process(ns.flight))
        return 0
    if ns.sim is not None:
        print(simulator_ticks(int(ns.sim)))
        return 0
    if shutil.which("valgrind") is None:
        print("bench_instructions: needs valgrind (apt-get install valgrind)", file=sys.stderr)
        return 2
    if ns.cycles < 10:
        print("bench_instructions: --cycles must be >= 10", file=sys.stderr)
        return 2
    total = _per_cycle("flight", BASE_S, BASE_S + ns.cycles / RATE_HZ)
    sim = _per_cycle("sim", 200, 200 + ns.cycles)
    print(f"control at {RATE_HZ:g} Hz, DEA figure-8, lockstep; instructions per control cycle "
          f"(callgrind, {ns.cycles} cycles):")
    print(f"  client and simulator  {total / 1e3:8.1f} k")
    print(f"  simulator (tick)      {sim / 1e3:8.1f} k")
    print(f"  client                {(total - sim) / 1e3:8.1f} k")
    return 0


if __name__ == "__main__":
    sys.exit(main())
