"""``sls fly`` end to end: ``sls sim --lockstep`` in its own process, the client over UDP loopback.

The DEA flight is the product's main test: take-off with the load on the ground, smooth transfer
to the start of the figure-8 (thesis 3.19 shape), 20 s of it, land, disarm; once the transient
has decayed the load stays within 1.2 cm of its reference, 0.35 cm RMS (docs/comparison.md:
0.73 cm, 0.19 cm). The cascaded flight (the stock PX4 way) has a loose bound: flown through the
autopilot's position controller the load swings by tens of centimetres (92 cm at most, see
docs/comparison.md). Every process started here is killed.
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from offboard.flight.client import FlightError, MavlinkClient
from offboard.flight.link import UdpLink, mavlink, parse_url
from offboard.flight.log import FlightLog, read_log
from offboard.flight.outputs import ActuatorOutput, PositionTargetOutput
from offboard.flight.summary import format_summary, summarize
from offboard.flight.tlog import Tlog, read_tlog

ON_GROUND = 1  # MAV_LANDED_STATE_ON_GROUND
CASCADED_MAX_ERROR_M = 1.5  # documented bound for the stock cascaded flight (measured 0.92 m)
DEA_MAX_ERROR_M, DEA_RMS_ERROR_M = 0.012, 0.0035  # documented 0.73 cm and 0.19 cm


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


@pytest.mark.slow
def test_dea_figure8_flight(tmp_path: Path) -> None:
    res = _fly(tmp_path, "--controller", "dea", "--trajectory", "figure8", "--duration", "20")
    assert res.returncode == 0, res.stderr[-2000:]
    assert "Traceback" not in res.stderr
    records = read_log(tmp_path / "flight.jsonl")
    s = _check_landed_and_complete(records)
    assert s["max_error_m"] <= DEA_MAX_ERROR_M and s["rms_error_m"] <= DEA_RMS_ERROR_M, s
    assert s["offboard_s"] >= 20.0
    steps = [r for r in records if r["kind"] == "step" and r["phase"] == "offboard"]
    # the figure-8 was flown: the reference spans the thesis curve (4 m tall, 3 m long)
    refs = [r["ref"] for r in steps]
    assert max(r[2] for r in refs) - min(r[2] for r in refs) > 3.5
    assert max(r[0] for r in refs) - min(r[0] for r in refs) > 2.5
    # motor commands: finite and within [0, 1] on every step
    assert all(all(0.0 <= w <= 1.0 for w in r["W"]) for r in steps)
    # the tlog holds every frame: each step's command and the samples it answered
    frames = read_tlog(tmp_path / "flight.tlog")
    sent = [m for _, m in frames if m.get_type() == "SET_ACTUATOR_CONTROL_TARGET"]
    assert len(sent) >= len(steps)
    assert all(all(0.0 <= w <= 1.0 for w in m.controls[:4]) for m in sent)
    load = [m for _, m in frames if m.get_type() == "ODOMETRY" and m.get_srcComponent() == 197]
    assert len(load) >= len(steps)
    stamps = [t for t, _ in frames]
    assert stamps == sorted(stamps)
    for name in ("path3d", "errors", "motors", "modes"):
        assert (tmp_path / f"{name}.png").stat().st_size > 10_000
    assert "load error RMS" in res.stdout


@pytest.mark.slow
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


def test_simulator_refusing_the_airframe_is_one_line_at_once(tmp_path: Path) -> None:
    """The embedded simulator exits on a [px4] parameter it does not have: sls fly says why
    in one line, without waiting out the connect timeout."""
    airframe = tmp_path / "af.toml"
    packaged = Path(__file__).parents[1] / "airframe" / "files" / "default.toml"
    text = packaged.read_text("utf-8").replace("[px4]\n", "[px4]\nNO_SUCH_PARAM = 1.0\n")
    airframe.write_text(text, "utf-8")
    start = time.monotonic()
    res = _fly(tmp_path, "--airframe", str(airframe), "--no-plots", timeout=60)
    assert time.monotonic() - start < 15.0  # the connect timeout: not waited out
    assert res.returncode == 1
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "px4.NO_SUCH_PARAM" in lines[0], res.stderr


@pytest.mark.slow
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
    assert any(m.get_type() == "ODOMETRY" for _, m in read_tlog(tmp_path / "flight.tlog"))


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return not Path(f"/proc/{pid}/stat").exists() or Path(
        f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"


@pytest.mark.slow
@pytest.mark.parametrize("how", ["SIGTERM", "SIGKILL"])
def test_stopped_mid_flight_leaves_no_simulator(tmp_path: Path, how: str) -> None:
    """SIGTERM to sls fly in OFFBOARD: it hands over to LAND, stops its simulator, writes the
    summary and exits 143. SIGKILL: the simulator still goes (it dies with its parent)."""
    log = tmp_path / "flight.jsonl"
    cmd = [sys.executable, "-m", "offboard", "fly", "--out", str(tmp_path), "--controller",
           "cascaded", "--duration", "60", "--no-plots"]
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
        assert sim_pid is not None and proc.poll() is None, "never reached OFFBOARD"
        proc.send_signal(getattr(signal, how))
        _, err = proc.communicate(timeout=60)
        deadline = time.monotonic() + 10
        while _pid_alive(sim_pid) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not _pid_alive(sim_pid), "the simulator outlived sls fly"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if sim_pid is not None and _pid_alive(sim_pid):
            os.kill(sim_pid, signal.SIGKILL)
    if how == "SIGKILL":
        return
    assert proc.returncode == 128 + signal.SIGTERM
    assert "stopped by SIGTERM" in err and "Traceback" not in err, err
    records = read_log(log)
    assert any(r["kind"] == "event" and r["text"] == "abort: SIGTERM" for r in records)
    assert any(r["kind"] == "event" and r["text"] == "phase done" for r in records)
    assert records[-1]["kind"] == "summary" and records[-1]["status"] == 143


def test_summary_of_a_flight_shorter_than_the_transient_says_so() -> None:
    steps = [{"kind": "step", "phase": "offboard", "tau": 0.004 * k, "err": 1e-4 * k,
              "u": [17.0, 0, 0, 0], "x": [0.0] * 16, "cable_angle": 0.0, "sat": False,
              "degraded": False, "singular": False} for k in range(250)]
    text = format_summary(summarize(steps, metrics_from=3.0))
    assert "none after the transient (OFFBOARD ended first)" in text
    assert "max 2.49 cm" in text and "RMS" not in text
    text = format_summary(summarize(steps, metrics_from=0.5))
    assert "RMS" in text and "none after" not in text


def test_reference_serves_the_control_grid_from_blocks() -> None:
    """The guidance's reference gives the trajectory's value at every step of a lockstep
    flight (times as the client works them out: whole microseconds of the autopilot clock
    minus the OFFBOARD entry time), evaluating one block per ``block`` steps, and at any
    other time its own value."""
    from offboard.control import trajectory as tr
    from offboard.flight.guidance import Reference, make_plan

    traj = make_plan("figure8", None, 20.0, np.array([0.1, 0.2, -0.5]), 0.3).traj
    calls = []

    class Counted:
        duration = traj.duration

        def __call__(self, t: float) -> np.ndarray:
            return traj(t)

        def sample(self, ts: np.ndarray) -> np.ndarray:
            calls.append(ts.size)
            return tr.sample(traj, ts)

    ref = Reference(Counted(), step=0.004, block=50)
    t_off = 12_345_678 * 1e-6
    for k in range(500):
        tau = (12_345_678 + 4000 * k) * 1e-6 - t_off
        np.testing.assert_allclose(ref(tau), traj(tau), rtol=1e-9, atol=1e-9)
    assert calls == [50] * 10
    np.testing.assert_allclose(ref(1.0021), traj(1.0021), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(ref(0.7), traj(0.7), rtol=1e-9, atol=1e-9)  # back in time
    assert Reference(traj)(0.5) is not None and np.array_equal(Reference(traj)(0.5), traj(0.5))


def test_connect_urls() -> None:
    assert parse_url("udpin://0.0.0.0:14540") == ("in", "0.0.0.0", 14540)
    assert parse_url("udp://:14540") == ("in", "0.0.0.0", 14540)
    assert parse_url("udpout:127.0.0.1:14580") == ("out", "127.0.0.1", 14580)
    for bad in ("tcp://h:1", "udpin://h", "udpin://h:0", "udpin://h:99999", "serial"):
        with pytest.raises(ValueError):
            parse_url(bad)


def test_output_stages_never_send_bad_commands(tmp_path: Path) -> None:
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(1.0)
    link = UdpLink(("127.0.0.1", 0), ("127.0.0.1", rx.getsockname()[1]))
    try:
        with FlightLog(tmp_path / "log.jsonl") as log:
            client = MavlinkClient(link, log, cable_length=1.0)
            motors, position = ActuatorOutput(client), PositionTargetOutput(client)
            for bad in ([0.5, math.nan, 0.5, 0.5], [0.5, 0.5, 1.2, 0.5], [-0.1, 0.0, 0.0, 0.0],
                        [0.5, math.inf, -math.inf, 0.5]):
                for form in (np.array(bad), bad):  # the mixer's lists and arrays alike
                    with pytest.raises(FlightError):
                        motors.send(form)
            with pytest.raises(FlightError):
                motors.send(["0.5", 0.5, 0.5, 0.5])
            with pytest.raises(FlightError):
                position.send(np.full(10, math.inf))
            motors.send(np.array([0.1, 0.2, 0.3, 1.0 + 1e-9]))
        parser = mavlink.MAVLink(None)
        msg = parser.parse_char(rx.recv(1024))
        assert msg.get_type() == "SET_ACTUATOR_CONTROL_TARGET" and msg.group_mlx == 0
        assert list(msg.controls[:4]) == pytest.approx([0.1, 0.2, 0.3, 1.0])
        sent = [m for _, m in read_tlog(tmp_path / "log.tlog")]
        assert len(sent) == 1 and list(sent[0].controls[:4]) == pytest.approx([0.1, 0.2, 0.3, 1])
    finally:
        link.close()
        rx.close()


def test_log_is_strict_json_and_survives_a_torn_line(tmp_path: Path) -> None:
    path = tmp_path / "log.jsonl"
    with FlightLog(path) as log:
        log.write("step", 0.1, x=np.array([1.0, math.nan]), err=math.inf, ok=True)
        log.write("event", 0.2, text="phase done")
    with path.open("a") as f:
        f.write('{"kind": "step", "t": 0.3, "x": [1.0')  # the writer was killed mid-line
    recs = read_log(path)
    assert [r["kind"] for r in recs] == ["step", "event"]
    assert recs[0]["x"] == [1.0, None] and recs[0]["err"] is None
    assert "NaN" not in path.read_text() and "Infinity" not in path.read_text()
    path.write_text('{"kind": "step"}\nnot json\n{"kind": "event"}\n')
    with pytest.raises(ValueError, match="line 2"):
        read_log(path)


def test_log_numbers_read_back_exactly(tmp_path: Path) -> None:
    """Every finite number reads back as the same float, from lists, tuples, NumPy arrays and
    scalars alike; non-finite ones as null; a field of another type is refused."""
    rng = np.random.default_rng(5)
    fields = [dict(phase="off%board", tau=float(k), x=rng.normal(size=16) * 10.0 ** (k % 9 - 4),
                   n=k, ok=bool(k % 2), status='say "inf"', u=None,
                   ref=tuple(float(v) for v in rng.normal(size=4)),
                   W=[float(np.float32(v)) for v in rng.uniform(size=4)],
                   err=np.float64(rng.normal()), sat=np.bool_(k % 3 == 0)) for k in range(8)]
    fields[4]["x"][2] = math.nan
    fields[5]["ref"] = (1.0, math.inf, 2.0, -math.inf)
    with FlightLog(tmp_path / "log.jsonl") as log:
        for k, f in enumerate(fields):
            log.write("step", 0.004 * k, **f)
        with pytest.raises(TypeError):
            log.write("step", 1.0, x=object())
    got = read_log(tmp_path / "log.jsonl")
    assert len(got) == len(fields)
    for rec, f in zip(got, fields):
        assert rec["x"] == [None if math.isnan(v) else v for v in f["x"].tolist()]
        assert rec["ref"] == [v if math.isfinite(v) else None for v in f["ref"]]
        assert rec["W"] == f["W"] and rec["err"] == float(f["err"]) and rec["sat"] is bool(f["sat"])
        assert (rec["phase"], rec["n"], rec["ok"], rec["status"], rec["u"]) == (
            f["phase"], f["n"], f["ok"], f["status"], None)
    assert "NaN" not in (tmp_path / "log.jsonl").read_text()


def test_tlog_is_read_back_and_survives_a_torn_frame(tmp_path: Path) -> None:
    tlog = Tlog(tmp_path / "a.tlog")
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    before = time.time()
    for _ in range(3):
        tlog.frame(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3).pack(mav))
    tlog.close()
    tlog.frame(b"ignored after close")
    frames = read_tlog(tmp_path / "a.tlog")
    assert [m.get_type() for _, m in frames] == ["HEARTBEAT"] * 3
    assert all(before - 1 <= t <= time.time() + 1 for t, _ in frames)
    (tmp_path / "b.tlog").write_bytes((tmp_path / "a.tlog").read_bytes()[:-5])
    assert len(read_tlog(tmp_path / "b.tlog")) == 2
