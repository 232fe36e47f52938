"""Instructions per lockstep control cycle: a cost that does not drift with the machine.

Run:  .venv/bin/python benchmarks/bench_instructions.py [--cycles 1000] [--without PATH ...]

Wall-clock speed-ups on a shared machine swing by a factor of two and more within minutes
(``bench_flight.py``); instruction counts do not. This flies what ``sls fly`` flies (DEA,
figure-8 of ``--cycles`` control periods, 250 Hz) against the emulated autopilot in one process:
whenever the client waits with nothing left to read, the emulator first handles what the client
sent, as ``sls sim --lockstep`` would on its own core (and ticks once if nothing did, as it
free-runs when the client is silent). The flight runs under valgrind's callgrind with collection
switched on only for the OFFBOARD phase (callgrind's client request, from a two-line library
that gcc builds from valgrind's own header), so start-up, take-off and landing do not count: the
total over the OFFBOARD steps is the cost of one control cycle, client and simulator together.
The same is done for ``--cycles`` ticks of the simulator alone (``bench_sim_tick.py``'s tick),
which gives the client's share.

``--without PATH`` switches off one of the fast paths that remain (:data:`FAST_PATHS`), so that
what each buys is measured by running with and without it.

Code that LLVM compiled on this machine (the control law, in the on-disk cache) may use
instructions valgrind cannot run (AVX-512), so the runs under valgrind use a cache of their
own, a copy of the user's without the compiled code, which they compile again for the processor
valgrind presents. Needs valgrind and gcc; takes a few minutes.
"""

from __future__ import annotations

import argparse
import ctypes
import os
import re
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

from airframe import load_airframe
from offboard.cache import cache_dir
from offboard.flight.client import MavlinkClient
from offboard.flight.guidance import MotorGuidance, controller_factory, make_plan
from offboard.flight.link import UdpLink
from offboard.flight.log import FlightLog
from offboard.flight.outputs import ActuatorOutput
from sim_bridge.autopilot import Autopilot
from sim_bridge.link import LOCALHOST, Endpoint
from sim_bridge.runner import SimRunner
from sim_bridge.streams import StreamTable

RATE_HZ = 250.0
# callgrind's client request (a no-op outside valgrind): collection on/off around the phase
TOGGLE_C = ("#include <valgrind/callgrind.h>\n"
            "void toggle_collect(void) { CALLGRIND_TOGGLE_COLLECT; }\n")
COMPILED_MARK = b"llvm_loading_func"  # in a cached pickle that holds LLVM machine code


def _without_odometry_frames() -> None:
    import sim_bridge.runner

    sim_bridge.runner.ODOMETRY_PAIR = None  # every tick's telemetry by snapshot and records


def _without_chained_substeps() -> None:
    import sim_bridge.rigid_body

    sim_bridge.rigid_body.MAX_CHAINED = 1


def _without_compiled_physics() -> None:
    import sim_bridge.physics

    sim_bridge.physics.compiled_taut_function = lambda k=1: None


def _without_codec() -> None:
    from mavwire.codec import Codec

    def pack(self: Codec, msg: object, mav: object) -> bytes:
        lay = self._by_type.get(type(msg))
        if lay is not None and type(msg) is lay.record:  # a record: as the message it holds
            msg = lay.cls(*msg[:lay.n_fields])
        return msg.pack(mav)

    Codec.pack = pack
    Codec.decode = lambda self, frame: None  # pymavlink decodes every frame


#: fast paths ``--without`` can switch off: name -> (what it is, how it is switched off)
FAST_PATHS: dict[str, tuple[str, Callable[[], None]]] = {
    "odometry-frames": ("the lockstep tick's two ODOMETRY framed straight from the plant's state "
                        "(sim_bridge.telemetry.OdometryFrames)", _without_odometry_frames),
    "chained-substeps": ("a step's substeps chained into one compiled call "
                         "(sim_bridge.rigid_body.chain_length)", _without_chained_substeps),
    "compiled-physics": ("taut-cable substeps as LLVM-compiled code "
                         "(sim_bridge.rigid_body.CompiledTautStep)", _without_compiled_physics),
    "codec": ("the per-step messages framed by mavwire.codec, not pymavlink", _without_codec),
}


def _toggle(library: str) -> Callable[[], None]:
    """The toggle library's ``toggle_collect``."""
    return ctypes.CDLL(library).toggle_collect


def fly_in_process(figure8_s: float, library: str) -> int:
    """One flight of client and emulator in this process, collecting only its OFFBOARD phase;
    the OFFBOARD steps flown."""
    toggle = _toggle(library)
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
        # nothing left for the client to read: the emulator's turn
        if not wait(0.0) and not runner._service([ep]):
            runner._tick()
        return wait(timeout)

    link.wait = emulator_then_wait
    steps = [0]

    def count(t: float, mode: str, rec: dict) -> None:
        if client.phase == "offboard":
            if steps[0] == 0:
                toggle()  # on: from the first OFFBOARD command sent
            steps[0] += 1

    with tempfile.TemporaryDirectory(prefix="bench-instructions-") as out:
        log = FlightLog(Path(out) / "flight.jsonl")
        client = MavlinkClient(link, log, airframe.body.L, RATE_HZ)
        land = client.land

        def land_uncounted() -> None:
            toggle()  # off: the hand-back to the autopilot
            land()

        client.land = land_uncounted
        plan = lambda p0, yaw: make_plan("figure8", None, figure8_s, p0, yaw)  # noqa: E731
        guidance = MotorGuidance(controller_factory("dea", airframe, RATE_HZ), plan, airframe,
                                 ActuatorOutput(client))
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


