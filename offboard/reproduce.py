"""``sls reproduce``: the thesis' Chapter 3 cases, in-process (controller + independent plant).

Cases: stabilize-far (rest, p(0) = [3, 3, 4] m, |p(0)| = 5.83 m), stabilize-near (p(0) =
[1, 1, 2], 2.45 m), track (eq. 3.19 from rest at the origin), disturbance (hover, d_q =
[1, -1.5, -0.2] N). Writes DIR/CASE.csv and DIR/CASE.png and prints the figures the thesis
claims: settling time and overshoot, the deviation from the designed LTI error dynamics (3.15),
final errors, and the margins to the singular points (3.18).
"""

from __future__ import annotations

import csv
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.linalg import expm

from airframe import Airframe, load_airframe
from offboard.cli.args import ArgumentParser
from offboard.control.gains import chain_matrices
from offboard.control.interface import step_metrics
from offboard.control.tracking import DEAController, DEAGains, lqr_gains, spec_gains
from offboard.control.trajectory import hold, thesis_tracking


@dataclass(frozen=True)
class Case:
    """One thesis simulation: initial load position, reference, disturbance, duration.

    Parameters
    ----------
    name : str
        The case's name (a key of :data:`CASES`).
    p0 : tuple of float, shape (3,)
        Initial load position, m, NED (at rest).
    tracking : bool
        Track the thesis' reference (3.19) instead of holding the origin.
    d_q : tuple of float, shape (3,), or None
        Constant disturbance force on the vehicle, N.
    duration : float
        Simulated time, s.
    tracking_design : bool
        Use the faster-integral design (see docs/thesis-reproduction.md).
    """

    name: str
    p0: tuple[float, float, float]
    tracking: bool
    d_q: tuple[float, float, float] | None
    duration: float
    tracking_design: bool  # uses the faster-integral design (see docs/thesis-reproduction.md)


CASES = {
    "stabilize-far": Case("stabilize-far", (3.0, 3.0, 4.0), False, None, 20.0, False),
    "stabilize-near": Case("stabilize-near", (1.0, 1.0, 2.0), False, None, 20.0, False),
    "track": Case("track", (0.0, 0.0, 0.0), True, None, 40.0, True),
    "disturbance": Case("disturbance", (0.0, 0.0, 0.0), False, (1.0, -1.5, -0.2), 40.0, True),
}
COLUMNS = ["t", "p1", "p2", "p3", "alpha", "beta", "phi", "theta", "psi",
           "ubar", "tau1", "tau2", "tau3", "e1", "e2", "e3", "e4", "degraded"]


def case_gains(case: Case, design: str = "spec") -> DEAGains:
    """Return the DEA gains a case uses.

    Parameters
    ----------
    case : Case
        The case.
    design : {"spec", "lqr"}
        ``"spec"``: the 3 s / 15 % spec or the tracking design, as the case says; ``"lqr"``:
        LQR.

    Returns
    -------
    DEAGains
        The gains.
    """
    if design == "lqr":
        return lqr_gains()
    return spec_gains(slow_integral=0.3) if case.tracking_design else spec_gains()


def make_controller(kind: str, airframe: Airframe, case: Case, rate_hz: float,
                    design: str = "spec"):
    """Build a controller for a case.

    Parameters
    ----------
    kind : {"dea", "dea-learned", "geometric"}
        Which controller (``dea-learned``: the DEA law with the shipped learned correction).
    airframe : airframe.Airframe
        The vehicle.
    case : Case
        The case.
    rate_hz : float
        Control rate, Hz.
    design : {"spec", "lqr"}
        The DEA gains (see :func:`case_gains`).

    Returns
    -------
    controller : DEAController or GeometricController
        The controller.
    trajectory : Trajectory
        Its reference.

    Raises
    ------
    ValueError
        For an unknown ``kind``.
    """
    traj = thesis_tracking() if case.tracking else hold((0.0, 0.0, 0.0))
    if kind == "dea":
        gains = case_gains(case, design)
        return DEAController(airframe.body, traj, rate_hz=rate_hz, gains=gains), traj
    if kind == "dea-learned":
        from offboard.learning.controller import LearnedController
        return LearnedController(airframe.body, traj, rate_hz=rate_hz,
                                 gains=case_gains(case, design)), traj
    if kind == "geometric":
        from offboard.control.geometric import GeometricController
        return GeometricController(airframe.body, traj, rate_hz=rate_hz), traj
    raise ValueError(f"unknown controller {kind!r} (dea, dea-learned, geometric)")


