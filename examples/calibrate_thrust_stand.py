#!/usr/bin/env python3
"""Calibrate a motor and propeller from a thrust-stand file with the ``mixer`` calibration API.

Reads one stand export (RCbenchmark/Tyto columns ``ESC signal (µs)``, ``Thrust (gf|kgf|N)``,
optionally ``Torque (N·m)``; or a plain ``pwm_us,thrust_N[,torque_Nm]`` CSV), leaves out the top
of the range where the thrust stops rising, fits the airframe model thrust = K_u W̃² and PX4's
model (THR_MDL_FAC), the torque constant K_tau, and the hover command of the default vehicle.
Writes the airframe ``[rotors]`` table and a PX4 ``.params`` file.

``examples/data/thrust_stand.csv`` is a short synthetic run in the RCbenchmark format (a
PX4-like thrust curve with 0.6 % noise and a supply limit at 2000 µs). Run:

    python examples/calibrate_thrust_stand.py [FILE.csv] [--out DIR]

``sls calibrate FILE.csv`` does the same from the command line, with a plot.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from airframe import load_airframe
from mixer.calibrate import calibrate, hover
from mixer.calibration_files import airframe_toml, px4_params
from mixer.stand_csv import CalibrationError, read_stand_csv
from offboard.cli.args import ArgumentParser

EXAMPLE_FILE = Path(__file__).parent / "data" / "thrust_stand.csv"


def main(argv: list[str] | None = None) -> int:
    """Calibrate from the file on the command line; exit status (2 for a bad file)."""
    p = ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("file", nargs="?", type=Path, default=EXAMPLE_FILE,
                   help="thrust-stand CSV (default: examples/data/thrust_stand.csv)")
    p.add_argument("--out", type=Path, help="folder for rotor.toml and rotor.params "
                   "(default: a new temporary folder)")
    args = p.parse_args(argv)
    try:
        cal = calibrate([read_stand_csv(args.file)])
    except CalibrationError as exc:
        print(f"calibrate_thrust_stand: {exc}", file=sys.stderr)
        return 2
    for ex in cal.exclusions:
        print(f"excluded ({ex.kind}): {', '.join(f'{v:g}' for v in ex.pwm_us)} µs - {ex.detail}")
    print(f"W_min {cal.pwm_min:.1f} µs, W_max {cal.pwm_max:.1f} µs, K_u {cal.k_u:.4f} N "
          f"(R² {cal.quality.r2:.5f})")
    print(f"PX4: PWM_MIN {cal.px4_pwm_min:.0f} µs, CT {cal.px4_ct:.4f} N, "
          f"THR_MDL_FAC {cal.thr_mdl_fac:.3f} (R² {cal.px4_quality.r2:.5f})")
    if cal.k_tau is not None:
        print(f"K_tau {cal.k_tau:.5f} N·m (KM {cal.km:.5f} m)")
    body = load_airframe().body  # the thesis' vehicle: take-off mass = vehicle + load
    hv = hover(cal, body.m_q + body.m_p)
    print(f"hover at {hv.mass:g} kg: {hv.thrust:.3f} N per rotor, W̃ {hv.w_tilde:.3f} "
          f"({hv.pwm_us:.0f} µs), MPC_THR_HOVER {hv.px4_thr_hover:.3f}, feasible {hv.feasible}")
    out = args.out or Path(tempfile.mkdtemp(prefix="calibration-"))
    out.mkdir(parents=True, exist_ok=True)
    (out / "rotor.toml").write_text(airframe_toml(cal), encoding="utf-8")
    (out / "rotor.params").write_text(px4_params(cal, hv=hv), encoding="utf-8")
    print(f"wrote {out / 'rotor.toml'} and {out / 'rotor.params'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
