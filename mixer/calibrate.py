"""Rotor constants from thrust-stand data: top-of-range exclusion, the fits and hover.

Models (W in µs, one rotor):

* airframe / thesis eq. 2.4: thrust = K_u W̃², W̃ = (W − W_min)/(W_max − W_min), W_min is where
  the fitted parabola starts (its x-intercept), W_max the top command;
* PX4: thrust = CT (f x² + (1 − f) x), x = (W − PWM_MIN)/(PWM_MAX − PWM_MIN), f = THR_MDL_FAC;
* torque: |torque| = KM · thrust + tare, so K_τ = KM · K_u and CA_ROTORn_KM = ±KM.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from mixer.stand_csv import MIN_POINTS, CalibrationError, StandData


@dataclass(frozen=True)
class _PerCommand:
    """Points reduced to their distinct commands.

    Least squares over the points equals least squares over the per-command means weighted by
    the counts, up to the constant within-command scatter, so every fit costs the number of
    distinct commands (a stepped run: its steps), not the number of rows.

    Attributes
    ----------
    w : ndarray, shape (m,)
        Distinct commands, ascending, µs.
    count : ndarray of int, shape (m,)
        Points per command.
    total : ndarray, shape (m,)
        Sum of their thrust, N.
    scatter : ndarray, shape (m,)
        Sum of squared deviations of their thrust from the command's mean, N².
    """

    w: np.ndarray
    count: np.ndarray
    total: np.ndarray
    scatter: np.ndarray

    @property
    def mean(self) -> np.ndarray:
        """Mean thrust per command, N, shape (m,)."""
        return self.total / self.count

    def below(self, k: int) -> _PerCommand:
        """The ``k`` lowest commands."""
        return _PerCommand(self.w[:k], self.count[:k], self.total[:k], self.scatter[:k])

    def rms(self, model: np.ndarray) -> float:
        """Root mean square residual over the points of ``model`` (N, shape (m,)), N."""
        sq = np.sum(self.count * (model - self.mean) ** 2) + np.sum(self.scatter)
        return float(np.sqrt(sq / np.sum(self.count)))


def _per_command(w: np.ndarray, thrust: np.ndarray) -> _PerCommand:
    """Reduce points (commands µs, thrust N, shape (n,), any order) in O(n log n)."""
    cmds, inverse, count = np.unique(w, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    total = np.bincount(inverse, weights=thrust, minlength=len(cmds))
    dev = thrust - (total / count)[inverse]
    return _PerCommand(cmds, count, total, np.bincount(inverse, weights=dev * dev,
                                                       minlength=len(cmds)))


def _fit_parabola(pc: _PerCommand) -> tuple[float, float]:
    """(W0, a) with T ≈ (a·max(W − W0, 0))², least squares in thrust over the points."""
    w, thrust, sw = pc.w, pc.mean, np.sqrt(pc.count)
    pos = thrust > 0.05 * thrust.max()
    if pos.sum() >= 2:
        a0, b0 = np.polyfit(w[pos], np.sqrt(thrust[pos]), 1, w=sw[pos])
    else:
        a0, b0 = 0.0, 0.0
    if a0 <= 0:
        raise CalibrationError("thrust does not increase with the ESC signal")
    x0 = [-b0 / a0, a0]
    sol = least_squares(lambda p: sw * ((p[1] * np.maximum(w - p[0], 0.0)) ** 2 - thrust), x0,
                        x_scale=[max(np.ptp(w), 1.0), a0])
    return float(sol.x[0]), float(sol.x[1])


@dataclass(frozen=True)
class Exclusion:
    """Commands left out at the top of one run, and why.

    Attributes
    ----------
    source : str
        The run (:attr:`StandData.source`).
    pwm_us : tuple of float
        The commands left out, µs.
    kind : str
        ``"fall-off"`` or ``"plateau"``.
    detail : str
        One line of text: the thrusts (N) that led to it.
    """

    source: str
    pwm_us: tuple[float, ...]
    kind: str  # "fall-off" or "plateau"
    detail: str


MAX_LEVELS = 100


@dataclass(frozen=True)
class _Levels:
    """A run's distinct commands in at most :data:`MAX_LEVELS` levels of consecutive commands.

    A stepped run has one level per step; a continuous ramp (a distinct command per row) has
    groups of equal numbers of commands, the top group full.

    Attributes
    ----------
    commands : ndarray, shape (m,)
        Distinct commands, ascending, µs.
    first, last : ndarray of int, shape (k,)
        Index into ``commands`` of each level's lowest and highest command, levels ascending.
    mean : ndarray, shape (k,)
        Mean thrust over all points of each level, N.
    """

    commands: np.ndarray
    first: np.ndarray
    last: np.ndarray
    mean: np.ndarray

    def span(self, i: int) -> str:
        """Level ``i``'s commands as text: ``1840`` or ``1840-1860`` (µs)."""
        lo, hi = self.commands[self.first[i]], self.commands[self.last[i]]
        return f"{lo:g}" if lo == hi else f"{lo:g}-{hi:g}"


