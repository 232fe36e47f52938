"""Calibration tool on the shared real thrust-stand files and on bad input."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from airframe import airframe_from_dict
from mixer.calibrate import calibrate, hover
from mixer.calibrate_cli import main
from mixer.stand_csv import CalibrationError, parse_stand_csv, read_stand_csv

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

DATA = Path(__file__).parent / "data" / "thrust-stand"
F1520 = DATA / "rcbenchmark1520_thrust_only.csv"
F1520B = DATA / "rcbenchmark1520_thrust_only_2.csv"
F1580 = DATA / "rcbenchmark1580_thrust_torque.csv"
F1580B = DATA / "rcbenchmark1580_thrust_torque_2.csv"
ALL = [F1520, F1520B, F1580, F1580B]


@pytest.fixture(scope="module")
def cals():
    return {f.name: calibrate([read_stand_csv(f)]) for f in ALL}


def test_reads_rcbenchmark_exports():
    d = read_stand_csv(F1520)
    assert len(d.pwm_us) == 11 and d.torque_nm is None
    assert d.pwm_us[0] == 1050.0
    assert d.thrust_n[0] == pytest.approx(15.171654199725802 * 9.80665e-3)
    t = read_stand_csv(F1580)
    assert len(t.pwm_us) == 21 and t.torque_nm is not None
    assert t.torque_nm[-1] == pytest.approx(-0.0061817, abs=1e-7)


@pytest.mark.parametrize("path, fall_off, plateau, top", [
    (F1520, (1905.0, 2000.0), (), 1810.0),
    (F1520B, (1905.0, 2000.0), (), 1810.0),
    (F1580, (1920.0, 1960.0, 2000.0), (1840.0, 1880.0), 1800.0),
    (F1580B, (), (), 1800.0),
])
def test_top_of_range_excluded(cals, path, fall_off, plateau, top):
    cal = cals[path.name]
    got = {ex.kind: ex.pwm_us for ex in cal.exclusions}
    assert got.get("fall-off", ()) == fall_off
    assert got.get("plateau", ()) == plateau
    assert cal.data.pwm_us.max() == top == cal.pwm_max


@pytest.mark.parametrize("path", ALL, ids=lambda p: p.stem)
def test_fits_reproduce_measured_thrust(cals, path):
    cal = cals[path.name]
    w, T = cal.data.pwm_us, cal.data.thrust_n
    assert np.all(np.abs(cal.thrust(w) - T) <= cal.quality.max_residual + 1e-12)
    assert np.all(np.abs(cal.px4_thrust(w) - T) <= cal.px4_quality.max_residual + 1e-12)
    assert cal.quality.r2 > 0.99 and cal.px4_quality.r2 > 0.99
    assert cal.quality.max_residual < 0.04 * T.max()
    assert 0.0 <= cal.thr_mdl_fac <= 1.0
    # K_u is the thrust at W_max: the fit passes close to the top measured point.
    assert cal.k_u == pytest.approx(T[w == w.max()].mean(), rel=0.04)


# docs/mixer.md, "Results on all four shared files": W_min, W_max (µs), K_u (N), R², max
# residual (N), PX4 PWM_MIN (µs) / THR_MDL_FAC, KM (m)
DOCUMENTED = {
    F1520: (883.6, 1810, 4.016, 0.99877, 0.070, 884, 1.00, None),
    F1520B: (795.0, 1810, 4.189, 0.99930, 0.077, 952, 0.64, None),
    F1580: (1099.1, 1800, 0.730, 0.99815, 0.021, 1172, 0.77, 0.00756),
    F1580B: (788.3, 1800, 0.478, 0.99476, 0.017, 1084, 0.23, 0.00795),
}


@pytest.mark.parametrize("path", ALL, ids=lambda p: p.stem)
def test_documented_results(cals, path):
    """The table of docs/mixer.md, to its printed digits."""
    cal = cals[path.name]
    w_min, w_max, k_u, r2, residual, px4_min, fac, km = DOCUMENTED[path]
    assert cal.pwm_min == pytest.approx(w_min, abs=0.05) and cal.pwm_max == w_max
    assert cal.k_u == pytest.approx(k_u, abs=5e-4)
    assert cal.quality.r2 == pytest.approx(r2, abs=5e-6)
    assert cal.quality.max_residual == pytest.approx(residual, abs=5e-4)
    assert round(cal.px4_pwm_min) == px4_min and cal.thr_mdl_fac == pytest.approx(fac, abs=5e-3)
    assert (cal.km is None) if km is None else cal.km == pytest.approx(km, abs=5e-6)


def test_torque_fit_uses_magnitude(cals):
    a, b = cals[F1580.name], cals[F1580B.name]
    assert a.torque_sign == -1 and b.torque_sign == 1
    for cal in (a, b):
        assert 0.005 < cal.km < 0.011
        assert cal.k_tau == pytest.approx(cal.km * cal.k_u)
        assert cal.torque_quality.r2 > 0.98
    assert cals[F1520.name].km is None


def run_cli(tmp_path, *args):
    out = tmp_path / "out"
    rc = main([*map(str, args), "--out", str(out)])
    return rc, out


@pytest.mark.parametrize("files", [[F1520], [F1580], [F1580B], [F1520, F1520B]],
                         ids=["1520", "1580", "1580b", "1520-pooled"])
def test_rerun_on_own_plain_csv_gives_same_constants(tmp_path, files, capsys):
    rc, out = run_cli(tmp_path, *files)
    assert rc == 0
    first = calibrate([read_stand_csv(f) for f in files])
    again = calibrate([read_stand_csv(out / "rotor-data.csv")])
    assert again.exclusions == ()
    for name in ("pwm_min", "pwm_max", "k_u", "px4_pwm_min", "px4_ct", "thr_mdl_fac", "km"):
        x, y = getattr(first, name), getattr(again, name)
        assert (x is None and y is None) or y == pytest.approx(x, rel=1e-9, abs=1e-9), name
    assert "R²" in capsys.readouterr().out


def test_outputs(tmp_path, capsys):
    rc, out = run_cli(tmp_path, F1580, "--mass", "0.25")
    assert rc == 0
    text = capsys.readouterr().out
    assert "plateau" in text and "R²" in text and "MPC_THR_HOVER" in text
    cal = calibrate([read_stand_csv(F1580)])
    af = airframe_from_dict(tomllib.loads((out / "rotor.toml").read_text("utf-8")))
    assert af.rotors.k_u == cal.k_u and af.rotors.k_tau == cal.k_tau
    assert (af.rotors.pwm_min, af.rotors.pwm_max) == (cal.pwm_min, cal.pwm_max)
    params = {}
    for line in (out / "rotor.params").read_text().splitlines():
        if line.startswith("#"):
            continue
        vid, cid, name, value, typ = line.split("\t")
        assert (vid, cid) == ("1", "1") and typ in ("6", "9")
        params[name] = float(value)
    for i in range(4):
        assert params[f"CA_ROTOR{i}_CT"] == pytest.approx(cal.px4_ct, rel=1e-8)
        assert params[f"CA_ROTOR{i}_KM"] == pytest.approx((1, 1, -1, -1)[i] * cal.km, rel=1e-8)
        assert params[f"PWM_MAIN_MIN{i + 1}"] == round(cal.px4_pwm_min)
        assert params[f"PWM_MAIN_MAX{i + 1}"] == 1800
    assert params["THR_MDL_FAC"] == pytest.approx(cal.thr_mdl_fac, rel=1e-8)
    png = (out / "rotor-fit.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


def test_hover_command(cals):
    cal = cals[F1520.name]
    hv = hover(cal, 1.2)
    assert hv.feasible
    assert cal.k_u * hv.w_tilde ** 2 == pytest.approx(1.2 * 9.81 / 4)
    assert cal.thrust(np.array([hv.pwm_us]))[0] == pytest.approx(hv.thrust)
    assert cal.px4_thrust(np.array([hv.px4_pwm_us]))[0] == pytest.approx(hv.thrust)
    assert not hover(cal, 2.0).feasible


def synthetic(unit="gf", scale=1.0 / 9.80665e-3, torque=True):
    w = np.arange(1100.0, 2001.0, 50.0)
    thrust = 6.0 * ((w - 1050.0) / 950.0) ** 2
    head = "\ufeffTime (s),ESC signal (µs),Torque (N·m),Thrust (" + unit + "),App message,"
    rows = [f"{i},{wi:g},{-0.03 * t if torque else ''},{float(t * scale)!r},," for i, (wi, t)
            in enumerate(zip(w, thrust, strict=True))]
    return "\n".join([head, *rows]) + "\n"


@pytest.mark.parametrize("unit, scale", [("gf", 1 / 9.80665e-3), ("kgf", 1 / 9.80665),
                                         ("N", 1.0)])
def test_exact_model_recovered_in_any_unit(unit, scale):
    cal = calibrate([parse_stand_csv(synthetic(unit, scale), "synthetic.csv")],
                    pwm_max=2000.0)
    assert cal.pwm_min == pytest.approx(1050.0, abs=1e-6)
    assert cal.k_u == pytest.approx(6.0, rel=1e-9)
    assert cal.km == pytest.approx(0.03, rel=1e-9) and cal.torque_sign == -1
    assert cal.thr_mdl_fac == pytest.approx(1.0, abs=1e-6)


def test_px4_factor_recovered():
    w = np.arange(1100.0, 1901.0, 40.0)
    x = (w - 1100.0) / 800.0
    t = 5.0 * (0.4 * x * x + 0.6 * x)
    rows = (f"{float(a)!r},{float(b)!r}" for a, b in zip(w, t, strict=True))
    text = "pwm_us,thrust_N\n" + "\n".join(rows)
    cal = calibrate([parse_stand_csv(text, "plain.csv")])
    assert cal.thr_mdl_fac == pytest.approx(0.4, abs=1e-6)
    assert cal.px4_pwm_min == pytest.approx(1100.0, abs=1e-3)
    assert cal.px4_ct == pytest.approx(5.0, rel=1e-6)


BAD = {
    "empty": ("", "empty file"),
    "no-thrust": ("ESC signal (µs),Voltage (V)\n1100,11\n1200,11\n1300,11\n1400,11\n",
                  "no thrust column"),
    "no-esc": ("Thrust (gf)\n1\n2\n3\n4\n", "no pwm column"),
    "unit": ("ESC signal (µs),Thrust (kg)\n1100,1\n1200,2\n1300,3\n1400,4\n",
             "unknown unit 'kg'"),
    "torque-unit": ("ESC signal (µs),Thrust (N),Torque (ozf·in)\n1100,1,1\n1200,2,1\n"
                    "1300,3,1\n1400,4,1\n", "unknown unit 'ozf·in'"),
    "esc-unit": ("ESC signal (ms),Thrust (N)\n1.1,1\n1.2,2\n1.3,3\n1.4,4\n", "unknown unit 'ms'"),
    "text-cell": ("pwm_us,thrust_N\n1100,0.1\n1200,abc\n1300,0.5\n1400,0.9\n",
                  "line 3, column 'thrust_N': not a number: 'abc'"),
    "nan-cell": ("pwm_us,thrust_N\n1100,0.1\n1200,nan\n1300,0.5\n1400,0.9\n",
                 "not a finite number"),
    "few": ("pwm_us,thrust_N\n1100,0.1\n1200,0.3\n1300,\n1400,0.9\n", "only 3 usable rows"),
    "flat": ("pwm_us,thrust_N\n1100,0.5\n1200,0.4\n1300,0.3\n1400,0.2\n1500,0.1\n",
             "only 1 point(s) up to the top of the usable range"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_one_line_error(tmp_path, capsys, case):
    text, expected = BAD[case]
    f = tmp_path / f"{case}.csv"
    f.write_text(text, encoding="utf-8")
    assert main([str(f), "--out", str(tmp_path / "out")]) == 2
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("sls calibrate: error: ")
    assert expected in lines[0]
    assert not (tmp_path / "out").exists()


def test_missing_file_via_subprocess(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "mixer", str(tmp_path / "nope.csv")],
                          capture_output=True, text=True, cwd=tmp_path, timeout=60)
    assert proc.returncode == 2
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and "no such file" in lines[0] and "Traceback" not in proc.stderr


def test_binary_file(tmp_path, capsys):
    binary = tmp_path / "stand.csv"
    binary.write_bytes(b"\xff\xfe\x00\x81garbage")
    assert main([str(binary), "--out", str(tmp_path / "out")]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and "not UTF-8 text" in lines[0]


def test_bad_options(tmp_path, capsys):
    assert main([str(F1520), "--mass", "-1", "--out", str(tmp_path)]) == 2
    assert capsys.readouterr().err.count("\n") == 1
    assert main([str(F1520), "--pwm-max", "800", "--out", str(tmp_path)]) == 2
    assert "not below W_max" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main([str(F1520), "--rotors", "6"])
    assert exc.value.code == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_calibration_error_is_value_error():
    assert issubclass(CalibrationError, ValueError)
