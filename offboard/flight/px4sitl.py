"""A real PX4 SITL and ``sls sim --sitl`` as its physics, started and stopped as one pair.

:class:`Px4Sitl` starts the simulator (``python -m sim_bridge --sitl``, the TCP server of PX4's
simulator API) and then PX4 (``run.sh ext N`` of a folder as ``../shared/px4-sitl``, or
``bin/px4`` of a PX4 build folder with the same environment), each in a process group of its
own, and stops both (PX4 first; SIGTERM, then SIGKILL) and checks them gone. PX4's working
folder (parameters, dataman, the ULog of each armed flight under ``log/``) is a fresh folder,
so every start is a cold start from the airframe's parameters; :meth:`Px4Sitl.keep_ulogs`
moves its ULogs out. Ports of instance ``N``: simulator TCP ``4560+N``, PX4's offboard link UDP
``14580+N`` (PX4's side; a client speaks first, see docs/px4-sitl.md), GCS ``18570+N``, the
load link UDP ``14700+N`` (:data:`LOAD_PORT`); :func:`free_instance` finds an ``N`` whose ports
are all free.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from mavwire.px4 import GCS_BIND_PORT, OFFBOARD_BIND_PORT, OFFBOARD_REMOTE_PORT, SIMULATOR_PORT

#: The load link of instance N goes to UDP ``LOAD_PORT + N`` (``sls sim --sitl``'s default,
#: passed to it explicitly as ``--load-port``).
LOAD_PORT = 14700
PX4_AIRFRAME = "10016"  # PX4's quad airframe without a built-in simulator (``run.sh ext``)
SIM_READY_LINE = "waiting for PX4"  # the simulator's start-up line: its TCP server listens
START_TIMEOUT_S = 30.0  # wall s for the simulator to listen
STOP_GRACE_S = 10.0  # wall s between SIGTERM and SIGKILL
_PR_SET_PDEATHSIG = 1  # prctl option


class Px4SitlError(RuntimeError):
    """PX4 or its simulator cannot be started, or has stopped."""


def check_build(path: str | Path) -> Path:
    """The PX4 SITL folder ``path``, checked.

    Parameters
    ----------
    path : str or Path
        A folder with ``run.sh`` and ``bin/px4`` (as ``../shared/px4-sitl``), or a PX4 build
        folder with ``bin/px4`` and ``etc/`` (e.g. ``build/px4_sitl_default``).

    Returns
    -------
    Path
        The folder, resolved.

    Raises
    ------
    Px4SitlError
        When it is neither, in one line.
    """
    root = Path(path).expanduser()
    if not root.is_dir():
        raise Px4SitlError(f"no PX4 SITL folder at {path}")
    root = root.resolve()
    if not os.access(root / "bin" / "px4", os.X_OK):
        raise Px4SitlError(f"{root}: no runnable bin/px4 (expected a PX4 SITL folder with "
                           "run.sh, or a PX4 build folder with bin/px4 and etc/)")
    if not (root / "run.sh").is_file() and not (root / "etc").is_dir():
        raise Px4SitlError(f"{root}: neither run.sh nor etc/ next to bin/px4")
    return root


def runnable_tree(root: Path, scratch: Path) -> Path:
    """A folder PX4 can run from: ``root`` itself, or, where its ``bin/px4-*`` client commands
    are not runnable (links a copy turned into 3-byte files holding ``px4``), a folder of links
    to ``root`` whose ``bin/px4-*`` link to ``px4`` again (PX4's start script runs them).

    Parameters
    ----------
    root : Path
        As :func:`check_build` gives it.
    scratch : Path
        A folder for the links (created when needed).

    Returns
    -------
    Path
        ``root`` or the folder of links.
    """
    commands = [f for f in (root / "bin").iterdir() if f.name.startswith("px4-")]
    if all(os.access(f, os.X_OK) for f in commands):
        return root
    tree = scratch / "px4-tree"
    if (tree / "bin" / "px4").exists():  # made before
        return tree
    (tree / "bin").mkdir(parents=True, exist_ok=True)
    for f in root.iterdir():
        if f.name != "bin":
            (tree / f.name).symlink_to(f)
    for f in (root / "bin").iterdir():
        command = f.name.startswith("px4-") and f.stat().st_size < 8  # a link's target, "px4"
        (tree / "bin" / f.name).symlink_to("px4" if command else f)
    return tree


def instance_ports(instance: int) -> list[tuple[int, int]]:
    """The ports instance ``N`` needs free: (socket type, port) for the simulator (TCP
    4560+N), PX4's offboard and GCS links (UDP 14580+N, 18570+N), the offboard link's remote
    (UDP 14540+N) and the load link (UDP 14700+N).

    Parameters
    ----------
    instance : int
        PX4 instance N.

    Returns
    -------
    list of (int, int)
        ``(socket.SOCK_STREAM or socket.SOCK_DGRAM, port)``.
    """
    udp = [OFFBOARD_BIND_PORT, GCS_BIND_PORT, OFFBOARD_REMOTE_PORT, LOAD_PORT]
    return [(socket.SOCK_STREAM, SIMULATOR_PORT + instance)] + [
        (socket.SOCK_DGRAM, p + instance) for p in udp]


def _port_free(kind: int, port: int) -> bool:
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_instance(first: int = 0, last: int = 99) -> int:
    """The first PX4 instance in ``[first, last]`` whose ports (:func:`instance_ports`) are all
    free on loopback and whose PX4 lock file (``/tmp/px4_lock-N``) is absent.

    Parameters
    ----------
    first, last : int
        The range to search.

    Returns
    -------
    int
        The instance.

    Raises
    ------
    Px4SitlError
        When none is free.
    """
    for n in range(first, last + 1):
        if (all(_port_free(kind, port) for kind, port in instance_ports(n))
                and not Path(f"/tmp/px4_lock-{n}").exists()):
            return n
    raise Px4SitlError(f"no free PX4 instance in {first}..{last} (ports in use)")


def _die_with_parent() -> None:
    """In a child, before it runs: its own session (and process group), and SIGTERM from the
    kernel when its parent dies (Linux ``PR_SET_PDEATHSIG``), so a killed parent leaves none."""
    os.setsid()
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


def start_group(cmd: list[str], log: Path, env: dict[str, str] | None = None,
                cwd: Path | None = None) -> subprocess.Popen:
    """A process in a session and process group of its own, stdout and stderr to ``log``.

    Parameters
    ----------
    cmd : list of str
        The command.
    log : Path
        Its output file (overwritten).
    env : dict, optional
        Its environment (default: ours).
    cwd : Path, optional
        Its working folder.

    Returns
    -------
    Popen
        The process (leader of its group).
    """
    with open(log, "wb") as out:
        return subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=out,
                                stderr=subprocess.STDOUT, env=env, cwd=cwd,
                                preexec_fn=_die_with_parent)


def stop_group(proc: subprocess.Popen, grace: float = STOP_GRACE_S) -> float:
    """SIGTERM ``proc``'s process group, SIGKILL what is left after ``grace`` s, and wait up to
    5 s more for the group to go (:func:`group_gone` tells whether it went). Never raises.

    Parameters
    ----------
    proc : Popen
        As :func:`start_group` gave it.
    grace : float
        Wall-clock seconds.

    Returns
    -------
    float
        Wall-clock seconds from the SIGTERM until the group's leader had exited.
    """
    t0 = time.monotonic()
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGTERM)
    try:
        proc.wait(grace)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(5)
    took = time.monotonic() - t0
    for _ in range(50):  # children of the group exit after its leader
        if group_gone(proc):
            return took
        time.sleep(0.1)
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)
    return took


def group_gone(proc: subprocess.Popen) -> bool:
    """Whether no process of ``proc``'s process group is left.

    Parameters
    ----------
    proc : Popen
        As :func:`start_group` gave it.

    Returns
    -------
    bool
        True when the group is empty.
    """
    try:
        os.killpg(proc.pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:  # the id went to another user's process
        return True
    return False


def last_line(log: Path) -> str:
    """The last non-empty line of a text file.

    Parameters
    ----------
    log : Path
        The file (e.g. a process' console log).

    Returns
    -------
    str
        The line, stripped; '' when there is none or the file cannot be read.
    """
    try:
        lines = log.read_text(errors="replace").strip().splitlines()
    except OSError:
        return ""
    return lines[-1].strip() if lines else ""


class Px4Sitl:
    """PX4 SITL instance ``instance`` of ``build`` with ``sls sim --sitl`` as its simulator.

    Parameters
    ----------
    build : Path
        The PX4 SITL folder (:func:`check_build`).
    instance : int
        PX4 instance N (ports as in the module docstring; MAVLink system N + 1).
    logdir : Path
        Where ``sim.log`` and ``px4.log`` (their consoles) go.
    workdir : Path
        PX4's working folder (created; should be new or empty: a cold start).
    sim_options : list of str, optional
        More options of ``sls sim --sitl`` (e.g. ``["--airframe", FILE]``).
    """

    def __init__(self, build: Path, instance: int, logdir: Path, workdir: Path,
                 sim_options: list[str] | None = None) -> None:
        self.build, self.instance = build, instance
        self.logdir, self.workdir = logdir, workdir
        self.sim_options = list(sim_options or [])
        self.sim_log, self.px4_log = logdir / "sim.log", logdir / "px4.log"
        self.sim: subprocess.Popen | None = None
        self.px4: subprocess.Popen | None = None
        self.px4_started = math.nan  # wall clock (time.monotonic) when PX4 was started

    @property
    def offboard_port(self) -> int:
        """PX4's offboard link, UDP port on PX4's side (14580+N)."""
        return OFFBOARD_BIND_PORT + self.instance

    @property
    def load_port(self) -> int:
        """The load link's UDP port (14700+N), where the simulator sends the load's state."""
        return LOAD_PORT + self.instance

    def start(self, timeout: float = START_TIMEOUT_S) -> None:
        """Start the simulator, wait until it listens, then start PX4.

        Parameters
        ----------
        timeout : float
            Wall-clock seconds for the simulator to listen.

        Raises
        ------
        Px4SitlError
            When the simulator exits or does not listen in time, or PX4 exits at once.
        """
        n = self.instance
        self.logdir.mkdir(parents=True, exist_ok=True)
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.sim = start_group([sys.executable, "-m", "sim_bridge", "--sitl", "--instance",
                                str(n), "--load-port", str(self.load_port), *self.sim_options],
                               self.sim_log)
        t0 = time.monotonic()
        while SIM_READY_LINE not in self.sim_log.read_text(errors="replace"):
            if self.sim.poll() is not None:
                raise Px4SitlError(f"the simulator exited ({self.sim.returncode}): "
                                   f"{last_line(self.sim_log)}")
            if time.monotonic() - t0 > timeout:
                raise Px4SitlError(f"the simulator did not listen within {timeout:.0f} s")
            time.sleep(0.05)
        tree = runnable_tree(self.build, self.workdir.parent)
        env = dict(os.environ, PX4_WORKDIR=str(self.workdir))
        if (tree / "run.sh").is_file():
            cmd = ["bash", str(tree / "run.sh"), "ext", str(n)]
        else:  # a build folder: what run.sh ext does
            env["PX4_SYS_AUTOSTART"] = PX4_AIRFRAME
            for name in ("PX4_SIMULATOR", "PX4_SIM_MODEL"):
                env.pop(name, None)
            cmd = [str(tree / "bin" / "px4"), "-d", "-i", str(n), "-w", str(self.workdir),
                   str(tree / "etc")]
        self.px4_started = time.monotonic()
        self.px4 = start_group(cmd, self.px4_log, env, cwd=self.workdir)
        time.sleep(0.2)
        self.check()

    def check(self) -> None:
        """Raise :class:`Px4SitlError` when PX4 or the simulator has exited."""
        for name, proc, log in (("PX4", self.px4, self.px4_log),
                                ("the simulator", self.sim, self.sim_log)):
            if proc is not None and proc.poll() is not None:
                raise Px4SitlError(f"{name} exited ({proc.returncode}): {last_line(log)}")

    def stop(self) -> bool:
        """Stop PX4, then the simulator (each: SIGTERM, SIGKILL after :data:`STOP_GRACE_S`).
        Never raises.

        Returns
        -------
        bool
            True when both process groups are gone.
        """
        gone = True
        for proc in (self.px4, self.sim):
            if proc is not None:
                stop_group(proc)
                gone = group_gone(proc) and gone
        return gone

    def said(self, *keys: str) -> list[str]:
        """PX4's console lines containing one of ``keys`` (all lines when none is given).

        Parameters
        ----------
        *keys : str
            Substrings.

        Returns
        -------
        list of str
            The lines, stripped, in order.
        """
        try:
            lines = self.px4_log.read_text(errors="replace").splitlines()
        except OSError:
            return []
        return [ln.strip() for ln in lines if not keys or any(k in ln for k in keys)]

    def keep_ulogs(self, out: Path) -> list[Path]:
        """Move PX4's ULogs (``*.ulg`` under the working folder's ``log/``) into ``out``, named
        ``px4-<date>-<time>.ulg`` (PX4 writes one per arming; call after :meth:`stop`).

        Parameters
        ----------
        out : Path
            The flight's output folder.

        Returns
        -------
        list of Path
            The moved files, oldest first.
        """
        moved = []
        for f in sorted((self.workdir / "log").glob("*/*.ulg")):
            dest = out / f"px4-{f.parent.name}-{f.stem}.ulg"
            shutil.move(str(f), dest)
            moved.append(dest)
        return moved