def _levels(pc: _PerCommand) -> _Levels:
    """Group the distinct commands of ``pc`` into levels, counted from the top."""
    m = len(pc.w)
    size = -(-m // MAX_LEVELS)
    k = -(-m // size)
    last = m - 1 - size * np.arange(k - 1, -1, -1)
    first = np.maximum(last - size + 1, 0)
    mean = np.add.reduceat(pc.total, first) / np.add.reduceat(pc.count, first)
    return _Levels(pc.w, first, last, mean)


def top_of_range(data: StandData) -> tuple[np.ndarray, list[Exclusion]]:
    """Mask (n,) of usable points and what was excluded at the top of the range.

    On command levels (each distinct command of a stepped run; at most :data:`MAX_LEVELS`
    groups of consecutive commands of a ramp): fall-off, levels above the one with the highest
    mean thrust (thrust falling with more command is an ESC/battery limit, not the rotor
    curve); plateau, then, while the top level's thrust falls short of the parabola fitted to
    the points below it by more than max(3·rms, 2 %), that level is dropped too. Time is
    O(n log n) in the points plus at most :data:`MAX_LEVELS` fits over the distinct commands.

    Parameters
    ----------
    data : StandData
        One run.

    Returns
    -------
    mask : ndarray of bool, shape (n,)
        Points kept.
    exclusions : list of Exclusion
        Fall-off and plateau, where found.
    """
    w = data.pwm_us
    pc = _per_command(w, data.thrust_n)
    lv = _levels(pc)
    cmd, mean = lv.commands, lv.mean
    peak = int(np.argmax(mean))
    out: list[Exclusion] = []
    if peak < len(mean) - 1:
        out.append(Exclusion(data.source, tuple(cmd[lv.last[peak] + 1:]), "fall-off",
                             f"thrust falls from {mean[peak]:.3f} N at {lv.span(peak)} µs to "
                             f"{mean[-1]:.3f} N at {lv.span(len(mean) - 1)} µs"))
    top = peak
    plateau: list[str] = []
    while top >= MIN_POINTS:
        below = pc.below(int(lv.first[top]))
        w0, a = _fit_parabola(below)
        rms = below.rms((a * np.maximum(below.w - w0, 0.0)) ** 2)
        level = cmd[lv.first[top]:lv.last[top] + 1]
        expected = float(np.mean((a * np.maximum(level - w0, 0.0)) ** 2))
        if mean[top] >= expected - max(3.0 * rms, 0.02 * expected):
            break
        plateau.append(f"{lv.span(top)} µs {mean[top]:.3f} N vs {expected:.3f} N expected")
        top -= 1
    if plateau:
        parts = plateau[::-1]
        if len(parts) > 3:
            parts = [parts[0], f"... {len(parts) - 2} more levels", parts[-1]]
        out.append(Exclusion(data.source, tuple(cmd[lv.last[top] + 1:lv.last[peak] + 1]),
                             "plateau", "; ".join(parts)))
    top_cmd = cmd[lv.last[top]]
    mask = w <= top_cmd
    if mask.sum() < MIN_POINTS:
        raise CalibrationError(f"{data.source}: only {int(mask.sum())} point(s) up to the top of "
                               f"the usable range at {top_cmd:g} µs (need at least "
                               f"{MIN_POINTS}; thrust must rise with the command)")
    return mask, out


@dataclass(frozen=True)
class Quality:
    """Fit quality over the used points.

    Attributes
    ----------
    r2 : float
        Coefficient of determination R² (NaN when the measurements do not vary).
    max_residual : float
        Largest absolute residual, in the fitted unit (N for thrust, N·m for torque).
    rms : float
        Root-mean-square residual, same unit.
    """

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

    The torque fields exist where torque was measured, else they are None.

    Attributes
    ----------
    data : StandData
        The points used, all runs pooled, top-of-range exclusions removed.
    exclusions : tuple of Exclusion
        What was left out at the top of each run.
    pwm_min : float
        Airframe model's W_min, µs (the fitted parabola's start, or as given).
    pwm_max : float
        Airframe model's W_max, µs (also PX4's PWM_MAX).
    pwm_min_fitted : bool
        ``pwm_min`` was fitted (not given).
    k_u : float
        Airframe model's thrust at W̃ = 1, N (thrust = k_u W̃²).
    quality : Quality
        Airframe model's fit to the thrust, N.
    px4_pwm_min : float
        PX4 model's PWM_MIN, µs.
    px4_ct : float
        PX4 model's CT, N (thrust at full command).
    thr_mdl_fac : float
        PX4's THR_MDL_FAC, in [0, 1].
    px4_quality : Quality
        PX4 model's fit to the thrust, N.
    km : float or None
        Torque per thrust, m (|torque| = km · thrust + tare).
    k_tau : float or None
        ``km · k_u``, N·m: the rotor's torque at W̃ = 1.
    torque_tare : float or None
        Torque offset of the fit, N·m.
    torque_sign : int or None
        +1 or −1: the sign the stand reported torque with, relative to thrust.
    torque_quality : Quality or None
        Torque fit, N·m.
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
        """Airframe-model thrust at the given commands.

        Parameters
        ----------
        pwm_us : array-like, shape (n,)
            ESC commands, µs.

        Returns
        -------
        ndarray, shape (n,)
            Thrust, N; 0 below W_min.
        """
        x = np.clip((np.asarray(pwm_us, float) - self.pwm_min) / (self.pwm_max - self.pwm_min),
                    0.0, None)
        return self.k_u * x * x

    def px4_thrust(self, pwm_us: np.ndarray) -> np.ndarray:
        """PX4-model thrust at the given commands.

        Parameters
        ----------
        pwm_us : array-like, shape (n,)
            ESC commands, µs.

        Returns
        -------
        ndarray, shape (n,)
            Thrust, N; 0 below PWM_MIN.
        """
        return _px4_model(np.asarray(pwm_us, float), self.px4_pwm_min, self.pwm_max,
                          self.px4_ct, self.thr_mdl_fac)


