"""``sls calibrate``: fit rotor constants from thrust-stand CSV files and write them out.

Writes, under --out, ``NAME.toml`` (airframe ``[rotors]`` section), ``NAME.params`` (PX4
parameters, QGroundControl format), ``NAME-data.csv`` (the used data, plain CSV; calibrating it
again gives the same constants) and ``NAME-fit.png`` (data vs fits), and prints a summary.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from mixer.calibrate import Calibration, Hover, calibrate, hover
from mixer.calibration_files import airframe_toml, plain_csv, px4_params
from mixer.stand_csv import PWM_RANGE_US, CalibrationError, read_stand_csv

PROG = "sls calibrate"


class _Parser(argparse.ArgumentParser):
    """argparse that reports usage errors as one line and exit status 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message}\n")


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog=PROG, description="Fit rotor constants (K_u, W_min, W_max, K_tau, PX4 "
                "CA_ROTORn_CT/KM, THR_MDL_FAC, PWM limits) from thrust-stand CSV files.")
    p.add_argument("files", nargs="+", metavar="FILE",
                   help="RCbenchmark/Tyto CSV export or plain CSV pwm_us,thrust_N[,torque_Nm]; "
                        "several runs of the same motor and propeller are pooled")
    p.add_argument("--mass", type=float, metavar="KG", help="take-off mass for the hover command")
    p.add_argument("--rotors", type=int, default=4, choices=[4],
                   help="number of rotors (PX4 quad spin pattern for CA_ROTORn_KM)")
    p.add_argument("--pwm-min", type=float, metavar="US",
                   help="fix W_min (and PX4's PWM_MAIN_MINn) instead of fitting it")
    p.add_argument("--pwm-max", type=float, metavar="US",
                   help="W_max, the full command (default: the highest usable command)")
    p.add_argument("--out", default=".", metavar="DIR", help="output folder (default: .)")
    p.add_argument("--name", default="rotor", help="output file name stem (default: rotor)")
    return p


def _commands(pwm_us: tuple[float, ...], most: int = 8) -> str:
    """Excluded commands as text: all of them, or the range and count when there are many."""
    if len(pwm_us) <= most:
        return ", ".join(f"{v:g}" for v in pwm_us)
    return f"{len(pwm_us)} commands {pwm_us[0]:g}-{pwm_us[-1]:g}"


def _check_options(args: argparse.Namespace) -> None:
    """Refuse option values no calibration can use, naming the option (CalibrationError)."""
    if args.mass is not None and not (math.isfinite(args.mass) and args.mass > 0):
        raise CalibrationError(f"--mass must be a finite number > 0, got {args.mass:g}")
    lo, hi = PWM_RANGE_US
    for opt, value in (("--pwm-min", args.pwm_min), ("--pwm-max", args.pwm_max)):
        if value is not None and not lo <= value <= hi:
            raise CalibrationError(f"{opt} must be a command from {lo:g} to {hi:g} µs, "
                                   f"got {value:g}")
    if not args.name.strip() or Path(args.name).name != args.name or args.name in (".", ".."):
        raise CalibrationError(f"--name must be a file name stem without a folder, "
                               f"got {args.name!r}")


def _summary(cal: Calibration, n_files: int, hv: Hover | None) -> list[str]:
    d, q, pq = cal.data, cal.quality, cal.px4_quality
    tmax = float(d.thrust_n.max())
    out = [f"used {len(d.pwm_us)} points from {n_files} file(s), "
           f"{d.pwm_us.min():g}-{d.pwm_us.max():g} µs, thrust up to {tmax:.4g} N"]
    for ex in cal.exclusions:
        out.append(f"  excluded {ex.kind} in {ex.source}: {_commands(ex.pwm_us)} µs "
                   f"({ex.detail})")
    if not cal.exclusions:
        out.append("  no plateau or fall-off at the top of the range")
    how = "fitted" if cal.pwm_min_fitted else "given"
    note = (f", below the lowest command measured ({d.pwm_us.min():g} µs)"
            if cal.pwm_min < d.pwm_us.min() else "")
    out += [
        "airframe model: thrust = K_u W̃², W̃ = (W - W_min)/(W_max - W_min)",
        f"  W_min {cal.pwm_min:.1f} µs ({how}{note})",
        f"  W_max {cal.pwm_max:.1f} µs",
        f"  K_u   {cal.k_u:.4f} N (thrust of one rotor at W̃ = 1)",
        f"  R² {q.r2:.5f}, max residual {q.max_residual:.4f} N "
        f"({100 * q.max_residual / tmax:.1f} % of max), rms {q.rms:.4f} N",
        "PX4 model: thrust = CT (f x² + (1-f) x), x = (W - PWM_MIN)/(PWM_MAX - PWM_MIN)",
        f"  PWM_MAIN_MINn {round(cal.px4_pwm_min)} µs, PWM_MAIN_MAXn {round(cal.pwm_max)} µs, "
        f"CA_ROTORn_CT {cal.px4_ct:.4f} N, THR_MDL_FAC {cal.thr_mdl_fac:.3f}",
        f"  R² {pq.r2:.5f}, max residual {pq.max_residual:.4f} N, rms {pq.rms:.4f} N",
    ]
    if cal.pwm_max > d.pwm_us.max():
        out.append(f"  warning: W_max is above the highest usable command "
                   f"({d.pwm_us.max():g} µs): K_u and CT are extrapolated")
    if not 800 <= cal.px4_pwm_min <= 1400:
        out.append("  warning: PWM_MAIN_MINn is outside PX4's range 800-1400 µs")
    if cal.km is None:
        out.append("torque: not in the data (K_tau and CA_ROTORn_KM not fitted)")
    else:
        tq = cal.torque_quality
        sign = "positive" if cal.torque_sign > 0 else "negative"
        out += [f"torque: |torque| = KM thrust + tare (stand torque {sign}; its sign depends "
                "on spin and mounting, the magnitude is used)",
                f"  KM {cal.km:.5f} m, K_tau {cal.k_tau:.5f} N·m, tare {cal.torque_tare:.2e} "
                f"N·m, R² {tq.r2:.4f}, max residual {tq.max_residual:.2e} N·m"]
    if hv is not None:
        out.append(f"hover at {hv.mass:g} kg on {hv.rotors} rotors: {hv.thrust:.4f} N per rotor")
        if hv.feasible:
            out += [f"  W̃ {hv.w_tilde:.3f} = {hv.pwm_us:.0f} µs; PX4 MPC_THR_HOVER "
                    f"{hv.px4_thr_hover:.3f} ({hv.px4_pwm_us:.0f} µs)"]
        else:
            out.append(f"  warning: cannot hover, needs {hv.thrust:.4f} N per rotor but "
                       f"K_u is {cal.k_u:.4f} N")
    return out


