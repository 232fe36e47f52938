"""Every script in ``examples/`` runs to the end and prints figures within their bounds.

The flying examples start ``sls sim`` on instances of their own (71, 72: UDP ports 14611,
14612 and up, clear of PX4's defaults and of the examples' default 17) and fly briefly.
"""

from __future__ import annotations

import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from conformance import grpc_api

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
TIMEOUT_S = 120.0


def run_example(name: str, *args: str) -> subprocess.CompletedProcess:
    """Run ``examples/NAME`` with ``args``; SIGTERM (which the flying examples turn into a clean
    exit that stops their simulator) and a failure when it takes longer than TIMEOUT_S."""
    proc = subprocess.Popen([sys.executable, str(EXAMPLES / name), *args], cwd=EXAMPLES.parent,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        out, err = proc.communicate(timeout=TIMEOUT_S)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGTERM)
        try:
            out, err = proc.communicate(timeout=10.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
        pytest.fail(f"{name} took longer than {TIMEOUT_S:.0f} s\n{out}\n{err}")
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def number(pattern: str, text: str) -> float:
    """The number captured by ``pattern`` in ``text`` (fails the test when absent)."""
    m = re.search(pattern, text)
    assert m, f"{pattern!r} not in output:\n{text}"
    return float(m.group(1))


def test_dea_own_system() -> None:
    r = run_example("dea_own_system.py")
    assert r.returncode == 0, r.stderr
    assert "relative degrees: [[1, 1], [2, 2]]" in r.stdout
    assert "pivots (i0, j0): [(1, 1)]" in r.stdout
    assert "full-state linearizable: True" in r.stdout
    m = re.search(r"u = \[v, w\] = \[(\S+), (\S+)\]\s+\(v = .* = (\S+)\)", r.stdout)
    assert m, r.stdout
    assert float(m.group(1)) == pytest.approx(float(m.group(3)), rel=1e-5)


def test_calibrate_thrust_stand(tmp_path: Path) -> None:
    r = run_example("calibrate_thrust_stand.py", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert "excluded (fall-off): 2000 µs" in r.stdout
    assert 7.5 < number(r"K_u ([\d.]+) N", r.stdout) < 9.0
    assert 0.6 < number(r"THR_MDL_FAC ([\d.]+)", r.stdout) < 0.9
    assert 0.09 < number(r"K_tau ([\d.]+) N·m", r.stdout) < 0.11
    assert "feasible True" in r.stdout
    assert "[rotors]" in (tmp_path / "rotor.toml").read_text(encoding="utf-8")
    assert "THR_MDL_FAC" in (tmp_path / "rotor.params").read_text(encoding="utf-8")


def test_calibrate_thrust_stand_bad_file(tmp_path: Path) -> None:
    r = run_example("calibrate_thrust_stand.py", str(tmp_path / "missing.csv"))
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "no such file" in r.stderr


@pytest.mark.slow
def test_reproduce_thesis_figure(tmp_path: Path) -> None:
    png = tmp_path / "track.png"
    r = run_example("reproduce_thesis_figure.py", "--out", str(png))
    assert r.returncode == 0, r.stderr
    # docs/thesis-reproduction.md, track: 0.63 mm (DEA) and 11 mm (geometric)
    assert number(r"dea\s*: max \|e\| over the last 5 s ([\d.]+) mm", r.stdout) < 1.0
    assert number(r"geometric: max \|e\| over the last 5 s ([\d.]+) mm", r.stdout) < 17.0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_swap_controller() -> None:
    r = run_example("swap_controller.py", "--duration", "8")
    assert r.returncode == 0, r.stderr
    assert number(r"dea\s*: load error on the figure-8: RMS ([\d.]+) cm", r.stdout) < 1.0
    assert number(r"geometric: load error on the figure-8: RMS ([\d.]+) cm", r.stdout) < 3.0
    assert "degraded steps 0" in r.stdout


def test_learned_mass_mismatch() -> None:
    """With the model 20 % light the DEA law leaves the 1 m bound in 1.14 s; with the mass
    estimate, and the learned law, 5.78 and 6.02 mm in the last 5 s of 20 s (measured)."""
    r = run_example("learned_mass_mismatch.py", "--duration", "20")
    assert r.returncode == 0, r.stderr
    assert number(r"dea\s*: the load left the 1 m bound at ([\d.]+) s", r.stdout) < 1.5
    for name in (r"dea, mass estimate\s*", r"dea-learned\s*"):
        assert number(name + r": ran 20.00 s.*last 5 s\s+([\d.]+) mm", r.stdout) < 7.0
    assert r.stdout.count("estimated mass 1.600 kg") == 2


@pytest.mark.slow
def test_fly_figure8_pymavlink(tmp_path: Path) -> None:
    r = run_example("fly_figure8_pymavlink.py", "--duration", "3", "--instance", "71",
                    "--out", str(tmp_path))
    assert r.returncode == 0, r.stdout + r.stderr
    assert number(r"largest load error in OFFBOARD: ([\d.]+) cm", r.stdout) < 10.0
    assert (tmp_path / "flight.jsonl").stat().st_size > 0


@pytest.mark.slow
def test_mavsdk_offboard() -> None:
    if grpc_api.find() is None:
        pytest.skip("MAVSDK-Python's gRPC API is not installed (mavsdk-grpc or mavsdk<4)")
    r = run_example("mavsdk_offboard.py", "--duration", "8", "--instance", "72")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "offboard started" in r.stdout and "landed" in r.stdout
    assert number(r"largest corner miss: ([\d.]+) m", r.stdout) < 0.5
