"""``sls fly --sim-airframe``: the embedded simulator flies another vehicle than the controller's
model (a model mismatch in one command), recorded in summary.json; refused where sls fly starts
no embedded simulator, and a file that does not load is one line."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGED = Path(__file__).parents[1] / "airframe" / "files" / "default.toml"
#: docs/flight.md: a 8 s figure-8 against the same vehicle, load error RMS 0.24 cm; against a
#: vehicle 5 % heavier than the controller's model, 17.7 cm
SAME_RMS_MAX_M = 0.005
HEAVY_RMS_M = (0.09, 0.35)


def _fly(out: Path, *args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "offboard", "fly", "--out", str(out), "--no-plots", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


def _heavier(path: Path, factor: float) -> Path:
    """The packaged airframe with the vehicle's mass times ``factor``."""
    lines = PACKAGED.read_text("utf-8").splitlines()
    at = lines.index("[vehicle]") + 1
    assert lines[at].startswith("mass = 1.6 ")
    lines[at] = f"mass = {1.6 * factor!r}"
    path.write_text("\n".join(lines) + "\n", "utf-8")
    return path


@pytest.mark.slow
def test_a_heavier_simulated_vehicle_gives_a_larger_error(tmp_path: Path) -> None:
    runs = {}
    for name, sim in (("same", PACKAGED), ("heavy", _heavier(tmp_path / "heavy.toml", 1.05))):
        res = _fly(tmp_path / name, "--trajectory", "figure8", "--duration", "8",
                   "--sim-airframe", str(sim))
        assert res.returncode == 0, res.stderr[-2000:]
        summary = json.loads((tmp_path / name / "summary.json").read_text())
        assert summary["outcome"] == "complete"
        assert summary["airframe"]["source"] == "<packaged default.toml>"
        assert summary["sim_airframe"]["source"] == str(sim)
        runs[name] = summary["rms_error_m"]
    assert runs["same"] <= SAME_RMS_MAX_M, runs
    assert HEAVY_RMS_M[0] <= runs["heavy"] <= HEAVY_RMS_M[1], runs
    assert runs["heavy"] > 10 * runs["same"], runs


@pytest.mark.parametrize("args, said", [
    (["--sim-airframe", "no-such-file.toml"], "--sim-airframe: no-such-file.toml: cannot read"),
    (["--sim-airframe", str(PACKAGED), "--connect", "udpin://127.0.0.1:14580"], "--connect"),
    (["--sim-airframe", str(PACKAGED), "--px4", "."], "--px4"),
])
def test_sim_airframe_refused_in_one_line(tmp_path: Path, args: list[str], said: str) -> None:
    res = _fly(tmp_path, *args, timeout=60)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "error" in lines[0] and said in lines[0], res.stderr
    assert not (tmp_path / "flight.jsonl").exists()


@pytest.mark.slow
def test_learned_law_with_the_mass_estimate_flies_a_heavier_vehicle(tmp_path: Path) -> None:
    """The issue's goal: the shipped policy (``dea-learned``, which estimates the mass) under
    nominal m_q = 0.8 x true, 20-s figure-8 over MAVLink: max load error after the transient
    <= 2 cm (docs/learning.md: 0.88 cm; without the estimate 125 cm)."""
    sim = _heavier(tmp_path / "heavy.toml", 1.25)
    res = _fly(tmp_path / "run", "--trajectory", "figure8", "--controller", "dea-learned",
               "--sim-airframe", str(sim))
    assert res.returncode == 0, res.stderr[-2000:]
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["outcome"] == "complete"
    assert summary["max_error_m"] <= 0.02, summary["max_error_m"]
    assert summary["rms_error_m"] <= 0.0075, summary["rms_error_m"]
