"""Closed-loop flight benchmark: ``sls sim --lockstep`` in its own process, the offboard client
over UDP loopback, one control step per simulator tick.

Run:  .venv/bin/python benchmarks/bench_flight.py [--controller dea] [--rate 250] [--duration 10]
      [--repeat 3] [--pin | --one-core]

Flies the whole plan (take-off, transfer, figure-8, land) ``--repeat`` times as ``sls fly`` does
and prints, for each OFFBOARD phase, simulated seconds per wall-clock second (the speed-up over
real time), then their median and best. One more flight, with timers around the client's parts,
gives the mean wall time per control cycle split into the wait for the next sample (the
simulator's tick and the UDP hops while the client is idle) and the client's own work: receive
and parse the datagrams (mavwire.codec, pymavlink), telemetry bookkeeping, estimation, law, mixer,
send (encode, UDP, the log lines of the samples and the command) and the rest (the step's log
line, the next step's reference, bookkeeping). The timers cost about a microsecond each, so that
flight is slower than the others. Both processes are left to the scheduler, as under ``sls fly``
(``--pin``: a core each once they have started; ``--one-core``: both on the same core, where
their polling must give way to each other). On a shared virtual machine the speed drifts by a
factor of two and more over minutes, every part of the split with it: compare splits, not single
speed-ups.
"""

from __future__ import annotations

import argparse
import gc
import os
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from airframe import Airframe, load_airframe
from mavwire.spin import lockstep_spin
from offboard.flight import link as flight_link
from offboard.flight.client import MavlinkClient
from offboard.flight.guidance import CascadedGuidance, MotorGuidance, controller_factory, make_plan
from offboard.flight.link import UdpLink
from offboard.flight.log import FlightLog
from offboard.flight.outputs import ActuatorOutput, PositionTargetOutput
from offboard.flight.simproc import SIM_START_S, start_sim, stop_sim

NAMES = {"wait": "wait for the sample (simulator tick, UDP)",
         "receive": "receive + parse (recvfrom, decode)", "telemetry": "telemetry bookkeeping",
         "estimate": "estimate x16", "law": "law", "mixer": "mixer",
         "send": "send (encode, UDP, log lines)", "other": "other (step log, next reference)"}


CPUS = frozenset(os.sched_getaffinity(0))  # the cores this benchmark may use


