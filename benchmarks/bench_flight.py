"""Closed-loop flight benchmark: ``sls sim --lockstep`` in its own process, the offboard client
over UDP loopback, one control step per simulator tick.

Run:  .venv/bin/python benchmarks/bench_flight.py [--controller dea] [--rate 250] [--duration 10]
      [--no-pin]

Flies the whole plan (take-off, transfer, figure-8, land) and prints, for the OFFBOARD phase:
simulated seconds per wall-clock second (the speed-up over real time) and the mean wall time per
control cycle split into telemetry (waiting for and parsing the next sample — this includes the
simulator's own tick, which runs while the client waits), law, mixer, send (encode, UDP, log
line) and the rest (estimation, logging, bookkeeping).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

from mixer.airframe import load_airframe
from offboard import fly
from offboard.flight_log import FlightLog
from offboard.mavlink_client import ActuatorOutput, MavlinkClient, PositionTargetOutput, UdpLink


class Timer:
    """Accumulated wall time of wrapped calls, counted only while ``active``."""

    def __init__(self) -> None:
        self.active = False
        self.total: dict[str, float] = {}

    def wrap(self, name: str, fn):
        self.total[name] = 0.0

        def timed(*a, **k):
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                if self.active:
                    self.total[name] += time.perf_counter() - t0
        return timed


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--controller", choices=("dea", "geometric", "cascaded"), default="dea")
    ap.add_argument("--rate", type=float, default=250.0)
    ap.add_argument("--duration", type=float, default=10.0, help="figure-8 seconds")
    ap.add_argument("--no-pin", dest="pin", action="store_false",
                    help="leave both processes to the scheduler (no core pinning)")
    ns = ap.parse_args(argv)
    airframe = load_airframe(None)
    timer = Timer()
    fly.mix_inverse = timer.wrap("mixer", fly.mix_inverse)
    out = Path(tempfile.mkdtemp(prefix="bench-flight-"))
    link = UdpLink(("127.0.0.1", 0), None)
    proc, port = fly.start_sim(link.port, ns.rate, True, None, out / "sim.log")
    link.remote = ("127.0.0.1", port)
    if ns.pin and len(os.sched_getaffinity(0)) >= 2:  # one core each: the split shows who waits
        cpus = sorted(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpus[0]})
        os.sched_setaffinity(proc.pid, {cpus[1]})
    log = FlightLog(out / "flight.jsonl")
    client = MavlinkClient(link, log, airframe.body.L, ns.rate)
    client.poll = timer.wrap("telemetry", client.poll)
    client._handle = timer.wrap("parse", client._handle)
    plan = lambda p0, yaw: fly.make_plan("figure8", None, ns.duration, p0, yaw)  # noqa: E731
    if ns.controller == "cascaded":
        guidance = fly.CascadedGuidance(plan, airframe.body.L, PositionTargetOutput(client))
    else:
        make = fly.controller_factory(ns.controller, airframe, ns.rate)

        def make_timed(traj):
            ctrl = make(traj)
            timed = timer.wrap("law", ctrl.__call__)
            return type("Timed", (), {"__call__": lambda self, t, x: timed(t, x),
                                      "reset": lambda self, t, x: ctrl.reset(t, x)})()
        guidance = fly.MotorGuidance(make_timed, plan, airframe, ActuatorOutput(client))
    guidance.output.send = timer.wrap("send", guidance.output.send)
    marks: list[tuple[float, float]] = []

    def progress(t: float, mode: str, rec: dict) -> None:
        if client.phase == "offboard":
            timer.active = True
            marks.append((t, time.perf_counter()))

    land = client.land

    def land_untimed() -> None:
        timer.active = False
        land()

    client.land = land_untimed
    try:
        client.connect(fly.SIM_START_S)
        home = client.tel.home
        client.fly(guidance, takeoff_rel_alt=float(home[2]) + 3.0 + airframe.body.L,
                   progress=progress)
    finally:
        fly.stop_sim(proc)
        link.close()
        log.close()
    (t0, w0), (t1, w1) = marks[0], marks[-1]
    n = len(marks) - 1
    wall = w1 - w0
    print(f"controller {ns.controller}, control rate {ns.rate:g} Hz, lockstep, "
          f"{t1 - t0:.2f} s simulated in {wall:.2f} s wall: {(t1 - t0) / wall:.1f}x real time")
    parts = dict(timer.total)
    parts["telemetry"] -= parts["parse"]  # waiting: the simulator's tick and the UDP hops
    parts["other"] = wall - sum(parts.values())
    names = {"telemetry": "telemetry wait (simulator tick, UDP)",
             "parse": "telemetry parse + log", "law": "law (incl. trajectory)", "mixer": "mixer",
             "send": "send (encode, UDP, log)", "other": "other (estimate, step log)"}
    print(f"per cycle ({n} cycles), mean wall time:")
    for name, tot in parts.items():
        print(f"  {names[name]:<38} {1e6 * tot / n:8.1f} us  ({100 * tot / wall:4.1f} %)")
    print(f"  {'total':<38} {1e6 * wall / n:8.1f} us  (real time: {1e6 / ns.rate:.0f} us; "
          f"20x: {1e6 / ns.rate / 20:.0f} us)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
