"""``sls fly``: fly a load trajectory over MAVLink, by default against the embedded simulator.

Without ``--connect`` the command starts ``sls sim --lockstep`` (``python -m sim_bridge``) as a
separate process on loopback, on free UDP ports, and stops it at the end. The flight plan is
:meth:`offboard.flight.client.MavlinkClient.fly`: take-off until the load hangs settled, a
smooth transfer (:func:`offboard.control.trajectory.point_to_point`) from where the load is to the
trajectory's start, the trajectory, LAND, disarm.

Controllers: ``dea`` (:class:`offboard.control.tracking.DEAController`) and ``geometric``
(:class:`offboard.control.geometric.GeometricController`) map the thesis state to (ū, τ); the mixer
turns that into motor commands W̃ sent as SET_ACTUATOR_CONTROL_TARGET. ``cascaded`` is the stock PX4
way: the vehicle's position target a cable length above the load's reference, with velocity and
acceleration feed-forward, flown by the autopilot's own controller.

Output in DIR: ``flight.jsonl`` (:mod:`offboard.flight.log`), ``flight.tlog`` (every MAVLink
frame, :mod:`offboard.flight.tlog`), ``summary.json``, PNG plots
(:mod:`offboard.flight.plots`) and ``sim.log`` (the embedded simulator's messages).
"""

from __future__ import annotations

import contextlib
import ctypes
import gc
import importlib
import json
import math
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from airframe import Airframe, load_airframe
from mavwire.spin import lockstep_spin
from mixer.mixer import mixer_for
from offboard.cli.args import ArgumentParser
from offboard.control import trajectory as tr
from offboard.control.interface import Controller
from offboard.flight.client import (
    ActuatorOutput,
    FlightError,
    MavlinkClient,
    OutputStage,
    PositionTargetOutput,
    UdpLink,
    parse_url,
)
from offboard.flight.estimation import Estimate
from offboard.flight.log import FlightLog, read_log

TRANSIENT_S = 3.0  # s after the transfer (or step) excluded from the tracking figures
STEP_HOLD_S = 1.0  # setpoint: hold this long before the step
RAMP_S = 4.0  # figure-8 amplitude fade-in, s (half the thesis period)
SIM_START_S = 20.0  # wall clock allowed for the embedded simulator to answer


# --------------------------------------------------------------------------- reference plans
@dataclass(frozen=True)
class Plan:
    """What to fly once the load hangs at ``p0``: the load reference (from OFFBOARD entry)
    and from when on the tracking figures count (``metrics_from``, s)."""

    traj: tr.Trajectory
    metrics_from: float


def transfer_time(p0: np.ndarray, p1: np.ndarray) -> float:
    """Duration (s) of the smooth transfer between two load positions (m): 3 s plus 1.5 s/m."""
    return 3.0 + 1.5 * float(np.linalg.norm(np.asarray(p1) - np.asarray(p0)))


def make_plan(kind: str, target: Sequence[float] | None, duration: float, p0: np.ndarray,
              yaw: float) -> Plan:
    """The reference for ``--trajectory kind``, starting from load position ``p0`` (m, NED)
    and heading ``yaw`` (rad); ``duration`` s of the trajectory proper."""
    if kind == "figure8":
        c = np.asarray(tr.THESIS_CENTER, float)
        T = transfer_time(p0, c)
        traj = tr.chain([tr.point_to_point(p0, c, T, yaw, yaw),
                         tr.figure8(c, yaw=yaw, ramp=min(RAMP_S, duration), duration=duration)])
        return Plan(traj, T + TRANSIENT_S)
    if kind == "hold":
        return Plan(tr.hold(p0, yaw, duration), TRANSIENT_S)
    step = tr.setpoint(np.asarray(target, float), yaw, duration)
    traj = tr.chain([tr.hold(p0, yaw, STEP_HOLD_S), step], continuous=False)
    return Plan(traj, STEP_HOLD_S + TRANSIENT_S)


def start_point(kind: str, target: Sequence[float] | None) -> np.ndarray | None:
    """Where the load should hang after take-off (m, NED), or None: where it is."""
    if kind == "figure8":
        return np.asarray(tr.THESIS_CENTER, float)
    return None