class Timer:
    """Accumulated wall time of wrapped calls, counted only while ``active``."""

    def __init__(self) -> None:
        self.active = False
        self.total: dict[str, float] = {}

    def wrap(self, name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        """``fn`` with its wall time added to ``total[name]``."""
        self.total[name] = 0.0

        def timed(*a: Any, **k: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                if self.active:
                    self.total[name] += time.perf_counter() - t0
        return timed


def _cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` so far (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _instrument(timer: Timer, link: UdpLink, client: MavlinkClient, guidance: Any) -> None:
    """Wrap the client's parts in ``timer``."""
    # the link waits inside receive() as well as in wait(): time the one wait both call
    flight_link.wait_events = timer.wrap("wait", flight_link.wait_events)
    link.receive = timer.wrap("receive", link.receive)
    client._handle = timer.wrap("telemetry", client._handle)
    client.estimate = timer.wrap("estimate", client.estimate)
    if isinstance(guidance, MotorGuidance):
        make = guidance._make

        def make_timed(traj: Any) -> Any:
            ctrl = make(traj)
            timed = timer.wrap("law", ctrl.__call__)
            return type("Timed", (), {"__call__": lambda self, t, x: timed(t, x),
                                      "reset": lambda self, t, x: ctrl.reset(t, x),
                                      "prepare": lambda self, t: ctrl.prepare(t),
                                      "rate_hz": ctrl.rate_hz})()
        guidance._make = make_timed
        guidance.mixer.commands = timer.wrap("mixer", guidance.mixer.commands)
    guidance.output.send = timer.wrap("send", guidance.output.send)


def fly_once(ns: argparse.Namespace, airframe: Airframe, make: Any, timer: Timer | None) -> dict:
    """One flight with the controller constructor ``make`` (None: cascaded); the OFFBOARD
    phase's figures (and the timer's totals when given)."""
    out = Path(tempfile.mkdtemp(prefix="bench-flight-"))
    os.sched_setaffinity(0, CPUS)  # the simulator inherits it: both see every core at start
    link = UdpLink(("127.0.0.1", 0), None)
    proc, port = start_sim(link.port, ns.rate, True, None, out / "sim.log")
    link.remote = ("127.0.0.1", port)
    link.spin_s = lockstep_spin(True)
    log = FlightLog(out / "flight.jsonl")
    client = MavlinkClient(link, log, airframe.body.L, ns.rate)
    plan = lambda p0, yaw: make_plan("figure8", None, ns.duration, p0, yaw)  # noqa: E731
    if make is None:
        guidance = CascadedGuidance(plan, airframe.body.L, PositionTargetOutput(client))
    else:
        guidance = MotorGuidance(make, plan, airframe, ActuatorOutput(client))
    if timer is not None:
        _instrument(timer, link, client, guidance)
    marks: list[tuple[float, float]] = []
    cpu: list[tuple[float, float]] = []  # (client, simulator) CPU seconds at start and end

    def progress(t: float, mode: str, rec: dict) -> None:
        if client.phase == "offboard":
            if not marks:
                cpu.append((time.process_time(), _cpu_seconds(proc.pid)))
                if timer is not None:
                    timer.active = True
            marks.append((t, time.perf_counter()))

    land = client.land

    def land_untimed() -> None:
        cpu.append((time.process_time(), _cpu_seconds(proc.pid)))
        if timer is not None:
            timer.active = False
        land()

    client.land = land_untimed
    gc.freeze()  # as sls fly does
    try:
        client.connect(SIM_START_S)
        if ns.pin != "none" and len(CPUS) >= 2:
            # once both have started and seen every core (so both poll, as under ``sls fly``):
            # a core each, or both on one
            cpus = sorted(CPUS)
            os.sched_setaffinity(0, {cpus[0]})
            os.sched_setaffinity(proc.pid, {cpus[1] if ns.pin == "cores" else cpus[0]})
        home = client.tel.home
        client.fly(guidance, takeoff_rel_alt=float(home[2]) + 3.0 + airframe.body.L,
                   progress=progress)
    finally:
        stop_sim(proc)
        link.close()
        log.close()
    (t0, w0), (t1, w1) = marks[0], marks[-1]
    (c0, s0), (c1, s1) = cpu[0], cpu[-1]
    n = len(marks) - 1
    return {"cycles": n, "sim_s": t1 - t0, "wall_s": w1 - w0, "speed": (t1 - t0) / (w1 - w0),
            "client_cpu": (c1 - c0) / n, "sim_cpu": (s1 - s0) / n}


def main(argv: list[str] | None = None) -> int:
    """Fly ``--repeat`` times and print the speed-ups, then the per-cycle split of one more."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--controller", choices=("dea", "geometric", "cascaded"), default="dea")
    ap.add_argument("--rate", type=float, default=250.0)
    ap.add_argument("--duration", type=float, default=10.0, help="figure-8 seconds")
    ap.add_argument("--repeat", type=int, default=3, help="uninstrumented flights (default 3)")
    pin = ap.add_mutually_exclusive_group()
    pin.add_argument("--pin", dest="pin", action="store_const", const="cores", default="none",
                     help="a core each for client and simulator once they have started")
    pin.add_argument("--one-core", dest="pin", action="store_const", const="one",
                     help="both processes on the same core")
    ns = ap.parse_args(argv)
    airframe = load_airframe(None)
    # before any simulator starts, as sls fly does: on a new machine this derives the law
    make = (None if ns.controller == "cascaded"
            else controller_factory(ns.controller, airframe, ns.rate))
    speeds = []
    for i in range(max(1, ns.repeat)):
        r = fly_once(ns, airframe, make, None)
        speeds.append(r["speed"])
        print(f"flight {i + 1}: {r['sim_s']:.2f} s simulated in {r['wall_s']:.2f} s wall: "
              f"{r['speed']:.1f}x real time ({1e6 * r['wall_s'] / r['cycles']:.1f} us per cycle)",
              flush=True)
    print(f"controller {ns.controller}, control rate {ns.rate:g} Hz, lockstep: median "
          f"{statistics.median(speeds):.1f}x, best {max(speeds):.1f}x real time "
          f"({len(speeds)} flights; 20x = {1e6 / ns.rate / 20:.0f} us per cycle)")
    timer = Timer()
    r = fly_once(ns, airframe, make, timer)
    n, wall = r["cycles"], r["wall_s"]
    parts = dict(timer.total)
    parts["receive"] -= parts["wait"]  # receive's own work: recvfrom and pymavlink parsing
    parts["other"] = wall - sum(parts.values())
    print(f"instrumented flight ({r['speed']:.1f}x), mean wall time per cycle ({n} cycles):")
    for name in NAMES:
        if name in parts:
            tot = parts[name]
            print(f"  {NAMES[name]:<42} {1e6 * tot / n:8.1f} us  ({100 * tot / wall:4.1f} %)")
    work = wall - parts["wait"]
    print(f"  {'client work (all but the wait)':<42} {1e6 * work / n:8.1f} us")
    print(f"  {'total':<42} {1e6 * wall / n:8.1f} us")
    print(f"CPU time per cycle: client {1e6 * r['client_cpu']:.1f} us, simulator "
          f"{1e6 * r['sim_cpu']:.1f} us (both poll while they wait: CPU time includes the wait)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