PLOT_POINTS = 5000  # markers per data series; a longer series is drawn every k-th point


def _thin(n: int) -> tuple[slice, str]:
    """Every k-th of ``n`` points so that at most PLOT_POINTS are drawn, and a legend note."""
    k = -(-n // PLOT_POINTS)
    return slice(None, None, k), (f" (1 in {k} of {n} drawn)" if k > 1 else "")


def _plot(cal: Calibration, runs: list, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    has_tq = cal.km is not None
    fig, axes = plt.subplots(1, 2 if has_tq else 1, figsize=(11 if has_tq else 6.5, 4.2),
                             squeeze=False)
    ax = axes[0, 0]
    for run in runs:
        every, _ = _thin(len(run.pwm_us))
        ax.plot(run.pwm_us[every], run.thrust_n[every], "x", color="0.6")
    every, note = _thin(len(cal.data.pwm_us))
    ax.plot(cal.data.pwm_us[every], cal.data.thrust_n[every], "o", color="C0",
            label="used data" + note)
    ax.plot([], [], "x", color="0.6", label="excluded (plateau/fall-off)")
    lo = min(cal.pwm_min, cal.px4_pwm_min, float(cal.data.pwm_us.min()))
    hi = max(float(max(r.pwm_us.max() for r in runs)), cal.pwm_max)
    w = np.linspace(lo, hi, 300)
    ax.plot(w, cal.thrust(w), "-", color="C1", label=f"K_u W̃², K_u = {cal.k_u:.3f} N")
    ax.plot(w, cal.px4_thrust(w), "--", color="C2",
            label=f"PX4, THR_MDL_FAC = {cal.thr_mdl_fac:.2f}")
    ax.set_xlabel("ESC command W (µs)")
    ax.set_ylabel("thrust (N)")
    ax.set_title(f"thrust: R² {cal.quality.r2:.4f}, max residual "
                 f"{cal.quality.max_residual:.3f} N", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    if has_tq:
        ax = axes[0, 1]
        ok = np.flatnonzero(np.isfinite(cal.data.torque_nm))
        every, note = _thin(len(ok))
        ok = ok[every]
        ax.plot(cal.data.thrust_n[ok], cal.torque_sign * cal.data.torque_nm[ok], "o", color="C0",
                label="used data" + note)
        t = np.linspace(0, float(cal.data.thrust_n.max()), 50)
        ax.plot(t, cal.km * t + cal.torque_tare, "-", color="C1",
                label=f"KM = {cal.km:.4f} m")
        ax.set_xlabel("thrust (N)")
        ax.set_ylabel("|torque| (N·m)")
        ax.set_title(f"torque: R² {cal.torque_quality.r2:.4f}", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Run ``sls calibrate``: fit, write the output files and print a summary.

    Parameters
    ----------
    argv : list of str, optional
        The arguments after the command name; default ``sys.argv[1:]``.

    Returns
    -------
    int
        Exit status: 0, or 2 for bad input (one line on stderr).
    """
    args = _parser().parse_args(argv)
    try:
        _check_options(args)
        runs = [read_stand_csv(f) for f in args.files]
        cal = calibrate(runs, pwm_min=args.pwm_min, pwm_max=args.pwm_max)
        hv = hover(cal, args.mass, args.rotors) if args.mass is not None else None
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        files = {f"{args.name}.toml": airframe_toml(cal),
                 f"{args.name}.params": px4_params(cal, args.rotors, hv),
                 f"{args.name}-data.csv": plain_csv(cal)}
        for name, text in files.items():
            (out / name).write_text(text, encoding="utf-8")
        png = out / f"{args.name}-fit.png"
        _plot(cal, runs, png)
    except CalibrationError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"{PROG}: error: {exc.filename or args.out}: {exc.strerror}", file=sys.stderr)
        return 2
    for line in _summary(cal, len(runs), hv):
        print(line)
    print("wrote " + ", ".join(str(out / n) for n in [*files, png.name]))
    return 0
