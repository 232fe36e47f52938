"""The two vehicles the conformance flows run against: the emulator (``sls sim --instance N``, real
time) and a real PX4 SITL with its built-in simulator (``run.sh sih N``).

Both serve PX4 SITL instance N's MAVLink ports: the offboard link on UDP 14580+N, the GCS link on
18570+N. PX4 sends its offboard link to 14540+N only for N ≤ 9 (14549 above) and both answer the
first sender on a link and keep it, so every client here speaks first, from a port of its own
(``udpout``), and a vehicle serves one client per link: each flow starts its vehicle afresh.
"""

from __future__ import annotations

import errno
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PX4_DIR = Path(os.environ.get("SLS_PX4_SITL") or ROOT.parent / "shared" / "px4-sitl")
#: the instance numbers the flows may use (the first whose ports are free is taken)
INSTANCES = range(int(os.environ.get("SLS_CONFORMANCE_INSTANCE", "90")), 100)
OFFBOARD_PORT, GCS_PORT = 14580, 18570
# further UDP ports PX4 SITL instance N binds: payload, gimbal, SIH display
_PX4_PORTS = (14280, 13030, 19450)
TARGETS = ("emulator", "px4")


def px4_missing() -> str | None:
    """Why the PX4 target cannot run here (one line), or None."""
    if not ((PX4_DIR / "run.sh").is_file() and (PX4_DIR / "bin" / "px4").is_file()):
        return f"no PX4 SITL build at {PX4_DIR} (set SLS_PX4_SITL)"
    return None


def _port_taken(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError as exc:
            return exc.errno == errno.EADDRINUSE
    return False


def _ports(instance: int, px4: bool) -> list[int]:
    base = (OFFBOARD_PORT, GCS_PORT) + (_PX4_PORTS if px4 else ())
    return [b + instance for b in base]


def free_instance(px4: bool) -> int:
    """The first instance in :data:`INSTANCES` whose ports nobody has bound."""
    for n in INSTANCES:
        if not any(_port_taken(p) for p in _ports(n, px4)):
            return n
    raise RuntimeError(f"no free PX4 SITL instance in {INSTANCES.start}..{INSTANCES.stop - 1}")


def px4_tree(tmp: Path) -> Path:
    """The PX4 SITL folder to run: :data:`PX4_DIR`, or, where its ``bin/px4-*`` client
    commands are plain files holding ``px4`` (links turned into files by a copy), a folder of
    links to it whose ``bin/px4-*`` link to ``px4`` again."""
    if os.access(PX4_DIR / "bin" / "px4-param", os.X_OK):
        return PX4_DIR
    tree = tmp / "px4-sitl"
    (tree / "bin").mkdir(parents=True)
    for name in ("run.sh", "etc"):
        (tree / name).symlink_to(PX4_DIR / name)
    for f in (PX4_DIR / "bin").iterdir():
        command = f.name.startswith("px4-") and f.stat().st_size < 8
        (tree / "bin" / f.name).symlink_to("px4" if command else f)
    return tree


@dataclass
class Vehicle:
    """One started vehicle: which target, its instance, ports and process.

    Parameters
    ----------
    target : str
        ``"emulator"`` or ``"px4"``.
    instance : int
        PX4 SITL instance number N (system id N+1).
    proc : subprocess.Popen
        Its process, leader of a process group of its own.
    log : Path
        Its console output.
    """

    target: str
    instance: int
    proc: subprocess.Popen
    log: Path
    notes: dict[str, object] = field(default_factory=dict)

    @property
    def sysid(self) -> int:
        """The vehicle's MAVLink system id."""
        return self.instance + 1

    def port(self, link: str = "offboard") -> int:
        """The UDP port the vehicle listens on for ``link`` (``"offboard"`` or ``"gcs"``)."""
        return (OFFBOARD_PORT if link == "offboard" else GCS_PORT) + self.instance

    def mavsdk_url(self) -> str:
        """MAVSDK's address of the offboard link (the client speaks first)."""
        return f"udpout://127.0.0.1:{self.port()}"

    def pymavlink_url(self, link: str = "offboard") -> str:
        """pymavlink's address of a link (the client speaks first)."""
        return f"udpout:127.0.0.1:{self.port(link)}"

    def alive(self) -> bool:
        """The vehicle's process still runs."""
        return self.proc.poll() is None

    def tail(self, lines: int = 3) -> str:
        """The last lines of its console."""
        text = self.log.read_text(errors="replace").strip().splitlines()
        return " | ".join(text[-lines:])


def start(target: str, tmp: Path, *options: str) -> Vehicle:
    """Start a vehicle and wait until it listens on its offboard link.

    Parameters
    ----------
    target : str
        ``"emulator"`` or ``"px4"``.
    tmp : Path
        A folder for its console log (and PX4's working folder).
    *options : str
        Extra ``sls sim`` options (emulator only).

    Returns
    -------
    Vehicle
        The running vehicle; stop it with :func:`stop`.
    """
    px4 = target == "px4"
    n = free_instance(px4)
    log = tmp / f"{target}.log"
    env = dict(os.environ)
    if px4:
        env["PX4_WORKDIR"] = str(tmp / "px4")
        cmd = ["bash", str(px4_tree(tmp) / "run.sh"), "sih", str(n)]
    else:
        cmd = [sys.executable, "-m", "sim_bridge", "--instance", str(n), *options]
    with open(log, "wb") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, cwd=ROOT, env=env,
                                start_new_session=True)
    vehicle = Vehicle(target, n, proc, log)
    t0 = time.monotonic()
    while not _port_taken(vehicle.port()):
        if not vehicle.alive() or time.monotonic() - t0 > 30:
            stop(vehicle)
            raise RuntimeError(f"{target} did not open UDP {vehicle.port()}: {vehicle.tail()}")
        time.sleep(0.05)
    return vehicle


def stop(vehicle: Vehicle, grace: float = 10.0) -> None:
    """SIGTERM the vehicle's process group, SIGKILL what is left after ``grace`` s."""
    proc = vehicle.proc
    try:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
            try:
                proc.wait(grace)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(5)
        for _ in range(50):  # children of the group exit after its leader
            os.killpg(proc.pid, 0)
            time.sleep(0.1)
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