# --------------------------------------------------------------------------- guidance
class Reference:
    """A trajectory served from blocks of samples on the control grid: at a time that is not
    in the current block, ``block`` samples from it on, ``step`` s apart (the control period),
    are evaluated in one pass (:func:`offboard.control.trajectory.sample`). A loop whose sample
    times are known ahead, as a lockstep one's, then pays for one numpy evaluation per block instead
    of one Python evaluation per step; a time within 1 ns of a grid time gets that time's value.
    ``step`` None: every time is evaluated on its own (and the latest one remembered)."""

    def __init__(self, traj: tr.Trajectory, step: float | None = None, block: int = 1000) -> None:
        self.traj = traj
        self.duration = traj.duration
        self.step = step
        self.block = block
        self._t0 = math.nan
        self._times: list[float] = []
        self._values = np.zeros((0, tr.N_OUT, tr.ORDER + 1))

    def __call__(self, t: float) -> np.ndarray:
        step = self.step
        if step is None:
            if t != self._t0:
                self._t0, self._values = t, self.traj(t)[None]
            return self._values[0]
        k = round((t - self._t0) / step) if t - self._t0 >= -0.5 * step else -1
        if not (0 <= k < len(self._times) and abs(self._times[k] - t) <= 1e-9):
            ts = t + step * np.arange(self.block)
            self._t0, self._times, self._values = t, ts.tolist(), tr.sample(self.traj, ts)
            k = 0
        return self._values[k]


def _distance(x: list[float], ref: list[float]) -> float:
    """Distance (m) of the load (x[:3]) from its reference position (ref[:3])."""
    return math.hypot(x[0] - ref[0], x[1] - ref[1], x[2] - ref[2])


class MotorGuidance:
    """A thesis-state controller → mixer → motor commands W̃ (see :class:`Guidance`)."""

    def __init__(self, make: Callable[[tr.Trajectory], Controller], plan: Callable[..., Plan],
                 airframe: Airframe, output: OutputStage) -> None:
        self._make, self._plan, self.airframe, self.output = make, plan, airframe, output
        self.mixer = mixer_for(airframe.rotors)
        self.plan: Plan | None = None
        self.duration = 0.0

    def start(self, est: Estimate) -> None:
        self.plan = self._plan(np.array(est.values[:3]), est.values[7])
        self.duration = float(self.plan.traj.duration)
        self.traj = Reference(self.plan.traj)
        self.ctrl = self._make(self.traj)
        self.traj.step = 1.0 / self.ctrl.rate_hz

    def prepare(self, tau: float) -> None:
        """Evaluate the reference at ``tau`` ahead of its step (in the controller's own form
        when it can take it ahead)."""
        prepare = getattr(self.ctrl, "prepare", None)
        if prepare is not None:
            prepare(tau)
        else:
            self.traj(tau)

    def step(self, tau: float, est: Estimate) -> list[float]:
        if tau <= 0.0:
            self.ctrl.reset(0.0, est.x)
        out = self.ctrl(tau, est.values)
        W, sat = self.mixer.commands(out.u)
        self._last = (tau, est, out, W, sat)
        return W

    def record(self) -> dict:
        tau, est, out, W, sat = self._last
        ref = self.traj(tau)[:, 0].tolist()
        return {"ref": ref, "err": _distance(est.values, ref), "u": out.u, "W": W, "sat": sat,
                "degraded": out.degraded or est.singular, "status": out.status}


class CascadedGuidance:
    """The stock way: a vehicle position target a cable length above the load's reference,
    velocity and acceleration feed-forward from its derivatives, yaw; PX4 flies it."""

    def __init__(self, plan: Callable[..., Plan], L: float, output: OutputStage) -> None:
        self._plan, self.L, self.output = plan, L, output
        self.plan: Plan | None = None
        self.duration = 0.0

    def start(self, est: Estimate) -> None:
        self.plan = self._plan(np.array(est.values[:3]), est.values[7])
        self.duration = float(self.plan.traj.duration)

    def prepare(self, tau: float) -> None:
        """Nothing to prepare: the autopilot's controller does the work."""

    def step(self, tau: float, est: Estimate) -> np.ndarray:
        r = self.plan.traj(tau)
        sp = np.concatenate([r[:3, 0] - [0.0, 0.0, self.L], r[:3, 1], r[:3, 2], r[3:, 0]])
        self._last = (r[:, 0].tolist(), est, sp)
        return sp

    def record(self) -> dict:
        ref, est, sp = self._last
        return {"ref": ref, "err": _distance(est.values, ref), "setpoint": sp, "sat": False,
                "degraded": bool(est.singular), "status": ""}