def simulate(kind: str, case: Case, airframe: Airframe, rate_hz: float = 500.0,
             duration: float | None = None, design: str = "spec"
             ) -> tuple[np.ndarray, dict[str, float]]:
    """Run one case with a controller on the independent plant.

    Parameters
    ----------
    kind : {"dea", "geometric"}
        Which controller.
    case : Case
        The case.
    airframe : airframe.Airframe
        The vehicle (controller and plant).
    rate_hz : float
        Control rate, Hz.
    duration : float, optional
        Simulated time, s; default the case's.
    design : {"spec", "lqr"}
        The DEA gains (see :func:`case_gains`).

    Returns
    -------
    log : ndarray, shape (K, 18)
        One row of :data:`COLUMNS` per control step.
    margins : dict of str to float
        The smallest thrust (N) and margins to the singular points seen.
    """
    from sim_bridge.physics import SlungLoadPlant  # in-process composition point

    controller, traj = make_controller(kind, airframe, case, rate_hz, design)
    plant = SlungLoadPlant(airframe, ground_z=None)
    x = np.zeros(16)
    x[:3] = case.p0
    plant.set_thesis_state(x)
    controller.reset(0.0, x)
    dt = 1.0 / rate_hz
    steps = int(round((duration or case.duration) * rate_hz))
    log = np.empty((steps + 1, len(COLUMNS)))
    margins = {"min_thrust": np.inf, "min_cos_theta": 1.0, "min_cos_beta": 1.0,
               "min_cos_phi": 1.0, "min_cable_thrust": 1.0, "min_g_minus_xi1": np.inf}
    for k in range(steps + 1):
        t = k * dt
        x = plant.thesis_state()
        out = controller(t, x)
        yd = traj(t)[:, 0]
        log[k] = [t, *x[:8], *out.u, *(np.append(x[:3], x[7]) - yd), float(out.degraded)]
        margins["min_thrust"] = min(margins["min_thrust"], float(out.u[0]))
        m = getattr(controller, "margins", None)
        if m is not None:
            margins["min_cos_theta"] = min(margins["min_cos_theta"], abs(m.cos_theta))
            margins["min_cos_beta"] = min(margins["min_cos_beta"], abs(m.cos_beta))
            margins["min_cos_phi"] = min(margins["min_cos_phi"], abs(m.cos_phi))
            margins["min_cable_thrust"] = min(margins["min_cable_thrust"], m.cable_thrust)
            margins["min_g_minus_xi1"] = min(margins["min_g_minus_xi1"], m.xi1_minus_g)
        if k < steps:
            plant.step(dt, wrench=out.u, d_q=case.d_q)
    return log, margins


def axis_metrics(log: np.ndarray) -> list[tuple[float, float]]:
    """Measure each position axis of a log.

    Parameters
    ----------
    log : ndarray, shape (K, 18)
        A log of :func:`simulate`.

    Returns
    -------
    list of tuple of float
        (10 % settling time s, overshoot past the target, a fraction) per axis.
    """
    return [step_metrics(log[:, 0], log[:, 13 + i]) for i in range(3)]


