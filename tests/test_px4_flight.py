"""``sls fly --px4``: flights through a real PX4 SITL with ``sls sim --sitl`` as its physics.

Runs when a PX4 SITL folder (``run.sh`` and ``bin/px4``, see its README) is at
``../shared/px4-sitl`` from the repository root or at ``$SLS_PX4_SITL``; skipped otherwise.
Each test runs ``sls fly --px4 DIR`` on its own PX4 instance (85, 86, 87): a short ``dea``
flight through the rate stage, and the loss of the simulator and of PX4 in OFFBOARD, which
must be reported in one line and end with both process groups gone.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from offboard.flight.log import read_log
from offboard.flight.tlog import read_tlog

ROOT = Path(__file__).resolve().parents[1]
PX4_DIR = Path(os.environ.get("SLS_PX4_SITL") or ROOT.parent / "shared" / "px4-sitl")
INSTANCE = 85

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not (PX4_DIR / "run.sh").is_file() or not (PX4_DIR / "bin/px4").is_file(),
                       reason=f"no PX4 SITL build at {PX4_DIR} (set SLS_PX4_SITL)"),
]


def _cmd(out: Path, instance: int, *args: str) -> list[str]:
    return [sys.executable, "-m", "offboard", "fly", "--px4", str(PX4_DIR), "--px4-instance",
            str(instance), "--out", str(out), "--no-plots", *args]


def _gone(pid: int) -> bool:
    try:
        os.killpg(pid, 0)
    except ProcessLookupError:
        return True
    return False


def _header(out: Path) -> dict:
    return next(r for r in read_log(out / "flight.jsonl") if r["kind"] == "header")


def _phases(out: Path) -> list[str]:
    return [r["text"].split()[1] for r in read_log(out / "flight.jsonl")
            if r["kind"] == "event" and r["text"].startswith("phase ")]


def test_dea_flight_through_px4_rate_stage(tmp_path: Path) -> None:
    """Take-off, OFFBOARD on SET_ATTITUDE_TARGET (body rates and thrust), 6 s of hold, land,
    disarm; PX4 called nothing invalid, and its ULog is kept."""
    res = subprocess.run(_cmd(tmp_path, INSTANCE, "--controller", "dea", "--trajectory", "hold",
                              "--duration", "6"), capture_output=True, text=True, timeout=150)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "Traceback" not in res.stderr
    assert _phases(tmp_path) == ["arm", "takeoff", "prestream", "offboard", "land", "disarm",
                                 "done"]
    summary = json.loads((tmp_path / "summary.json").read_text())
    print(f"\n{res.stdout.strip().splitlines()[-3]}")
    assert summary["complete"] and summary["finite"] and summary["offboard_s"] > 5.9
    assert summary["max_error_m"] < 0.05, summary  # hold: the load within 5 cm of its start
    sent = {m.get_type() for _, m in read_tlog(tmp_path / "flight.tlog")
            if m.get_srcSystem() == INSTANCE + 1 and m.get_srcComponent() == 191}
    assert "SET_ATTITUDE_TARGET" in sent and "SET_ACTUATOR_CONTROL_TARGET" not in sent
    px4_log = (tmp_path / "px4.log").read_text(errors="replace")
    assert "invalid" not in px4_log, [ln for ln in px4_log.splitlines() if "invalid" in ln]
    assert list(tmp_path.glob("px4-*.ulg")), "PX4's ULog was not kept"
    header = _header(tmp_path)
    assert _gone(header["px4_pid"]) and _gone(header["sim_pid"])


@pytest.mark.parametrize("lost", ["simulator", "PX4"])
def test_loss_in_offboard_is_reported_and_ends_cleanly(tmp_path: Path, lost: str) -> None:
    """Kill the simulator or PX4 in OFFBOARD: ``sls fly`` says so in a line, exits 1 and leaves
    neither process group behind."""
    n = INSTANCE + (1 if lost == "simulator" else 2)
    proc = subprocess.Popen(_cmd(tmp_path, n, "--controller", "dea", "--trajectory", "hold",
                                 "--duration", "60"), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        t0 = time.monotonic()
        while "offboard" not in (_phases(tmp_path) if (tmp_path / "flight.jsonl").exists()
                                 else []):
            assert proc.poll() is None, proc.communicate()[1][-2000:]
            assert time.monotonic() - t0 < 90, "no OFFBOARD within 90 s"
            time.sleep(0.2)
        header = _header(tmp_path)
        victim = header["sim_pid"] if lost == "simulator" else header["px4_pid"]
        time.sleep(1.0)
        os.killpg(victim, signal.SIGKILL)
        t_kill = time.monotonic()
        out, err = proc.communicate(timeout=60)
        took = time.monotonic() - t_kill
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    print(f"\n{lost} killed: sls fly exited {proc.returncode} {took:.1f} s later; it said: "
          + " | ".join(ln for ln in err.splitlines() if ln.startswith("sls fly")))
    assert proc.returncode == 1, err[-2000:]
    assert "Traceback" not in err
    assert any(ln.startswith("sls fly: aborted: ") for ln in err.splitlines()), err[-2000:]
    assert _gone(header["px4_pid"]) and _gone(header["sim_pid"])
    assert took < 45