def controller_factory(name: str, airframe: Airframe,
                       rate_hz: float) -> Callable[[tr.Trajectory], Controller]:
    """A constructor ``make(trajectory)`` of the ``dea`` or ``geometric`` controller."""
    module, cls_name = {"dea": ("offboard.control.tracking", "DEAController"),
                        "geometric": ("offboard.control.geometric", "GeometricController")}[name]
    try:
        cls = getattr(importlib.import_module(module), cls_name)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"controller {name!r} is not available ({exc})") from None
    # Built now, before the flight: the first construction may derive and compile the law
    # (tens of seconds on a new machine), which must not stall the lockstep loop mid-flight.
    ctrl = cls(airframe.body, tr.hold((0.0, 0.0, 0.0)), rate_hz=rate_hz)

    def make(traj: tr.Trajectory) -> Controller:
        ctrl.trajectory = traj
        return ctrl

    return make


# --------------------------------------------------------------------------- summary
def summarize(records: list[dict], metrics_from: float) -> dict:
    """The flight's figures from its ``step`` records (see the module docstring of
    :mod:`offboard.flight.log`): tracking errors after ``metrics_from`` s of OFFBOARD, etc."""
    steps = [r for r in records if r["kind"] == "step" and r["phase"] == "offboard"]
    if not steps:
        return {"steps": 0}
    tau = np.array([r["tau"] for r in steps])
    err = np.array([np.nan if r["err"] is None else r["err"] for r in steps])
    win = err[tau >= metrics_from - 1e-9]
    thrust = [r["u"][0] for r in steps if r.get("u")]
    finite = all(all(v is not None for v in r["x"]) for r in steps)
    return {
        "steps": len(steps),
        "offboard_s": float(tau[-1]),
        "metrics_from_s": metrics_from,
        "rms_error_m": float(np.sqrt(np.mean(win**2))) if win.size else math.nan,
        "max_error_m": float(np.max(win)) if win.size else math.nan,
        "max_error_all_m": float(np.nanmax(err)),
        "max_cable_angle_deg": math.degrees(max(r["cable_angle"] for r in steps)),
        "saturated_pct": 100.0 * sum(r["sat"] for r in steps) / len(steps),
        "min_thrust_n": float(min(thrust)) if thrust else math.nan,
        "degraded_steps": sum(r["degraded"] for r in steps),
        "singular_steps": sum(r["singular"] for r in steps),
        "finite": finite and bool(np.all(np.isfinite(err))),
    }


def format_summary(s: dict) -> str:
    """The summary as a few lines of text (n/a where a figure does not apply)."""
    if not s.get("steps"):
        return "no OFFBOARD steps flown"

    def cm(v: float) -> str:
        return f"{100 * v:.2f} cm" if math.isfinite(v) else "n/a"

    thrust = f"{s['min_thrust_n']:.2f} N" if math.isfinite(s["min_thrust_n"]) else "n/a"
    if s["offboard_s"] < s["metrics_from_s"]:
        window = "none after the transient (OFFBOARD ended first)"
    else:
        window = f"RMS {cm(s['rms_error_m'])}, max {cm(s['max_error_m'])}"
    return (f"OFFBOARD {s['offboard_s']:.1f} s, {s['steps']} steps; from "
            f"{s['metrics_from_s']:.1f} s on: load error {window} "
            f"(whole OFFBOARD: max {cm(s['max_error_all_m'])})\n"
            f"max cable angle {s['max_cable_angle_deg']:.1f} deg, motor saturation "
            f"{s['saturated_pct']:.1f} % of steps, min thrust {thrust}, "
            f"degraded steps {s['degraded_steps']}, singular steps {s['singular_steps']}")


# --------------------------------------------------------------------------- processes
def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_sim(client_port: int, rate: float, lockstep: bool, airframe: str | None,
              log_path: Path) -> tuple[subprocess.Popen, int]:
    """Start ``sls sim`` on loopback sending to ``client_port``; (process, its bind port)."""
    port = _free_udp_port()
    cmd = [sys.executable, "-m", "sim_bridge", "--offboard-port", str(port),
           "--offboard-remote", str(client_port), "--no-gcs", "--rate", repr(rate)]
    if lockstep:
        cmd.append("--lockstep")
    if airframe:
        cmd += ["--airframe", airframe]
    with log_path.open("w") as err:
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=err, stderr=err,
                                preexec_fn=_die_with_parent if sys.platform == "linux" else None)
    return proc, port


def _die_with_parent() -> None:
    """In the simulator's process, before it starts: have the kernel send it SIGTERM when
    its parent dies (Linux ``PR_SET_PDEATHSIG``), so that a killed ``sls fly`` leaves none."""
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # 1: PR_SET_PDEATHSIG


class Signalled(BaseException):
    """SIGTERM or SIGHUP during a flight: hand over to LAND and stop, as for Ctrl-C."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _raise_signalled(signum: int, frame: object) -> None:
    raise Signalled(signum)




def stop_sim(proc: subprocess.Popen) -> None:
    """Stop the simulator (SIGTERM, then SIGKILL after 5 s)."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(5.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