def lti_deviation(log: np.ndarray, gains: DEAGains, p0: tuple[float, float, float]) -> float:
    """Compute the deviation from the designed LTI error dynamics (3.15).

    Parameters
    ----------
    log : ndarray, shape (K, 18)
        A log of :func:`simulate` (every 10th row is compared).
    gains : DEAGains
        The gains the log was flown with.
    p0 : tuple of float, shape (3,)
        The initial load position, m.

    Returns
    -------
    float
        Max |e(t) - e_LTI(t)| over the position axes, m, e_LTI for the same start.
    """
    t = log[:, 0]
    worst = 0.0
    for i in range(3):
        A, B = chain_matrices(7)
        Acl = A + B @ np.asarray(gains.position[i].K)[None, :]
        z0 = np.zeros(7)
        z0[1] = p0[i]
        e_lti = np.array([(expm(Acl * tk) @ z0)[1] for tk in t[::10]])
        worst = max(worst, float(np.max(np.abs(log[::10, 13 + i] - e_lti))))
    return worst


def write_csv(path: Path, log: np.ndarray) -> None:
    """Write a log as CSV with a header of :data:`COLUMNS`.

    Parameters
    ----------
    path : pathlib.Path
        The file.
    log : ndarray, shape (K, 18)
        A log of :func:`simulate`.
    """
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(COLUMNS)
        w.writerows(np.round(log, 9).tolist())


