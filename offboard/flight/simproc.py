"""The embedded simulator: ``sls sim`` (``python -m sim_bridge``) as a separate process on
loopback, started and stopped by ``sls fly`` when no ``--connect`` is given.

The simulator runs in its own process (it never imports ``offboard``; the two meet only on the
wire), binds a free UDP port and sends to the client's; its messages go to a log file, its ULog
flight logs into ``log/`` beside it. On Linux it dies with its parent (``PR_SET_PDEATHSIG``), so
a killed ``sls fly`` leaves none behind.
"""

from __future__ import annotations

import contextlib
import ctypes
import signal
import socket
import subprocess
import sys
from pathlib import Path

SIM_START_S = 20.0  # wall clock allowed for the embedded simulator to answer
STOP_GRACE_S = 5.0  # wall clock between SIGTERM and SIGKILL
_PR_SET_PDEATHSIG = 1  # prctl option


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_sim(client_port: int, rate: float, lockstep: bool, airframe: str | None,
              log_path: Path, signing_key: str | None = None,
              ulog: bool = True) -> tuple[subprocess.Popen, int]:
    """Start ``sls sim`` on loopback, sending to the client.

    Parameters
    ----------
    client_port : int
        The client's UDP port on 127.0.0.1.
    rate : float
        Tick rate, Hz.
    lockstep : bool
        Advance one tick per command instead of in real time.
    airframe : str or None
        Airframe TOML file of the vehicle it simulates (None: the default vehicle); ``sls fly``
        gives ``--sim-airframe``, else ``--airframe``.
    log_path : Path
        Where the simulator's stdout and stderr go.
    signing_key : str or None
        A MAVLink 2 signing key file for the simulator to sign with and require (its path goes
        on the simulator's command line, never the key).
    ulog : bool
        Have the simulator write a ULog flight log of each armed period into ``log/`` beside
        ``log_path`` (``sls sim --log-dir``: ``log/YYYY-MM-DD/HH_MM_SS.ulg``, as PX4 does).

    Returns
    -------
    tuple of (Popen, int)
        The process and the UDP port it binds.
    """
    port = _free_udp_port()
    cmd = [sys.executable, "-m", "sim_bridge", "--offboard-port", str(port),
           "--offboard-remote", str(client_port), "--no-gcs", "--rate", repr(rate)]
    if lockstep:
        cmd.append("--lockstep")
    if airframe:
        cmd += ["--airframe", airframe]
    if signing_key:
        cmd += ["--signing-key", signing_key]
    if ulog:
        cmd += ["--log-dir", str(log_path.parent / "log")]
    with log_path.open("w") as err:
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=err, stderr=err,
                                preexec_fn=_die_with_parent if sys.platform == "linux" else None)
    return proc, port


def _die_with_parent() -> None:
    """In the simulator's process, before it starts: have the kernel send it SIGTERM when
    its parent dies (Linux ``PR_SET_PDEATHSIG``)."""
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


def stop_sim(proc: subprocess.Popen) -> None:
    """Stop the simulator: SIGTERM, then SIGKILL after :data:`STOP_GRACE_S`.

    Parameters
    ----------
    proc : Popen
        As :func:`start_sim` gave it.
    """
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(STOP_GRACE_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def sim_exit(proc: subprocess.Popen, log_path: Path) -> str:
    """How the simulator ended.

    Parameters
    ----------
    proc : Popen
        The exited process.
    log_path : Path
        Its log file.

    Returns
    -------
    str
        Its exit status and the last line it wrote, as one line.
    """
    lines = log_path.read_text(errors="replace").strip().splitlines()
    return f"the simulator exited ({proc.returncode})" + (f": {lines[-1]}" if lines else "")
