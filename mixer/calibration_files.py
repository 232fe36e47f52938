"""The files a calibration is written to: airframe TOML, PX4 parameters and the used data as CSV."""

from __future__ import annotations

import math

from mixer.calibrate import Calibration, Hover
from mixer.mixer import ROTOR_SPIN


def airframe_toml(cal: Calibration) -> str:
    """The airframe file's ``[rotors]`` section with the fitted keys.

    Parameters
    ----------
    cal : Calibration
        The fitted constants.

    Returns
    -------
    str
        TOML text: ``k_u`` (N), ``k_tau`` (N·m, where torque was measured), ``pwm_min``,
        ``pwm_max`` (µs), with comment lines on the source and fit.
    """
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
    """QGroundControl ``.params`` text for PX4.

    Parameters
    ----------
    cal : Calibration
        The fitted constants.
    rotors : int
        Number of rotors (CA_ROTORn_* for n from 0, PWM_MAIN_*n for n from 1).
    hv : Hover, optional
        Where given and feasible, adds MPC_THR_HOVER.

    Returns
    -------
    str
        The file: CA_ROTORn_CT (N), CA_ROTORn_KM (m, signed by spin, where torque was
        measured), THR_MDL_FAC, PWM_MAIN_MINn / MAXn (µs), MPC_THR_HOVER.
    """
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
    """The used data as ``pwm_us,thrust_N[,torque_Nm]``.

    Parameters
    ----------
    cal : Calibration
        Its ``data`` is written.

    Returns
    -------
    str
        CSV text at full precision (``repr``): re-fitting it gives the same constants.
    """
    d = cal.data
    cols = [d.pwm_us.tolist(), d.thrust_n.tolist()]
    head = "pwm_us,thrust_N"
    if d.torque_nm is not None:
        head += ",torque_Nm"
        cols.append([v if math.isfinite(v) else "" for v in d.torque_nm.tolist()])
    rows = [",".join(map(str, cells)) for cells in zip(*cols, strict=True)]
    return "\n".join([head, *rows]) + "\n"