def plot_case(path: Path, logs: dict[str, np.ndarray], case: Case) -> None:
    """Plot a figure like thesis Figs 3.8-3.15: position, errors, angles, inputs, 3-D load path.

    Parameters
    ----------
    path : pathlib.Path
        The image file.
    logs : dict of str to ndarray
        Logs of :func:`simulate` by controller kind.
    case : Case
        The case.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(15, 8))
    axes = [fig.add_subplot(2, 3, i) for i in range(1, 6)]
    ax3d = fig.add_subplot(2, 3, 6, projection="3d")
    styles = {"dea": "-", "geometric": "--"}
    for kind, log in logs.items():
        t = log[:, 0]
        ls = styles.get(kind, ":")
        for i, c in enumerate(("tab:red", "tab:green", "tab:blue")):
            axes[0].plot(t, log[:, 1 + i], ls, color=c, label=f"{kind} p{i + 1}")
            axes[1].plot(t, log[:, 13 + i], ls, color=c, label=f"{kind} e{i + 1}")
            axes[4].plot(t, log[:, 10 + i], ls, color=c, label=f"{kind} tau{i + 1}")
        for j, (name, c) in enumerate(zip(("alpha", "beta", "phi", "theta", "psi"),
                                          ("C0", "C1", "C2", "C3", "C4"))):
            axes[2].plot(t, np.degrees(log[:, 4 + j]), ls, color=c, label=f"{kind} {name}")
        axes[3].plot(t, log[:, 9], ls, color="k", label=f"{kind} ubar")
        ax3d.plot(log[:, 1], log[:, 2], -log[:, 3], ls, label=f"{kind} load")
    labels = ("load position p (m, NED)", "tracking error y - y_d (m)", "angles (deg)",
              "thrust ubar (N)", "torque tau (N m)")
    for ax, label in zip(axes, labels):
        ax.set_ylabel(label)
        ax.set_xlabel("t (s)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6, ncol=2)
    ax3d.set_xlabel("north (m)")
    ax3d.set_ylabel("east (m)")
    ax3d.set_zlabel("up (m)")
    ax3d.legend(fontsize=7)
    fig.suptitle(f"{case.name}: DEA (solid) vs geometric (dashed)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def summarize(kind: str, case: Case, log: np.ndarray, margins: dict[str, float]) -> str:
    """Summarize one run in the figures the thesis claims.

    Parameters
    ----------
    kind : str
        The controller kind.
    case : Case
        The case.
    log : ndarray, shape (K, 18)
        A log of :func:`simulate`.
    margins : dict of str to float
        The margins :func:`simulate` returned.

    Returns
    -------
    str
        The lines to print.
    """
    t = log[:, 0]
    lines = [f"{case.name} [{kind}]"]
    if not case.tracking and case.d_q is None:
        for axis, (ts, os_) in zip("xyz", axis_metrics(log)):
            lines.append(f"  {axis}: 10% settling {ts:.2f} s, overshoot {100 * os_:.1f} %")
    tail = t >= t[-1] - 5.0
    lines.append(f"  max |e| over the last 5 s: {np.max(np.abs(log[tail, 13:16])) * 1e3:.3g} mm"
                 f" (yaw {np.max(np.abs(log[tail, 16])):.2e} rad)")
    if case.d_q is not None:
        lines.append(f"  final alpha, beta = {log[-1, 4]:.2e}, {log[-1, 5]:.2e} rad; "
                     f"phi, theta = {log[-1, 6]:.4f}, {log[-1, 7]:.4f} rad")
    lines.append(f"  min thrust {margins['min_thrust']:.2f} N; degraded steps "
                 f"{int(log[:, -1].sum())}")
    if np.isfinite(margins["min_g_minus_xi1"]):
        lines.append(f"  margins (3.18): min|cos theta| {margins['min_cos_theta']:.3f}, "
                     f"min|cos beta| {margins['min_cos_beta']:.3f}, min|cos phi| "
                     f"{margins['min_cos_phi']:.3f}, min q.Re3 {margins['min_cable_thrust']:.3f},"
                     f" min(g - xi1) {margins['min_g_minus_xi1']:.2f} m/s^2")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    """Run ``sls reproduce``.

    Parameters
    ----------
    argv : list of str
        Command-line arguments.

    Returns
    -------
    int
        Exit status (0; bad arguments exit through the parser).
    """
    parser = ArgumentParser(prog="sls reproduce", description=__doc__.splitlines()[0])
    parser.add_argument("case", choices=[*CASES, "all"])
    parser.add_argument("--controller", choices=["dea", "dea-learned", "geometric", "both"],
                        default="both")
    parser.add_argument("--out", default="reproduce", help="output folder (default ./reproduce)")
    parser.add_argument("--airframe", help="airframe TOML (default: thesis Table 3.1)")
    parser.add_argument("--rate", type=float, default=500.0, help="controller rate, Hz")
    parser.add_argument("--duration", type=float, help="override the case's duration, s")
    parser.add_argument("--gains", choices=["spec", "lqr"], default="spec",
                        help="DEA gains: placed from the time-domain spec (default) or LQR")
    args = parser.parse_args(argv)
    if not args.rate > 0 or (args.duration is not None and not args.duration > 0):
        parser.error("--rate and --duration must be > 0")
    airframe = load_airframe(args.airframe)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    kinds = ["dea", "geometric"] if args.controller == "both" else [args.controller]
    names = list(CASES) if args.case == "all" else [args.case]
    t_all = time.perf_counter()
    for name in names:
        case = CASES[name]
        logs = {}
        for kind in kinds:
            t0 = time.perf_counter()
            log, margins = simulate(kind, case, airframe, args.rate, args.duration, args.gains)
            logs[kind] = log
            suffix = "" if kind == "dea" else f"-{kind}"
            write_csv(out / f"{name}{suffix}.csv", log)
            print(summarize(kind, case, log, margins))
            if kind == "dea":
                gains = case_gains(case, args.gains)
                if not case.tracking and case.d_q is None:
                    print(f"  max deviation from the designed LTI closed loop (3.15): "
                          f"{lti_deviation(log, gains, case.p0) * 1e3:.3f} mm")
                print("  gains:\n" + gains.describe())
            print(f"  ({time.perf_counter() - t0:.1f} s)")
        plot_case(out / f"{name}.png", logs, case)
    print(f"wrote {out}/ ({time.perf_counter() - t_all:.1f} s in total)")
    return 0