def simulator_ticks(ticks: int, library: str) -> int:
    """``ticks`` lockstep ticks of the emulator alone, as ``bench_sim_tick.py`` times them,
    collecting only the ticks."""
    toggle = _toggle(library)
    sys.path.insert(0, str(Path(__file__).parent))
    import bench_sim_tick as b

    runner, ep, client, hover = b.setup(RATE_HZ, 1000.0, False)
    frames = [client.pack(b.actuator_target([w + 1e-4 * ((i + k) % 7 - 3)
                                             for k, w in enumerate(hover)])) for i in range(64)]
    toggle()
    for i in range(ticks):
        client.sock.sendto(frames[i % 64], client.remote)
        b.serve(runner, ep)
        client.drain()
    toggle()
    return ticks


def build_toggle(directory: Path) -> str:
    """Compile :data:`TOGGLE_C` into a shared library in ``directory``; its path."""
    src, lib = directory / "toggle.c", directory / "toggle.so"
    src.write_text(TOGGLE_C)
    res = subprocess.run(["gcc", "-shared", "-fPIC", "-O2", "-o", str(lib), str(src)],
                         capture_output=True, text=True)
    if res.returncode != 0:
        why = (res.stderr.strip().splitlines() or ["no output"])[0]
        raise SystemExit(f"bench_instructions: cannot build the callgrind toggle: {why}")
    return str(lib)


def valgrind_cache(directory: Path) -> Path:
    """A cache for the runs under valgrind in ``directory``: the user's cache (filled first, by
    building the controller here) without the entries that hold LLVM machine code."""
    controller_factory("dea", load_airframe(None), RATE_HZ)
    target = directory / "cache"
    target.mkdir()
    for entry in cache_dir().glob("*.pkl"):
        if COMPILED_MARK not in entry.read_bytes():
            shutil.copy(entry, target / entry.name)
    return target


def per_cycle(kind: str, size: float, library: str, cache: Path, without: list[str]) -> float:
    """Instructions per cycle of ``kind`` (``flight``: figure-8 seconds; ``sim``: ticks),
    counted by callgrind over the collected phase only."""
    cmd = ["valgrind", "--tool=callgrind", "--collect-atstart=no",
           "--callgrind-out-file=/dev/null", sys.executable, __file__, f"--{kind}", repr(size),
           "--toggle", library, *(f"--without={name}" for name in without)]
    # a fixed string hash: one run-to-run difference (dict and set layouts) fewer
    env = {**os.environ, "PYTHONHASHSEED": "0", "SLS_CACHE_DIR": str(cache)}
    res = subprocess.run(cmd, capture_output=True, text=True, env=env)
    found = re.search(r"Collected : (\d+)", res.stderr)
    if res.returncode != 0 or found is None:
        lines = [ln for ln in res.stderr.strip().splitlines() if not ln.startswith("==")]
        tail = (lines or res.stderr.strip().splitlines() or ["no output"])[-1]
        raise SystemExit(f"bench_instructions: the run under valgrind failed: {tail}")
    cycles = int(res.stdout.split()[-1])
    if cycles <= 0:
        raise SystemExit(f"bench_instructions: {kind}: no cycles were counted")
    return int(found.group(1)) / cycles


def main(argv: list[str] | None = None) -> int:
    """Print the instructions per control cycle: all, the simulator's, the client's."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cycles", type=int, default=1000,
                    help="figure-8 control periods (and simulator ticks) counted")
    ap.add_argument("--without", action="append", default=[], choices=sorted(FAST_PATHS),
                    metavar="PATH", help="switch off a fast path: "
                    + "; ".join(f"{k}: {v[0]}" for k, v in FAST_PATHS.items()))
    ap.add_argument("--flight", type=float, help=argparse.SUPPRESS)  # child: figure-8 seconds
    ap.add_argument("--sim", type=float, help=argparse.SUPPRESS)  # child: simulator ticks
    ap.add_argument("--toggle", help=argparse.SUPPRESS)  # child: the toggle library
    ns = ap.parse_args(argv)
    for name in ns.without:
        FAST_PATHS[name][1]()
    if ns.flight is not None:
        print(fly_in_process(ns.flight, ns.toggle))
        return 0
    if ns.sim is not None:
        print(simulator_ticks(int(ns.sim), ns.toggle))
        return 0
    for tool in ("valgrind", "gcc"):
        if shutil.which(tool) is None:
            print(f"bench_instructions: needs {tool} (apt-get install {tool})", file=sys.stderr)
            return 2
    if ns.cycles < 10:
        print("bench_instructions: --cycles must be >= 10", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="bench-instructions-") as build:
        library = build_toggle(Path(build))
        cache = valgrind_cache(Path(build))
        total = per_cycle("flight", ns.cycles / RATE_HZ, library, cache, ns.without)
        sim = per_cycle("sim", ns.cycles, library, cache, ns.without)
    print(f"control at {RATE_HZ:g} Hz, DEA figure-8, lockstep; instructions per control cycle "
          f"(callgrind, OFFBOARD phase and {ns.cycles} simulator ticks)"
          + (f", without {', '.join(ns.without)}:" if ns.without else ":"))
    print(f"  client and simulator  {total / 1e3:8.1f} k")
    print(f"  simulator (tick)      {sim / 1e3:8.1f} k")
    print(f"  client                {(total - sim) / 1e3:8.1f} k")
    return 0


if __name__ == "__main__":
    sys.exit(main())