# --------------------------------------------------------------------------- CLI
def build_parser() -> ArgumentParser:
    """The ``sls fly`` command line."""
    p = ArgumentParser(prog="sls fly", description="Fly a load trajectory over MAVLink "
                       "(default: against the embedded lockstep simulator).")
    p.add_argument("--trajectory", nargs="+", default=["figure8"], metavar="KIND",
                   help="figure8 (thesis 3.19 shape), hold, or setpoint X Y Z (m, NED; a step)")
    p.add_argument("--duration", type=float, default=20.0,
                   help="seconds of the trajectory after the transfer (default 20)")
    p.add_argument("--controller", choices=("dea", "geometric", "cascaded"), default="dea")
    p.add_argument("--connect", metavar="URL",
                   help="autopilot link, e.g. udpin://0.0.0.0:14540 (PX4 SITL); default: start "
                   "the embedded simulator")
    p.add_argument("--rate", type=float, default=250.0, help="control rate, Hz (default 250)")
    p.add_argument("--realtime", action="store_true",
                   help="embedded simulator in real time instead of lockstep")
    p.add_argument("--out", metavar="DIR", help="output folder (default runs/<timestamp>)")
    p.add_argument("--airframe", metavar="FILE", help="airframe TOML (default Table 3.1)")
    p.add_argument("--no-plots", action="store_true", help="write no PNG plots")
    return p


def _parse(argv: Sequence[str]) -> tuple[object, str, list[float] | None]:
    p = build_parser()
    ns = p.parse_args(list(argv))
    kind, *rest = ns.trajectory
    target = None
    if kind not in ("figure8", "hold", "setpoint"):
        p.error(f"--trajectory: unknown kind {kind!r} (figure8, hold, setpoint X Y Z)")
    if kind == "setpoint":
        try:
            target = [float(v) for v in rest]
        except ValueError:
            p.error(f"--trajectory setpoint needs 3 numbers, got {rest}")
        if len(target) != 3 or not all(math.isfinite(v) for v in target):
            p.error(f"--trajectory setpoint needs 3 finite numbers X Y Z, got {rest}")
        if target[2] > -0.5:
            p.error(f"--trajectory setpoint: Z = {target[2]} m (NED) is not 0.5 m above ground")
    elif rest:
        p.error(f"--trajectory {kind} takes no values, got {rest}")
    if not (math.isfinite(ns.duration) and 0.0 < ns.duration <= 3600.0):
        p.error(f"--duration must be in (0, 3600] s, got {ns.duration}")
    if not 10.0 <= ns.rate <= 1000.0:
        p.error(f"--rate must be in [10, 1000] Hz, got {ns.rate}")
    if ns.connect:
        try:
            parse_url(ns.connect)
        except ValueError as exc:
            p.error(str(exc))
    return ns, kind, target


