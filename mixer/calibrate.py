"""Rotor constants from thrust-stand data: reading, top-of-range exclusion, fits, output files.

Models (W in µs, one rotor):

* airframe / thesis eq. 2.4: thrust = K_u W̃², W̃ = (W − W_min)/(W_max − W_min), W_min is where
  the fitted parabola starts (its x-intercept), W_max the top command;
* PX4: thrust = CT (f x² + (1 − f) x), x = (W − PWM_MIN)/(PWM_MAX − PWM_MIN), f = THR_MDL_FAC;
* torque: |torque| = KM · thrust + tare, so K_τ = KM · K_u and CA_ROTORn_KM = ±KM.
"""

from __future__ import annotations

import csv
import io
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from mixer.mixer import ROTOR_SPIN

G0 = 9.80665  # standard gravity, m/s², for gram-force and kilogram-force
THRUST_UNITS = {"gf": G0 * 1e-3, "kgf": G0, "n": 1.0, "lbf": 4.4482216152605,
                "ozf": 0.27801385095378125}
MIN_POINTS = 4


class CalibrationError(ValueError):
    """Bad calibration input; the message says what and where, on one line."""


@dataclass(frozen=True)
class StandData:
    """One stand run: commands (µs), thrust (N) and, where measured, torque (N·m, NaN if absent
    in a row), all shape (n,), sorted by command."""

    source: str
    pwm_us: np.ndarray
    thrust_n: np.ndarray
    torque_nm: np.ndarray | None


_HEADER = re.compile(r"^(?P<name>[^()]*?)\s*\((?P<unit>[^()]*)\)\s*$")


def _column_kind(header: str, source: str) -> tuple[str, float] | None:
    """('pwm'|'thrust'|'torque', factor to SI) for a recognized header, else None."""
    h = header.strip()
    plain = {"pwm_us": ("pwm", 1.0), "thrust_n": ("thrust", 1.0), "torque_nm": ("torque", 1.0)}
    if h.lower() in plain:
        return plain[h.lower()]
    m = _HEADER.match(h)
    if not m:
        return None
    name, unit = m["name"].strip().lower(), m["unit"].strip()
    if name == "esc signal":
        if unit in ("µs", "μs", "us"):
            return ("pwm", 1.0)
        raise CalibrationError(f"{source}: column {h!r}: unknown unit {unit!r} (expected µs)")
    if name == "thrust":
        if unit.lower() in THRUST_UNITS:
            return ("thrust", THRUST_UNITS[unit.lower()])
        raise CalibrationError(f"{source}: column {h!r}: unknown unit {unit!r} "
                               "(expected gf, kgf, N, lbf or ozf)")
    if name == "torque":
        if re.sub(r"[\s·.*⋅]", "", unit).lower() == "nm":
            return ("torque", 1.0)
        raise CalibrationError(f"{source}: column {h!r}: unknown unit {unit!r} (expected N·m)")
    return None


def _number(cell: str, where: str) -> float:
    try:
        v = float(cell)
    except ValueError:
        raise CalibrationError(f"{where}: not a number: {cell.strip()!r}") from None
    if not math.isfinite(v):
        raise CalibrationError(f"{where}: not a finite number: {cell.strip()!r}")
    return v