def _px4_model(w: np.ndarray, w0: float, wmax: float, ct: float, f: float) -> np.ndarray:
    x = np.clip((w - w0) / (wmax - w0), 0.0, None)
    return ct * (f * x * x + (1.0 - f) * x)


def _fit_px4(pc: _PerCommand, wmax: float, w0_guess: float, ct_guess: float,
             w0_fixed: float | None) -> tuple[float, float, float]:
    """(PWM_MIN, CT, THR_MDL_FAC) by least squares over the points, f ∈ [0, 1]; a few starts
    (one of them the pure parabola, f = 1), best kept."""
    w, T, sw = pc.w, pc.mean, np.sqrt(pc.count)
    best = None
    for f0 in (0.2, 0.5, 0.8, 1.0):
        if w0_fixed is None:
            def res(p):
                return sw * (_px4_model(w, p[0], wmax, p[1], p[2]) - T)
            x0, lo, hi = [min(w0_guess, wmax - 2.0), ct_guess, f0], [-np.inf, 0, 0], \
                [wmax - 1.0, np.inf, 1.0]
        else:
            def res(p):
                return sw * (_px4_model(w, w0_fixed, wmax, p[0], p[1]) - T)
            x0, lo, hi = [ct_guess, f0], [0, 0], [np.inf, 1.0]
        sol = least_squares(res, x0, bounds=(lo, hi), xtol=1e-12, ftol=1e-12, gtol=1e-12)
        if best is None or sol.cost < best.cost:
            best = sol
    p = [float(v) for v in best.x]
    return (p[0], p[1], p[2]) if w0_fixed is None else (w0_fixed, p[0], p[1])


