"""Shared test helpers, and one BLAS thread for every test and the processes it starts."""

from __future__ import annotations

import os
import subprocess

# Before NumPy is first imported: the tests' matrices are small, and on a busy 2-core machine
# OpenBLAS' worker threads, waiting for a core, made a 7x7 expm take milliseconds, not microseconds.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def stop_process(proc: subprocess.Popen, grace: float = 5.0) -> None:
    """Terminate a child process, killing it if it has not exited after ``grace`` seconds."""
    proc.terminate()
    try:
        proc.wait(grace)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