def parse_stand_csv(text: str, source: str) -> StandData:
    """Parse an RCbenchmark/Tyto export or a plain ``pwm_us,thrust_N[,torque_Nm]`` CSV."""
    rows = [r for r in csv.reader(io.StringIO(text.lstrip("\ufeff"))) if any(c.strip() for c in r)]
    if not rows:
        raise CalibrationError(f"{source}: empty file")
    cols: dict[str, tuple[int, float, str]] = {}
    for i, header in enumerate(rows[0]):
        kind = _column_kind(header, source)
        if kind is None:
            continue
        if kind[0] in cols:
            raise CalibrationError(f"{source}: more than one {kind[0]} column "
                                   f"({cols[kind[0]][2]!r}, {header.strip()!r})")
        cols[kind[0]] = (i, kind[1], header.strip())
    for need, expect in (("pwm", "'ESC signal (µs)' or 'pwm_us'"),
                         ("thrust", "'Thrust (gf|kgf|N)' or 'thrust_N'")):
        if need not in cols:
            found = ", ".join(repr(h.strip()) for h in rows[0] if h.strip()) or "none"
            raise CalibrationError(f"{source}: no {need} column (expected {expect}; "
                                   f"found {found})")
    pwm, thrust, torque = [], [], []
    for lineno, row in enumerate(rows[1:], start=2):
        cell = {k: (row[i] if i < len(row) else "") for k, (i, _, _) in cols.items()}
        if not cell["pwm"].strip() or not cell["thrust"].strip():
            continue
        vals = {k: _number(c, f"{source}: line {lineno}, column {cols[k][2]!r}")
                for k, c in cell.items() if c.strip()}
        pwm.append(vals["pwm"])
        thrust.append(vals["thrust"] * cols["thrust"][1])
        torque.append(vals.get("torque", math.nan))
    if len(pwm) < MIN_POINTS:
        raise CalibrationError(f"{source}: only {len(pwm)} usable rows (need at least "
                               f"{MIN_POINTS} with both ESC signal and thrust)")
    order = np.argsort(pwm, kind="stable")
    tq = np.asarray(torque)[order]
    return StandData(source, np.asarray(pwm)[order], np.asarray(thrust)[order],
                     tq if np.isfinite(tq).any() else None)