def calibrate(runs: list[StandData], pwm_min: float | None = None,
              pwm_max: float | None = None) -> Calibration:
    """Exclude each run's top-of-range limit, pool the rest and fit every model.

    Parameters
    ----------
    runs : list of StandData
        The stand runs of one motor/propeller.
    pwm_min : float, optional
        Fixes W_min (and PX4's PWM_MIN), µs, instead of fitting it.
    pwm_max : float, optional
        W_max, µs; default the highest usable command (so W̃ = 1 is thrust the rotor really
        delivered).

    Returns
    -------
    Calibration
        The fitted constants.

    Raises
    ------
    CalibrationError
        Too few usable points, thrust not rising with the command, or W_min not below W_max.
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
    pc = _per_command(w, T)
    wmax = float(w.max()) if pwm_max is None else float(pwm_max)
    if pwm_min is None:
        w0, a = _fit_parabola(pc)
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
    p_w0, ct, fac = _fit_px4(pc, wmax, w0, k_u, pwm_min)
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
    """Hover of a take-off mass on n rotors.

    Attributes
    ----------
    mass : float
        Take-off mass, kg.
    rotors : int
        Number of rotors sharing it.
    thrust : float
        Thrust per rotor, N.
    w_tilde : float
        Airframe-model normalized command W̃.
    pwm_us : float
        Airframe-model command, µs.
    px4_thr_hover : float
        PX4 relative thrust (MPC_THR_HOVER), thrust / CT.
    px4_pwm_us : float
        PX4-model command, µs.
    feasible : bool
        False when the thrust exceeds K_u or CT (W̃ or relative thrust above 1).
    """

    mass: float
    rotors: int
    thrust: float
    w_tilde: float
    pwm_us: float
    px4_thr_hover: float
    px4_pwm_us: float
    feasible: bool


def hover(cal: Calibration, mass: float, rotors: int = 4, g: float = 9.81) -> Hover:
    """Hover command for a take-off mass shared by several rotors.

    Parameters
    ----------
    cal : Calibration
        The fitted constants.
    mass : float
        Take-off mass, kg.
    rotors : int
        Rotors sharing it.
    g : float
        Gravity, m/s².

    Returns
    -------
    Hover
        Thrust per rotor and the commands of both models.
    """
    t = mass * g / rotors
    wt = math.sqrt(t / cal.k_u)
    rel = t / cal.px4_ct
    f = cal.thr_mdl_fac
    xs = rel if f <= 1e-9 else (-(1 - f) + math.sqrt((1 - f) ** 2 + 4 * f * rel)) / (2 * f)
    return Hover(mass, rotors, t, wt, cal.pwm_min + wt * (cal.pwm_max - cal.pwm_min), rel,
                 cal.px4_pwm_min + xs * (cal.pwm_max - cal.px4_pwm_min),
                 wt <= 1.0 and rel <= 1.0)
