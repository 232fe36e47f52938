"""``sls fly`` end to end: ``sls sim --lockstep`` in its own process, the client over UDP loopback.

The DEA flight is the product's main test: take-off with the load on the ground, smooth transfer
to the start of the figure-8 (thesis 3.19 shape), 20 s of it, land, disarm; the load stays
within 5 cm of its reference once the transient has decayed. The cascaded flight (the stock
PX4 way) has a loose bound: flown through the autopilot's position controller the load swings
by tens of centimetres (see docs/comparison.md). Every process started here is killed.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from offboard.flight_log import read_log

ON_GROUND = 1  # MAV_LANDED_STATE_ON_GROUND
CASCADED_MAX_ERROR_M = 1.5  # documented bound for the stock cascaded flight


def _fly(out: Path, *args: str, timeout: float = 240.0) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "offboard", "fly", "--out", str(out), *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


def _check_landed_and_complete(records: list[dict]) -> dict:
    kinds = {r["kind"] for r in records}
    assert {"header", "tel", "cmd", "step", "event", "summary"} <= kinds
    events = [r["text"] for r in records if r["kind"] == "event"]
    phases = [e.split()[1] for e in events if e.startswith("phase ")]
    assert phases == ["arm", "takeoff", "prestream", "offboard", "land", "disarm", "done"]
    hb = [r for r in records if r["kind"] == "tel" and r["msg"] == "HEARTBEAT"]
    assert hb[-1]["armed"] is False
    ext = [r for r in records if r["kind"] == "tel" and r["msg"] == "EXTENDED_SYS_STATE"]
    assert ext[-1]["landed_state"] == ON_GROUND
    summary = records[-1]
    assert summary["kind"] == "summary" and summary["complete"] and summary["status"] == 0
    assert summary["finite"]
    return summary


def test_dea_figure8_flight(tmp_path: Path) -> None:
    res = _fly(tmp_path, "--controller", "dea", "--trajectory", "figure8", "--duration", "20")
    assert res.returncode == 0, res.stderr[-2000:]
    assert "Traceback" not in res.stderr
    records = read_log(tmp_path / "flight.jsonl")
    s = _check_landed_and_complete(records)
    assert s["max_error_m"] <= 0.05, s
    assert s["offboard_s"] >= 20.0
    steps = [r for r in records if r["kind"] == "step" and r["phase"] == "offboard"]
    # the figure-8 was flown: the reference spans the thesis curve (4 m tall, 3 m long)
    refs = [r["ref"] for r in steps]
    assert max(r[2] for r in refs) - min(r[2] for r in refs) > 3.5
    assert max(r[0] for r in refs) - min(r[0] for r in refs) > 2.5
    # motor commands: finite and within [0, 1] on every step
    assert all(all(0.0 <= w <= 1.0 for w in r["W"]) for r in steps)
    cmds = [r for r in records if r["kind"] == "cmd" and r["msg"] == "SET_ACTUATOR_CONTROL_TARGET"]
    assert all(all(0.0 <= w <= 1.0 for w in c["W"]) for c in cmds)
    for name in ("path3d", "errors", "motors", "modes"):
        assert (tmp_path / f"{name}.png").stat().st_size > 10_000
    assert "load error RMS" in res.stdout


def test_cascaded_flight(tmp_path: Path) -> None:
    res = _fly(tmp_path, "--controller", "cascaded", "--duration", "10", "--no-plots")
    assert res.returncode == 0, res.stderr[-2000:]
    s = _check_landed_and_complete(read_log(tmp_path / "flight.jsonl"))
    assert s["max_error_m"] <= CASCADED_MAX_ERROR_M, s
    assert s["min_thrust_n"] is None  # the autopilot chose the thrust (NaN, logged as null)


@pytest.mark.parametrize("args", [
    ["--rate", "fast"], ["--duration", "-3"], ["--trajectory", "setpoint", "1", "2"],
    ["--trajectory", "circle"], ["--controller", "pid"], ["--connect", "tcp:host"],
    ["--airframe", "no-such-file.toml"],
])
def test_bad_argument_is_one_line(tmp_path: Path, args: list[str]) -> None:
    res = _fly(tmp_path, *args, timeout=60)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "error" in lines[0], res.stderr
    assert not (tmp_path / "flight.jsonl").exists() or read_log(tmp_path / "flight.jsonl")


def test_autopilot_killed_mid_flight(tmp_path: Path) -> None:
    """The simulator dies in OFFBOARD: the client aborts, exits 1, and the log parses."""
    log = tmp_path / "flight.jsonl"
    cmd = [sys.executable, "-m", "offboard", "fly", "--out", str(tmp_path), "--controller",
           "cascaded", "--duration", "30", "--no-plots"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    sim_pid = None
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            recs = read_log(log) if log.exists() else []
            if recs and sim_pid is None:
                sim_pid = recs[0]["sim_pid"]
            if any(r["kind"] == "step" and r["phase"] == "offboard" for r in recs):
                break
            time.sleep(0.2)
        if proc.poll() is not None:
            pytest.fail(f"sls fly ended before OFFBOARD: {proc.communicate()[1][-2000:]}")
        assert sim_pid is not None, "never reached OFFBOARD"
        os.kill(sim_pid, signal.SIGKILL)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:  # failed before the client could stop its simulator
            if sim_pid is not None:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(sim_pid, signal.SIGKILL)
            proc.kill()
            proc.wait()
    assert proc.returncode == 1
    assert "aborted" in err and "Traceback" not in err
    records = read_log(log)
    texts = [r["text"] for r in records if r["kind"] == "event"]
    assert any(t.startswith("abort:") for t in texts)
    assert records[-1]["kind"] == "summary" and records[-1]["status"] == 1
    assert not records[-1]["complete"]
    assert sum(r["kind"] == "step" for r in records) > 0
