"""The emulator's ULog flight logs and the client's tlog stamps.

The writer round-trips through pyulog; the emulator writes one file per armed period; a short
``sls fly`` against the embedded simulator leaves a ULog beside its flight log that pyulog and its
tools (``ulog_info``, ``ulog2csv``) read, whose topics are the documented ones and span the armed
period in simulated time; the flight's tlog is stamped in simulated time, so ``mavflighttime``
counts simulated seconds.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pyulog import ULog

from airframe import load_airframe
from offboard.flight.log import read_log
from offboard.flight.tlog import Tlog, read_tlog
from sim_bridge.autopilot import Autopilot
from sim_bridge.cli import main as sim_main
from sim_bridge.flight_ulog import FAST_HZ, FAST_TOPICS, SLOW_TOPICS, FlightUlog
from sim_bridge.ulog import Format, ULogWriter

BIN = Path(sys.executable).parent  # pyulog's and pymavlink's command-line tools
TICK_S = 0.004  # the default control period


def test_writer_round_trips_through_pyulog(tmp_path: Path) -> None:
    fmt = Format("demo", [("uint64_t", "timestamp"), ("double", "d"), ("float", "v", 3),
                          ("int32_t", "i"), ("uint16_t", "h"), ("uint8_t", "u"), ("bool", "b")])
    path = tmp_path / "demo.ulg"
    w = ULogWriter(path, 1000, [fmt], info={"sys_name": "test", "n": 7},
                   params={"P_FLOAT": 0.5, "P_INT": 3})
    topic = w.subscribe("demo")
    other = w.subscribe("demo", multi_id=1)
    for k in range(5):
        topic.write(timestamp=1000 + k, d=k / 3, v=[k, -k, 0.25], i=-k, h=k, u=k, b=k % 2 == 1)
    other.write(timestamp=2000, d=1.0)  # missing fields are 0
    w.parameter("P_INT", 4)
    w.close()
    log = ULog(str(path))
    assert log.start_timestamp == 1000
    assert log.msg_info_dict["sys_name"] == "test" and log.msg_info_dict["n"] == 7
    assert log.initial_parameters == {"P_FLOAT": 0.5, "P_INT": 3}
    assert [(name, value) for _, name, value in log.changed_parameters] == [("P_INT", 4)]
    first = log.get_dataset("demo", 0).data
    np.testing.assert_array_equal(first["timestamp"], 1000 + np.arange(5))
    np.testing.assert_allclose(first["d"], np.arange(5) / 3)
    np.testing.assert_array_equal(first["v[1]"], -np.arange(5))
    np.testing.assert_array_equal(first["b"], [0, 1, 0, 1, 0])
    second = log.get_dataset("demo", 1).data
    assert second["d"][0] == 1.0 and second["i"][0] == 0 and second["v[2]"][0] == 0.0


@pytest.mark.parametrize("fields, why", [
    ([("uint32_t", "timestamp")], "first field"),
    ([("uint64_t", "timestamp"), ("uint8_t", "a"), ("float", "b")], "not aligned"),
    ([("uint64_t", "timestamp"), ("float16", "a")], "unknown ULog type"),
    ([("uint64_t", "timestamp"), ("float", "a"), ("float", "a")], "given twice"),
])
def test_formats_are_checked(fields: list, why: str) -> None:
    with pytest.raises(ValueError, match=why):
        Format("bad", fields)


def test_a_sample_with_a_wrong_field_is_refused(tmp_path: Path) -> None:
    fmt = Format("demo", [("uint64_t", "timestamp"), ("float", "v", 3)])
    w = ULogWriter(tmp_path / "x.ulg", 0, [fmt])
    topic = w.subscribe("demo")
    with pytest.raises(ValueError, match="no field 'w'"):
        topic.write(timestamp=0, w=1.0)
    with pytest.raises(ValueError, match="2 values for 3"):
        topic.write(timestamp=0, v=[1.0, 2.0])
    w.close()


def test_one_file_per_armed_period_in_simulated_time(tmp_path: Path) -> None:
    ap = Autopilot(load_airframe(None), tick=TICK_S)
    flight_log = FlightUlog(ap, tmp_path / "log")
    periods = []
    for _ in range(2):
        for _ in range(10):  # disarmed: nothing is logged
            ap.tick()
            flight_log.update()
        assert ap.arm() == 0
        armed_at = ap.t
        for _ in range(100):
            ap.tick()
            flight_log.update()
        assert ap.disarm() == 0
        ap.tick()
        flight_log.update()
        periods.append((armed_at, ap.t))
    assert len(flight_log.paths) == 2 and len(set(flight_log.paths)) == 2
    for path, (armed_at, disarmed_at) in zip(flight_log.paths, periods):
        assert path.parent.parent == tmp_path / "log"
        assert re.fullmatch(r"\d{4}-\d\d-\d\d", path.parent.name)
        assert re.fullmatch(r"\d\d_\d\d_\d\d(\.\d+)?\.ulg", path.name)
        log = ULog(str(path))
        assert {d.name for d in log.data_list} == set(FAST_TOPICS + SLOW_TOPICS)
        status = log.get_dataset("vehicle_status").data
        assert status["timestamp"][0] == round((armed_at + TICK_S) * 1e6)
        assert status["timestamp"][-1] == round(disarmed_at * 1e6)
        assert list(status["arming_state"][[0, -1]]) == [2, 1]  # armed, then disarmed
        assert status["nav_state"][0] == 4  # Hold
        att = log.get_dataset("vehicle_attitude").data["timestamp"]
        assert np.allclose(np.diff(att[:-1]), 1e6 / FAST_HZ)


@pytest.mark.parametrize("args", [["--log-dir", "{file}"], ["--sitl", "--log-dir", "{dir}"]])
def test_a_bad_log_dir_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture,
                                   args: list[str]) -> None:
    a_file = tmp_path / "file"
    a_file.write_text("")
    argv = [a.format(file=a_file, dir=tmp_path) for a in args]
    assert sim_main([*argv, "--no-gcs"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("sls sim: error: --log-dir"), err


def test_tlog_stamps_follow_the_clock_given(tmp_path: Path) -> None:
    clock = [float("-inf")]
    tlog = Tlog(tmp_path / "x.tlog")
    tlog.follow(lambda: clock[0])
    for t in (None, 1.0, 1.004, 31.0):  # wall clock before the first reading
        if t is not None:
            clock[0] = t
        tlog.frame(b"")  # an empty frame: the file holds the stamps alone
    tlog.close()
    data = (tmp_path / "x.tlog").read_bytes()
    stamps = [int.from_bytes(data[i:i + 8], "big") for i in range(0, len(data), 8)]
    assert stamps[2] - stamps[1] == 4000 and stamps[3] - stamps[1] == 30_000_000
    assert abs(stamps[1] - stamps[0]) < 1_000_000  # anchored to the wall clock


# ---------------------------------------------------------------------------- a flight
@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("fly")
    res = subprocess.run([sys.executable, "-m", "offboard", "fly", "--trajectory", "figure8",
                          "--duration", "3", "--no-plots", "--out", str(out)],
                         capture_output=True, text=True, timeout=240)
    assert res.returncode == 0, res.stderr[-2000:]
    return out


def _armed_period(out: Path) -> tuple[float, float]:
    """When the autopilot said it armed and disarmed, s of simulated time (the flight log)."""
    texts = [(r["t"], r["text"]) for r in read_log(out / "flight.jsonl")
             if r["kind"] == "tel" and r["msg"] == "STATUSTEXT"]
    armed = [t for t, text in texts if text == "Armed"]
    disarmed = [t for t, text in texts if text.startswith("Disarmed")]
    assert len(armed) == len(disarmed) == 1, texts
    return armed[0], disarmed[0]


@pytest.mark.slow
def test_the_flight_ulog_is_read_and_spans_the_armed_period(flight: Path) -> None:
    files = sorted((flight / "log").glob("*/*.ulg"))
    assert len(files) == 1, files
    log = ULog(str(files[0]))
    assert {d.name for d in log.data_list} == set(FAST_TOPICS + SLOW_TOPICS)
    armed, disarmed = _armed_period(flight)
    for d in log.data_list:
        ts = d.data["timestamp"] * 1e-6
        assert abs(ts[0] - armed) < 0.1 and abs(ts[-1] - disarmed) < 0.1, d.name
    modes = set(log.get_dataset("vehicle_status").data["nav_state"])
    assert {17, 4, 14, 18} <= modes  # take-off, hold, offboard, land
    load = log.get_dataset("slung_load").data
    assert np.nanmax(load["distance"]) == pytest.approx(1.0, abs=0.01)  # the cable, taut
    for tool in (["ulog_info"], ["ulog2csv", "-o", str(flight / "csv")]):
        res = subprocess.run([str(BIN / tool[0]), *tool[1:], str(files[0])],
                             capture_output=True, text=True, timeout=60)
        assert res.returncode == 0, res.stderr
    assert len(list((flight / "csv").glob("*.csv"))) == len(FAST_TOPICS + SLOW_TOPICS)


@pytest.mark.slow
def test_the_tlog_is_stamped_in_simulated_time(flight: Path) -> None:
    gps = [(stamp, m.time_usec * 1e-6, m.vel * 0.01) for stamp, m in read_tlog(flight /
           "flight.tlog") if m.get_type() == "GPS_RAW_INT"]
    offsets = [stamp - t for stamp, t, _ in gps]
    assert max(offsets) - min(offsets) <= TICK_S + 1e-3  # one clock, to within a tick
    # mavflighttime (in the air while the ground speed is above a threshold) counts simulated
    # seconds: as the GPS samples' own clock says, to its whole seconds per in-air interval
    threshold, total, since, intervals = 0.3, 0.0, None, 0
    for _, t, speed in gps:
        if speed > threshold and since is None:
            since, intervals = t, intervals + 1
        elif speed < threshold and since is not None:
            total, since = total + t - since, None
    if since is not None:
        total += gps[-1][1] - since
    res = subprocess.run([sys.executable, str(BIN / "mavflighttime.py"), "--groundspeed",
                          str(threshold), str(flight / "flight.tlog")],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    m, s = re.search(r"Total time in air: (\d+):(\d\d)", res.stdout).groups()
    assert total > 2.0 and abs(60 * int(m) + int(s) - total) < max(1, intervals), res.stdout
