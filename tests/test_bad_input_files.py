"""Bad input files and options: thrust-stand CSVs for ``sls calibrate`` and airframe TOML files.

Each case is one clear line and a non-zero exit, never a traceback or a numpy warning; reading
and fitting a stand file take time linear in its size.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import mixer.calibrate as calibration
from airframe import OPTIONAL, REQUIRED, AirframeError, airframe_from_dict, load_airframe
from mixer.calibrate import calibrate, top_of_range
from mixer.calibrate_cli import main
from mixer.stand_csv import parse_stand_csv
from offboard.cli.args import ArgumentParser, finite_float, nonempty_str, positive_float

PACKAGED = Path(__file__).parents[1] / "airframe" / "files" / "default.toml"
GOOD = "pwm_us,thrust_N\n1100,0.1\n1200,0.3\n1300,0.6\n1400,1.0\n1500,1.5\n"


def ramp(n: int, knee: float = 2000.0) -> str:
    """An RCbenchmark-style ramp export, a distinct command per row: thrust 6 N·W̃² up to
    ``knee`` µs, then a plateau rising 1 % in 200 µs."""
    w = np.linspace(1100.0, 2000.0, n)
    rise = 1.0 + 0.01 * np.maximum(w - knee, 0.0) / 200.0
    t = 6.0 * ((np.minimum(w, knee) - 1050.0) / 950.0) ** 2 * rise
    head = "Time (s),ESC signal (µs),Torque (N·m),Thrust (N),App message,"
    rows = [f"{i * 0.01:.2f},{a!r},{-0.03 * b!r},{b!r},"
            for i, (a, b) in enumerate(zip(w.tolist(), t.tolist(), strict=True))]
    return "\n".join([head, *rows]) + "\n"


def one_error_line(capsys: pytest.CaptureFixture[str]) -> str:
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith("sls calibrate: error: ")
    return lines[0]


# --- sls calibrate: stand files ---------------------------------------------------------------

def test_huge_field_is_one_line_naming_file_and_line(tmp_path, capsys):
    f = tmp_path / "stand.csv"
    f.write_text(GOOD.replace("1300,0.6", "1300," + "7" * 200_000), encoding="utf-8")
    assert main([str(f), "--out", str(tmp_path / "out")]) == 2
    line = one_error_line(capsys)
    assert "stand.csv: line 4" in line and "field" in line
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("row, column", [("1e300,0.9", "pwm_us"), ("1400,1e300", "thrust_N"),
                                         ("-5,0.9", "pwm_us")])
def test_implausible_values_refused_in_one_line_without_warnings(tmp_path, row, column):
    f = tmp_path / "stand.csv"
    f.write_text(GOOD.replace("1400,1.0", row), encoding="utf-8")
    proc = subprocess.run([sys.executable, "-W", "default", "-m", "mixer", str(f),
                           "--out", str(tmp_path / "out")],
                          capture_output=True, text=True, cwd=tmp_path, timeout=60)
    assert proc.returncode == 2
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert f"stand.csv: line 5, column '{column}'" in lines[0] and "plausible range" in lines[0]


def test_fit_work_is_linear_in_rows(monkeypatch):
    """The points handed to least squares grow as the rows, not as their square, also for a
    ramp (a distinct command per row) with a long plateau at the top."""
    work: list[int] = []
    fit = calibration.least_squares

    def counting(fun, x0, *args, **kwargs):
        work.append(len(fun(np.asarray(x0, float))))
        return fit(fun, x0, *args, **kwargs)

    monkeypatch.setattr(calibration, "least_squares", counting)
    total = []
    for n in (400, 1600):
        work.clear()
        cal = calibrate([parse_stand_csv(ramp(n, knee=1800.0), "ramp.csv")])
        assert [ex.kind for ex in cal.exclusions] == ["plateau"]
        total.append(sum(work))
    assert total[1] / total[0] < 6.0, total


def test_reading_and_range_check_time_is_linear():
    """4× the rows take well under 16× the time (quadratic): the bound 8 holds on a busy
    2-core machine (best of a few tries each)."""
    def best(n: int, tries: int) -> float:
        text = ramp(n)
        times = []
        for _ in range(tries):
            start = time.perf_counter()
            top_of_range(parse_stand_csv(text, "ramp.csv"))
            times.append(time.perf_counter() - start)
        return min(times)

    small, large = best(40_000, 3), best(160_000, 2)
    assert large / small < 8.0, (small, large)


def test_long_exclusions_are_summarized(tmp_path, capsys):
    f = tmp_path / "ramp.csv"
    f.write_text(ramp(2000, knee=1800.0), encoding="utf-8")
    assert main([str(f), "--out", str(tmp_path / "out")]) == 0
    excluded = [ln for ln in capsys.readouterr().out.splitlines() if "excluded" in ln]
    assert len(excluded) == 1 and "commands" in excluded[0] and "more levels" in excluded[0]
    assert len(excluded[0]) < 400


def test_reader_gone_ends_quietly(tmp_path):
    """``sls calibrate FILE | head``: the reader closes the pipe first; no traceback, no error
    line, the exit status of a process ended by SIGPIPE (141)."""
    stand = tmp_path / "ramp.csv"
    stand.write_text(ramp(200), "utf-8")
    proc = subprocess.Popen([sys.executable, "-m", "offboard", "calibrate", str(stand),
                             "--out", str(tmp_path / "out")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    proc.stdout.close()  # before the summary is printed
    stderr = proc.stderr.read()
    assert proc.wait(60) == 141, stderr
    assert stderr == ""


# --- sls calibrate: options -------------------------------------------------------------------

@pytest.mark.parametrize("args, option", [
    (["--mass", "inf"], "--mass"), (["--mass", "nan"], "--mass"), (["--mass", "0"], "--mass"),
    (["--name", ""], "--name"), (["--name", "  "], "--name"), (["--name", "a/b"], "--name"),
    (["--pwm-max", "inf"], "--pwm-max"), (["--pwm-min", "1e300"], "--pwm-min"),
])
def test_bad_option_is_one_line_naming_it(tmp_path, capsys, args, option):
    f = tmp_path / "stand.csv"
    f.write_text(GOOD, encoding="utf-8")
    assert main([str(f), *args, "--out", str(tmp_path / "out")]) == 2
    assert option in one_error_line(capsys)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("kind, text, ok", [
    (finite_float, "-2.5", -2.5), (finite_float, "inf", None), (finite_float, "nan", None),
    (finite_float, "x", None), (positive_float, "3", 3.0), (positive_float, "0", None),
    (positive_float, "-inf", None), (nonempty_str, "a", "a"), (nonempty_str, " ", None),
])
def test_argument_types(capsys, kind, text, ok):
    parser = ArgumentParser(prog="sls test")
    parser.add_argument("--value", type=kind)
    if ok is not None:
        assert parser.parse_args(["--value", text]).value == ok
        return
    with pytest.raises(argparse.ArgumentTypeError):
        kind(text)
    with pytest.raises(SystemExit) as exc:
        parser.parse_args(["--value", text])
    assert exc.value.code == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and "argument --value" in lines[0]


# --- airframe files ---------------------------------------------------------------------------

def test_empty_airframe_file_names_file_and_missing_keys(tmp_path):
    f = tmp_path / "empty.toml"
    f.write_text("", encoding="utf-8")
    with pytest.raises(AirframeError) as exc:
        load_airframe(f)
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith(f"{f}: missing ")
    assert all(key in msg for key in REQUIRED)


def test_partial_airframe_file_refused(tmp_path):
    f = tmp_path / "partial.toml"
    f.write_text("[vehicle]\nmass = 1.2\ninertia = [0.02, 0.02, 0.04]\n", encoding="utf-8")
    with pytest.raises(AirframeError) as exc:
        load_airframe(f)
    msg = str(exc.value)
    assert "load.mass" in msg and "rotors.k_u" in msg and "vehicle.mass," not in msg


def required_only(configuration: str = "x") -> str:
    """The packaged airframe without its optional keys (and comments)."""
    keep = []
    for line in PACKAGED.read_text("utf-8").splitlines():
        key = line.split("=")[0].strip()
        if line.startswith("[px4]"):
            break
        if key in ("linear_drag", "time_constant", "gravity") or line.startswith("[environment]"):
            continue
        if configuration == "+" and key == "arm_angle_deg":
            continue
        keep.append(line.replace('"x"', f'"{configuration}"'))
    return "\n".join(keep) + "\n"


def test_optional_keys_default_and_are_listed(tmp_path):
    f = tmp_path / "required.toml"
    f.write_text(required_only(), encoding="utf-8")
    af = load_airframe(f)
    assert set(af.defaulted) == OPTIONAL
    assert (af.body.g, af.body.drag_q, af.body.drag_p, af.rotors.time_constant) == (
        9.81, 0.0, 0.0, 0.0)
    assert af.body == load_airframe().body


def test_plus_configuration_may_leave_out_the_arm_angle(tmp_path):
    f = tmp_path / "plus.toml"
    f.write_text(required_only("+"), encoding="utf-8")
    af = load_airframe(f)
    assert af.rotors.configuration == "+" and "rotors.arm_angle_deg" in af.defaulted


def test_packaged_airframe_and_dicts_in_code():
    assert load_airframe().defaulted == ()
    af = airframe_from_dict({"px4": {"MC_YAWRATE_P": 0.7}})
    assert af.px4_params == (("MC_YAWRATE_P", 0.7),)
    assert "vehicle.mass" in af.defaulted and "name" in af.defaulted
    with pytest.raises(AirframeError, match="missing vehicle.mass"):
        airframe_from_dict({"px4": {}}, source="x.toml", strict=True)


def test_non_utf8_airframe_names_the_file(tmp_path):
    f = tmp_path / "latin1.toml"
    f.write_bytes('name = "Déjà vu"\n'.encode("latin-1"))
    with pytest.raises(AirframeError) as exc:
        load_airframe(f)
    assert str(exc.value).startswith(f"{f}: not UTF-8")


@pytest.mark.parametrize("content, part", [(b"", "missing vehicle.mass"),
                                           (b"\xff\xfe[vehicle]\n", "not UTF-8")])
def test_bad_airframe_file_is_one_line_from_sls(tmp_path, content, part):
    f = tmp_path / "bad.toml"
    f.write_bytes(content)
    proc = subprocess.run([sys.executable, "-m", "offboard", "derive", "--airframe", str(f)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and str(f) in lines[0] and part in lines[0], proc.stderr