class _Progress:
    """The live progress line (stderr, \\r, at most 10 updates per wall-clock second)."""

    def __init__(self) -> None:
        self._last = 0.0
        self.shown = False

    def __call__(self, t: float, mode: str, rec: dict) -> None:
        now = time.monotonic()
        if now - self._last < 0.1:
            return
        self._last = now
        thrust = f"{rec['u'][0]:6.2f} N" if "u" in rec else "   n/a"
        sys.stderr.write(f"\rt {t:7.2f} s  {mode:<9} load error {100 * rec['err']:6.2f} cm  "
                         f"thrust {thrust}")
        sys.stderr.flush()
        self.shown = True


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``sls fly``: 0 after a complete flight, 1 after an abort, 2 bad input."""
    ns, kind, target = _parse(sys.argv[1:] if argv is None else argv)
    airframe = load_airframe(ns.airframe)
    out = Path(ns.out or Path("runs") / time.strftime("%Y%m%d-%H%M%S"))
    out.mkdir(parents=True, exist_ok=True)
    make = None if ns.controller == "cascaded" else controller_factory(ns.controller, airframe,
                                                                       ns.rate)
    if ns.controller == "dea":
        from offboard.control.tracking import spec_gains

        print("DEA gains, closed-loop poles of the error dynamics (3.15):\n"
              + spec_gains().describe())
    if ns.connect:
        link, proc = UdpLink.from_url(ns.connect), None
    else:
        link = UdpLink(("127.0.0.1", 0), None)
        proc, port = start_sim(link.port, ns.rate, not ns.realtime, ns.airframe,
                               out / "sim.log")
        link.remote = ("127.0.0.1", port)
        link.spin_s = lockstep_spin(not ns.realtime)
    log = FlightLog(out / "flight.jsonl")
    L = airframe.body.L
    log.write("header", math.nan, format="sls-flight-log/1", controller=ns.controller,
              trajectory=kind, target=target, duration=ns.duration, rate_hz=ns.rate,
              cable_length=L, airframe=airframe.name, connect=ns.connect,
              sim_pid=proc.pid if proc else None, argv=list(argv or sys.argv[1:]))
    client = MavlinkClient(link, log, L, ns.rate)
    plan_of = lambda p0, yaw: make_plan(kind, target, ns.duration, p0, yaw)  # noqa: E731
    if make is None:
        guidance = CascadedGuidance(plan_of, L, PositionTargetOutput(client))
    else:
        guidance = MotorGuidance(make, plan_of, airframe, ActuatorOutput(client))
    progress = _Progress()
    status = 0
    for signum in (signal.SIGTERM, signal.SIGHUP):  # as Ctrl-C: land, stop the simulator, report
        signal.signal(signum, _raise_signalled)
    # everything built so far lives for the whole flight: keep it out of the garbage
    # collector's scans, which would otherwise stall the control loop now and then
    gc.freeze()

    def sim_running() -> None:
        if proc is not None and proc.poll() is not None:
            raise FlightError(_sim_exit(proc, out / "sim.log"))

    try:
        client.connect(SIM_START_S, sim_running)
        start = start_point(kind, target)
        home = client.tel.home
        load_z = float(start[2]) if start is not None else float(home[2]) - 1.5
        client.fly(guidance, takeoff_rel_alt=float(home[2]) - load_z + L, progress=progress)
    except Exception as exc:  # noqa: BLE001 - whatever fails in flight, hand over to LAND
        status = 1
        if not isinstance(exc, FlightError):
            exc = FlightError(f"{type(exc).__name__}: {exc}")
        if progress.shown:
            sys.stderr.write("\n")
        print(f"sls fly: aborted: {exc}", file=sys.stderr)
        if proc is not None and proc.poll() is not None and not str(exc).startswith("the sim"):
            print(f"sls fly: {_sim_exit(proc, out / 'sim.log')}", file=sys.stderr)
        if client.tel.sysid and client.abort(str(exc)):
            print("sls fly: the autopilot landed and disarmed", file=sys.stderr)
    except (KeyboardInterrupt, Signalled) as exc:
        signum = exc.signum if isinstance(exc, Signalled) else signal.SIGINT
        status = 128 + signum
        if progress.shown:
            sys.stderr.write("\n")
        name = signal.Signals(signum).name
        print(f"sls fly: stopped by {name}", file=sys.stderr)
        if client.tel.sysid and client.abort("interrupted" if signum == signal.SIGINT else name):
            print("sls fly: the autopilot landed and disarmed", file=sys.stderr)
    finally:
        for signum in (signal.SIGTERM, signal.SIGHUP):
            signal.signal(signum, signal.SIG_DFL)
        if proc is not None:
            stop_sim(proc)
        link.close()
    if progress.shown and status == 0:
        sys.stderr.write("\n")
    try:
        return _report(out, log, guidance, status, ns.no_plots)
    finally:
        log.close()


def _sim_exit(proc: subprocess.Popen, log_path: Path) -> str:
    """How the embedded simulator ended: its exit status and the last line it wrote."""
    lines = log_path.read_text(errors="replace").strip().splitlines()
    return f"the simulator exited ({proc.returncode})" + (f": {lines[-1]}" if lines else "")


def _report(out: Path, log: FlightLog, guidance: MotorGuidance | CascadedGuidance,
            status: int, no_plots: bool) -> int:
    log.flush()
    records = read_log(log.path)
    metrics_from = guidance.plan.metrics_from if guidance.plan else 0.0
    summary = summarize(records, metrics_from)
    summary["status"] = status
    summary["complete"] = any(r["kind"] == "event" and r["text"] == "phase done"
                              for r in records)
    log.write("summary", records[-1]["t"] if records else math.nan, **summary)
    written = read_log(log.path)[-1]  # as logged: strict JSON, non-finite figures as null
    (out / "summary.json").write_text(json.dumps(written, indent=1) + "\n")
    print(format_summary(summary))
    if not no_plots:
        from offboard.flight.plots import plot_flight

        for path in plot_flight(records, log.tlog.path, out):
            print(f"wrote {path}")
    print(f"log: {out / 'flight.jsonl'}, MAVLink frames: {log.tlog.path}")
    return status