def read_stand_csv(path: str | Path) -> StandData:
    """Read one stand file (UTF-8, with or without BOM); errors are :class:`CalibrationError`."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise CalibrationError(f"{p}: no such file") from None
    except UnicodeDecodeError:
        raise CalibrationError(f"{p}: not UTF-8 text (expected a CSV export)") from None
    except OSError as exc:
        raise CalibrationError(f"{p}: cannot read ({exc.strerror})") from None
    return parse_stand_csv(text, p.name)


def _fit_parabola(w: np.ndarray, thrust: np.ndarray) -> tuple[float, float]:
    """(W0, a) with T ≈ (a·max(W − W0, 0))², least squares in thrust."""
    pos = thrust > 0.05 * thrust.max()
    if pos.sum() >= 2 and np.ptp(w[pos]) > 0:
        a0, b0 = np.polyfit(w[pos], np.sqrt(thrust[pos]), 1)
    else:
        a0, b0 = 0.0, 0.0
    if a0 <= 0:
        raise CalibrationError("thrust does not increase with the ESC signal")
    x0 = [-b0 / a0, a0]
    sol = least_squares(lambda p: (p[1] * np.maximum(w - p[0], 0.0)) ** 2 - thrust, x0,
                        x_scale=[max(np.ptp(w), 1.0), a0])
    return float(sol.x[0]), float(sol.x[1])


@dataclass(frozen=True)
class Exclusion:
    """Commands (µs) left out at the top of one run, and why."""

    source: str
    pwm_us: tuple[float, ...]
    kind: str  # "fall-off" or "plateau"
    detail: str


def top_of_range(data: StandData) -> tuple[np.ndarray, list[Exclusion]]:
    """Mask (n,) of usable points and what was excluded at the top of the range.

    Fall-off: commands above the one with the highest thrust (thrust falling with more command
    is an ESC/battery limit, not the rotor curve). Plateau: then, while the top command's thrust
    falls short of the parabola fitted to the points below it by more than max(3·rms, 2 %),
    that command is dropped too.
    """
    w, T = data.pwm_us, data.thrust_n
    levels = np.unique(w)
    mean = np.array([T[w == lv].mean() for lv in levels])
    peak = int(np.argmax(mean))
    out: list[Exclusion] = []
    if peak < len(levels) - 1:
        gone = levels[peak + 1:]
        out.append(Exclusion(data.source, tuple(gone), "fall-off",
                             f"thrust falls from {mean[peak]:.3f} N at {levels[peak]:g} µs to "
                             f"{mean[-1]:.3f} N at {levels[-1]:g} µs"))
    top = peak
    plateau: list[str] = []
    while top >= MIN_POINTS:
        below = w < levels[top]
        w0, a = _fit_parabola(w[below], T[below])
        rms = float(np.sqrt(np.mean(((a * np.maximum(w[below] - w0, 0)) ** 2 - T[below]) ** 2)))
        expected = (a * max(levels[top] - w0, 0.0)) ** 2
        if mean[top] >= expected - max(3.0 * rms, 0.02 * expected):
            break
        plateau.append(f"{levels[top]:g} µs {mean[top]:.3f} N vs {expected:.3f} N expected")
        top -= 1
    if plateau:
        out.append(Exclusion(data.source, tuple(levels[top + 1:peak + 1]), "plateau",
                             "; ".join(reversed(plateau))))
    mask = w <= levels[top]
    if mask.sum() < MIN_POINTS:
        raise CalibrationError(f"{data.source}: only {int(mask.sum())} point(s) up to the top of "
                               f"the usable range at {levels[top]:g} µs (need at least "
                               f"{MIN_POINTS}; thrust must rise with the command)")
    return mask, out


@dataclass(frozen=True)
class Quality:
    """Fit quality over the used points: R², max and rms residual (in the fitted unit)."""

    r2: float
    max_residual: float
    rms: float


def _quality(pred: np.ndarray, meas: np.ndarray) -> Quality:
    res = pred - meas
    ss_tot = float(np.sum((meas - meas.mean()) ** 2))
    r2 = 1.0 - float(np.sum(res ** 2)) / ss_tot if ss_tot > 0 else float("nan")
    return Quality(r2, float(np.max(np.abs(res))), float(np.sqrt(np.mean(res ** 2))))


@dataclass(frozen=True)
class Calibration:
    """Fitted constants for one motor/propeller, with the data they come from.

    pwm_min/pwm_max/k_u: airframe model (µs, µs, N). px4_pwm_min/px4_ct/thr_mdl_fac: PX4 model
    on [px4_pwm_min, pwm_max]. km (m), k_tau (N·m), torque_tare (N·m), torque_sign (+1/−1 as the
    stand reported it) exist where torque was measured, else None.
    """

    data: StandData
    exclusions: tuple[Exclusion, ...]
    pwm_min: float
    pwm_max: float
    pwm_min_fitted: bool
    k_u: float
    quality: Quality
    px4_pwm_min: float
    px4_ct: float
    thr_mdl_fac: float
    px4_quality: Quality
    km: float | None = None
    k_tau: float | None = None
    torque_tare: float | None = None
    torque_sign: int | None = None
    torque_quality: Quality | None = None

    def thrust(self, pwm_us: np.ndarray) -> np.ndarray:
        """Airframe-model thrust, N, at commands pwm_us (µs); 0 below W_min."""
        x = np.clip((np.asarray(pwm_us, float) - self.pwm_min) / (self.pwm_max - self.pwm_min),
                    0.0, None)
        return self.k_u * x * x

    def px4_thrust(self, pwm_us: np.ndarray) -> np.ndarray:
        """PX4-model thrust, N, at commands pwm_us (µs); 0 below PWM_MIN."""
        return _px4_model(np.asarray(pwm_us, float), self.px4_pwm_min, self.pwm_max,
                          self.px4_ct, self.thr_mdl_fac)


def _px4_model(w: np.ndarray, w0: float, wmax: float, ct: float, f: float) -> np.ndarray:
    x = np.clip((w - w0) / (wmax - w0), 0.0, None)
    return ct * (f * x * x + (1.0 - f) * x)


def _fit_px4(w: np.ndarray, T: np.ndarray, wmax: float, w0_guess: float, ct_guess: float,
             w0_fixed: float | None) -> tuple[float, float, float]:
    """(PWM_MIN, CT, THR_MDL_FAC) by least squares, f ∈ [0, 1]; a few starts (one of them the
    pure parabola, f = 1), best kept."""
    best = None
    for f0 in (0.2, 0.5, 0.8, 1.0):
        if w0_fixed is None:
            def res(p):
                return _px4_model(w, p[0], wmax, p[1], p[2]) - T
            x0, lo, hi = [min(w0_guess, wmax - 2.0), ct_guess, f0], [-np.inf, 0, 0], \
                [wmax - 1.0, np.inf, 1.0]
        else:
            def res(p):
                return _px4_model(w, w0_fixed, wmax, p[0], p[1]) - T
            x0, lo, hi = [ct_guess, f0], [0, 0], [np.inf, 1.0]
        sol = least_squares(res, x0, bounds=(lo, hi), xtol=1e-12, ftol=1e-12, gtol=1e-12)
        if best is None or sol.cost < best.cost:
            best = sol
    p = [float(v) for v in best.x]
    return (p[0], p[1], p[2]) if w0_fixed is None else (w0_fixed, p[0], p[1])


def calibrate(runs: list[StandData], pwm_min: float | None = None,
              pwm_max: float | None = None) -> Calibration:
    """Exclude each run's top-of-range limit, pool the rest and fit every model.

    pwm_min fixes W_min (and PX4's PWM_MIN) instead of fitting it; pwm_max defaults to the
    highest usable command (so W̃ = 1 is thrust the rotor really delivered).
    """
    masks, exclusions = [], []
    for run in runs:
        try:
            m, ex = top_of_range(run)
        except CalibrationError as exc:
            if str(exc).startswith(run.source):
                raise
            raise CalibrationError(f"{run.source}: {exc}") from None
        masks.append(m)
        exclusions.extend(ex)
    w = np.concatenate([r.pwm_us[m] for r, m in zip(runs, masks, strict=True)])
    T = np.concatenate([r.thrust_n[m] for r, m in zip(runs, masks, strict=True)])
    has_tq = any(r.torque_nm is not None for r in runs)
    tq = np.concatenate([(r.torque_nm[m] if r.torque_nm is not None else np.full(m.sum(), np.nan))
                         for r, m in zip(runs, masks, strict=True)]) if has_tq else None
    order = np.argsort(w, kind="stable")
    used = StandData(" + ".join(r.source for r in runs), w[order], T[order],
                     tq[order] if tq is not None else None)
    w, T = used.pwm_us, used.thrust_n
    wmax = float(w.max()) if pwm_max is None else float(pwm_max)
    if pwm_min is None:
        w0, a = _fit_parabola(w, T)
        k_u = (a * (wmax - w0)) ** 2
    else:
        w0 = float(pwm_min)
        x2 = np.clip((w - w0) / (wmax - w0), 0.0, None) ** 2
        k_u = float(np.dot(x2, T) / np.dot(x2, x2)) if w0 < wmax and x2.any() else 0.0
    if not w0 < wmax:
        raise CalibrationError(f"W_min {w0:g} µs is not below W_max {wmax:g} µs")
    if k_u <= 0:
        raise CalibrationError("thrust does not increase with the ESC signal")
    q = _quality(k_u * np.clip((w - w0) / (wmax - w0), 0, None) ** 2, T)
    p_w0, ct, fac = _fit_px4(w, T, wmax, w0, k_u, pwm_min)
    pq = _quality(_px4_model(w, p_w0, wmax, ct, fac), T)
    extra = {}
    if tq is not None:
        ok = np.isfinite(tq)
        if ok.sum() >= 3:
            sign = 1 if np.dot(tq[ok], T[ok]) >= 0 else -1
            km, tare = np.polyfit(T[ok], sign * tq[ok], 1)
            extra = dict(km=float(km), k_tau=float(km) * k_u, torque_tare=float(tare),
                         torque_sign=sign,
                         torque_quality=_quality(km * T[ok] + tare, sign * tq[ok]))
    return Calibration(used, tuple(exclusions), w0, wmax, pwm_min is None, k_u, q,
                       p_w0, ct, fac, pq, **extra)


@dataclass(frozen=True)
class Hover:
    """Hover of a take-off mass on n rotors: thrust per rotor (N), airframe W̃ and PWM (µs),
    PX4 relative thrust (MPC_THR_HOVER) and PWM; feasible is False when thrust > K_u."""

    mass: float
    rotors: int
    thrust: float
    w_tilde: float
    pwm_us: float
    px4_thr_hover: float
    px4_pwm_us: float
    feasible: bool


def hover(cal: Calibration, mass: float, rotors: int = 4, g: float = 9.81) -> Hover:
    """Hover command for take-off mass ``mass`` (kg) shared by ``rotors`` rotors."""
    t = mass * g / rotors
    wt = math.sqrt(t / cal.k_u)
    rel = t / cal.px4_ct
    f = cal.thr_mdl_fac
    xs = rel if f <= 1e-9 else (-(1 - f) + math.sqrt((1 - f) ** 2 + 4 * f * rel)) / (2 * f)
    return Hover(mass, rotors, t, wt, cal.pwm_min + wt * (cal.pwm_max - cal.pwm_min), rel,
                 cal.px4_pwm_min + xs * (cal.pwm_max - cal.px4_pwm_min),
                 wt <= 1.0 and rel <= 1.0)


def airframe_toml(cal: Calibration) -> str:
    """The ``[rotors]`` section with the fitted keys of ``airframe/__init__.py``."""
    lines = [f"# Rotor constants fitted by `sls calibrate` from {cal.data.source}",
             f"# thrust = k_u W~^2, W~ = (W - pwm_min)/(pwm_max - pwm_min); R^2 = "
             f"{cal.quality.r2:.5f}, max residual {cal.quality.max_residual:.4g} N",
             "[rotors]",
             f"k_u = {cal.k_u!r}",
             ]
    if cal.k_tau is not None:
        lines.append(f"k_tau = {cal.k_tau!r}")
    else:
        lines.append("# k_tau: no torque in the data; keep the airframe's value")
    lines += [f"pwm_min = {cal.pwm_min!r}", f"pwm_max = {cal.pwm_max!r}"]
    return "\n".join(lines) + "\n"


def px4_params(cal: Calibration, rotors: int = 4, hv: Hover | None = None) -> str:
    """QGroundControl ``.params`` text: CA_ROTORn_CT/KM (n from 0), THR_MDL_FAC,
    PWM_MAIN_MINn/MAXn (n from 1), MPC_THR_HOVER when a feasible hover is given."""
    real, int32 = 9, 6
    entries: list[tuple[str, float, int]] = []
    for i in range(rotors):
        entries.append((f"CA_ROTOR{i}_CT", cal.px4_ct, real))
        if cal.km is not None:
            entries.append((f"CA_ROTOR{i}_KM", ROTOR_SPIN[i] * cal.km, real))
    entries.append(("THR_MDL_FAC", cal.thr_mdl_fac, real))
    for i in range(1, rotors + 1):
        entries.append((f"PWM_MAIN_MIN{i}", round(cal.px4_pwm_min), int32))
        entries.append((f"PWM_MAIN_MAX{i}", round(cal.pwm_max), int32))
    if hv is not None and hv.feasible:
        entries.append(("MPC_THR_HOVER", hv.px4_thr_hover, real))
    lines = ["# Onboard parameters for Vehicle 1", "#",
             f"# Rotor calibration by sls calibrate from {cal.data.source}", "#",
             "# Vehicle-Id Component-Id Name Value Type"]
    for name, value, typ in entries:
        text = str(int(value)) if typ == int32 else f"{value:.9g}"
        lines.append(f"1\t1\t{name}\t{text}\t{typ}")
    return "\n".join(lines) + "\n"


def plain_csv(cal: Calibration) -> str:
    """The used data as ``pwm_us,thrust_N[,torque_Nm]`` (full precision: re-fitting it gives
    the same constants)."""
    d = cal.data
    head = "pwm_us,thrust_N" + (",torque_Nm" if d.torque_nm is not None else "")
    rows = [head]
    for i in range(len(d.pwm_us)):
        cells = [repr(float(d.pwm_us[i])), repr(float(d.thrust_n[i]))]
        if d.torque_nm is not None:
            cells.append(repr(float(d.torque_nm[i])) if np.isfinite(d.torque_nm[i]) else "")
        rows.append(",".join(cells))
    return "\n".join(rows) + "\n"
