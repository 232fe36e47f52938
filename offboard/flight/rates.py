"""The rate-level output stage: a thesis-state law's (ū, τ) flown as PX4 body rates and
collective thrust (SET_ATTITUDE_TARGET), the lowest level a current PX4 takes over MAVLink.

The law asks for a thrust ū (N) and a torque τ (N·m). PX4 takes a normalized collective thrust
t and a body-rate setpoint ω_sp, and its own rate controller (``mc_rate_control``) turns
ω_sp − ω into a normalized torque, which its control allocation and thrust model turn into
motor commands. This stage inverts that chain, as far as it is known from the autopilot's
parameters (:data:`RATE_PARAMS`, read at connection):

**Thrust.** PX4's normalized collective thrust t is each rotor's relative command before the
thrust model; PX4 maps it to the motor command x by ``t = f x² + (1 − f) x``, f =
``THR_MDL_FAC``. The rotor gives K_u x² (the airframe's calibrated model, K_u W̃²), so
ū = n K_u x², x = √(ū / (n K_u)) and t = f x² + (1 − f) x (:class:`ThrustModel`). PX4's
default f = 0 makes t = x (at hover of this airframe 0.735, PX4's measured hover thrust;
MPC_THR_HOVER is not used in this mode). An autopilot without THR_MDL_FAC (the emulated one)
takes thrust linear in newtons: f = 1, t = ū / (n K_u).

**Torque to body rate.** PX4's rate loop gives the normalized torque
τ_n = P ∘ (ω_sp − ω) + I_int − D ∘ ω̇ + FF ∘ ω_sp (gains ``MC_*RATE_P/I/D/FF`` times
``MC_*RATE_K``; I_int its integrator), and the allocation turns τ_n into the physical torque
G τ_n, G (3, 3) N·m (:class:`RateLoop`: PX4's pseudo-inverse of its ``CA_ROTORn_*`` geometry,
normalized as PX4 normalizes it, applied to this airframe's rotors at the commanded thrust).
Asking that this torque be the law's τ gives

    ω_sp = (G⁻¹ τ + D ∘ ω̇_d − I_int + P ∘ ω) / (P + FF),   ω̇_d = J⁻¹ (τ − ω × J ω),

with ω̇_d the law's own prediction of the angular acceleration. Without D, FF, integrator and
coupling this is ω_sp = ω + T_r J⁻¹ τ with T_r = J / (P G) the time constant of PX4's rate loop
on this vehicle: **the angular velocity the law's torque produces one rate-loop time constant
ahead** (for this airframe on PX4's stock gains 48 ms roll, 34 ms pitch, 0.48 s yaw). The rate
loop, driven by that error, then delivers the law's torque at once; the law sees the vehicle it
was designed for. Predicting only one control period ahead, ω + J⁻¹(τ − ω×Jω)·dt, would ask PX4
for dt / T_r of the torque (8 % at 250 Hz), since PX4's P gain, not the law, sets the torque a
rate error makes. The client runs a copy of PX4's integrator (same gains, limit and
error-dependent factor) on the rate errors it commands, so that the integrator, which would
otherwise integrate the deliberate error into a torque of its own, is cancelled.

**What it loses against torque-level control.** PX4's rate controller sits between the law and
the motors: (a) the torque is right only as far as the model of PX4's loop is (gains, allocation,
thrust model, the vehicle's rotor constants and inertia; an error there is a torque error the
law's integral action must absorb); (b) PX4 acts on its own, newer, filtered ω, while ω_sp is
built on the client's older sample (a lag of up to one telemetry period, 8 ms against PX4's
125 Hz ODOMETRY), and its D term on a filtered ω̇; (c) PX4's integrator starts from wherever its
own flight left it; (d) saturation and desaturation are PX4's (airmode, yaw given up first), not
the mixer's of :mod:`mixer`; (e) PX4 1.17 and later low-pass the yaw torque
(``MC_YAW_TQ_CUTOFF``, 2 Hz), a lag of 80 ms the model does not invert (``sls fly --px4`` sets
it to 0). The torque-level path a current PX4 offers exists only over uXRCE-DDS
(docs/px4-sitl.md, "Output stages and PX4 versions").
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from airframe import Airframe
from mavwire.px4 import AUTOPILOT_COMPID
from mixer.mixer import effectiveness_matrix
from offboard.flight.client import FlightError
from offboard.flight.estimation import Estimate
from offboard.flight.guidance import MotorGuidance
from offboard.flight.link import mavlink

if TYPE_CHECKING:
    from offboard.flight.client import MavlinkClient

_AXES = ("ROLL", "PITCH", "YAW")
_INT_LIM = ("MC_RR_INT_LIM", "MC_PR_INT_LIM", "MC_YR_INT_LIM")
MAX_ROTORS = 8
#: The autopilot parameters the stage reads (those an autopilot does not have take PX4's
#: defaults, see :meth:`RateLoop.from_params`).
RATE_PARAMS: tuple[str, ...] = (
    ("THR_MDL_FAC", "CA_ROTOR_COUNT", *_INT_LIM)
    + tuple(f"MC_{a}RATE_{g}" for a in _AXES for g in ("P", "I", "D", "FF", "K"))
    + tuple(f"CA_ROTOR{i}_{k}" for i in range(MAX_ROTORS) for k in ("PX", "PY", "KM", "CT"))
)
#: PX4's defaults (mc_rate_control, control_allocator parameter files) of gains a PX4 reports
#: but an autopilot without them may leave out.
PX4_DEFAULTS: dict[str, float] = {
    "MC_ROLLRATE_FF": 0.0, "MC_PITCHRATE_FF": 0.0, "MC_YAWRATE_FF": 0.0,
    "MC_ROLLRATE_K": 1.0, "MC_PITCHRATE_K": 1.0, "MC_YAWRATE_K": 1.0,
    "MC_ROLLRATE_P": 0.15, "MC_PITCHRATE_P": 0.15, "MC_YAWRATE_P": 0.2,
    "MC_ROLLRATE_I": 0.2, "MC_PITCHRATE_I": 0.2, "MC_YAWRATE_I": 0.1,
    "MC_ROLLRATE_D": 0.003, "MC_PITCHRATE_D": 0.003, "MC_YAWRATE_D": 0.0,
    "MC_RR_INT_LIM": 0.3, "MC_PR_INT_LIM": 0.3, "MC_YR_INT_LIM": 0.3,
}
I_FACTOR_RATE = math.radians(400.0)  # PX4: the integrator's gain falls as 1 − (e / this)²
MAX_RATE = 20.0  # rad/s: a body-rate setpoint beyond this is refused (PX4 flies ≤ 3.8 rad/s)
PARAM_TIMEOUT_S = 3.0  # wall s for the parameters to come
_ROUNDING = 1e-6
_IGNORE_ATTITUDE = mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
_IDENTITY_Q = (1.0, 0.0, 0.0, 0.0)  # ignored (type_mask), but a valid quaternion


@dataclass(frozen=True)
class ThrustModel:
    """PX4's collective thrust normalization for a rotor set K_u W̃² (module docstring).

    Parameters
    ----------
    k_u : float
        Thrust of one rotor at command 1, N.
    rotors : int
        Number of rotors.
    thr_mdl_fac : float
        PX4's THR_MDL_FAC f in [0, 1].
    """

    k_u: float
    rotors: int
    thr_mdl_fac: float

    def command(self, thrust: float) -> float:
        """The motor command x of each rotor for a collective thrust, equal shares.

        Parameters
        ----------
        thrust : float
            ū, N.

        Returns
        -------
        float
            x = √(ū / (n K_u)) (above 1 when ū is beyond the rotors; 0 for ū ≤ 0).
        """
        return math.sqrt(max(thrust, 0.0) / (self.rotors * self.k_u))

    def normalized(self, thrust: float) -> float:
        """PX4's normalized collective thrust t for a collective thrust.

        Parameters
        ----------
        thrust : float
            ū, N.

        Returns
        -------
        float
            t = f x² + (1 − f) x, not clipped.
        """
        x = self.command(thrust)
        f = self.thr_mdl_fac
        return f * x * x + (1.0 - f) * x

    def slope(self, x: float) -> float:
        """d(x²)/dt at motor command x: how a rotor's relative thrust (W̃², thrust / K_u) grows
        with PX4's relative command t there.

        Parameters
        ----------
        x : float
            Motor command.

        Returns
        -------
        float
            2 x / (1 − f + 2 f x).
        """
        f = self.thr_mdl_fac
        return 2.0 * x / max(1.0 - f + 2.0 * f * x, 1e-6)


@dataclass(frozen=True)
class RateLoop:
    """The autopilot's rate controller and torque allocation as the client models them.

    Parameters
    ----------
    p, i, d, ff : ndarray (3,)
        Rate-loop gains per body axis (roll, pitch, yaw), normalized torque per rad/s (``i``:
        per rad; ``d``: per rad/s²), ``MC_*RATE_K`` applied.
    int_lim : ndarray (3,)
        The integrator's limit, normalized torque.
    allocation : ndarray (n, 3)
        Each rotor's relative command t per unit of normalized torque on each axis.
    torque_map : ndarray (3, n)
        The airframe's torque (N·m) per rotor relative thrust W̃² (:func:`mixer.mixer.
        effectiveness_matrix` rows τ1..τ3).
    thrust : ThrustModel
        The thrust normalization (also sets how t becomes W̃²).
    """

    p: np.ndarray
    i: np.ndarray
    d: np.ndarray
    ff: np.ndarray
    int_lim: np.ndarray
    allocation: np.ndarray
    torque_map: np.ndarray
    thrust: ThrustModel

    @classmethod
    def from_params(cls, params: Mapping[str, float], airframe: Airframe) -> RateLoop:
        """The model from the autopilot's parameters.

        A PX4 reports ``CA_ROTOR_COUNT`` and its rotor geometry ``CA_ROTORn_PX/PY/KM/CT``:
        the allocation is PX4's (moment CT (r × a) − CT KM a, thrust CT a, a = (0, 0, −1);
        the pseudo-inverse; roll and pitch columns divided by the larger of
        √(‖col‖² / (k / 2)), k the rotors that act, yaw by its largest entry, thrust by its
        mean magnitude), and THR_MDL_FAC its thrust model. An autopilot without them (the
        emulated one) normalizes as it documents: torque ±1 on an axis is the airframe's full
        differential authority there, thrust 1 all motors at full command, linear in newtons.
        Gains it leaves out take :data:`PX4_DEFAULTS`.

        Parameters
        ----------
        params : mapping of str to float
            What the autopilot answered (:func:`read_params`).
        airframe : Airframe
            The vehicle (its rotors: K_u, K_τ, geometry).

        Returns
        -------
        RateLoop
            The model.

        Raises
        ------
        ValueError
            When the parameters describe no usable allocation for this airframe.
        """
        get = {**PX4_DEFAULTS, **params}.get
        k = np.array([get(f"MC_{a}RATE_K") for a in _AXES], float)
        p, i, d = (k * np.array([get(f"MC_{a}RATE_{g}") for a in _AXES], float)
                   for g in ("P", "I", "D"))
        ff = np.array([get(f"MC_{a}RATE_FF") for a in _AXES], float)  # not scaled by K
        lim = np.array([get(n) for n in _INT_LIM], float)
        B = effectiveness_matrix(airframe.rotors)
        n = B.shape[1]
        if "CA_ROTOR_COUNT" in params:
            count = int(params["CA_ROTOR_COUNT"])
            if count != n:
                raise ValueError(f"the autopilot allocates {count} rotors, the airframe has {n}")
            allocation = px4_allocation([(get(f"CA_ROTOR{r}_PX", 0.0), get(f"CA_ROTOR{r}_PY", 0.0),
                                          get(f"CA_ROTOR{r}_KM", 0.05), get(f"CA_ROTOR{r}_CT", 6.5))
                                         for r in range(n)])
            f = float(get("THR_MDL_FAC", 0.0))
        else:
            authority = np.clip(B[1:], 0.0, None).sum(axis=1)  # N·m at torque 1
            allocation = np.linalg.inv(B)[:, 1:] * authority
            f = 1.0
        if not (0.0 <= f <= 1.0 and np.all(np.isfinite(allocation))):
            raise ValueError(f"no usable thrust model or allocation (THR_MDL_FAC {f})")
        loop = cls(p, i, d, ff, lim, allocation, B[1:], ThrustModel(airframe.rotors.k_u, n, f))
        if not p.min() > 0 or abs(np.linalg.det(loop.torque_gain(0.5))) < 1e-12:
            raise ValueError("the autopilot's rate loop has no authority on some axis")
        return loop

    def torque_gain(self, x: float) -> np.ndarray:
        """G: the physical torque per unit of normalized torque at motor command x.

        Parameters
        ----------
        x : float
            The rotors' common motor command.

        Returns
        -------
        ndarray (3, 3)
            N·m per normalized torque, body FRD.
        """
        return self.thrust.slope(x) * (self.torque_map @ self.allocation)


def px4_allocation(rotors: Sequence[tuple[float, float, float, float]]) -> np.ndarray:
    """PX4's normalized allocation of torque to rotors (``ControlAllocationPseudoInverse``
    with roll, pitch and yaw normalized, as for a multicopter).

    Parameters
    ----------
    rotors : sequence of (px, py, km, ct)
        Each rotor's position (m, FRD), moment ratio and thrust coefficient, in PX4's order.

    Returns
    -------
    ndarray (n, 3)
        Each rotor's relative command per unit of normalized roll, pitch and yaw torque.
    """
    axis = np.array([0.0, 0.0, -1.0])
    E = np.zeros((6, len(rotors)))
    for j, (px, py, km, ct) in enumerate(rotors):
        E[:3, j] = ct * np.cross([px, py, 0.0], axis) - ct * km * axis
        E[3:, j] = ct * axis
    mix = np.linalg.pinv(E)

    def rp_scale(col: np.ndarray) -> float:
        acting = int(np.sum(np.abs(col) > 1e-3))
        return math.sqrt(float(col @ col) / (acting / 2.0)) if acting else 1.0

    rp = max(rp_scale(mix[:, 0]), rp_scale(mix[:, 1]))
    yaw = float(mix[:, 2].max())
    return mix[:, :3] / np.array([rp, rp, yaw if yaw > 0 else 1.0])


class RateStage:
    """(ū, τ) → (t, ω_sp) by the model of the autopilot's loop, with the copy of its integrator
    (module docstring).

    Parameters
    ----------
    airframe : Airframe
        The vehicle (its inertia J).
    loop : RateLoop
        The autopilot's rate loop.
    """

    def __init__(self, airframe: Airframe, loop: RateLoop) -> None:
        self.J = np.array(airframe.body.J, float)
        self.loop = loop
        self.integral = np.zeros(3)
        self._last_t = math.nan

    def reset(self) -> None:
        """Forget the integrator copy (the autopilot's own loop is in charge)."""
        self.integral = np.zeros(3)
        self._last_t = math.nan

    def command(self, u: Sequence[float], omega: Sequence[float], t: float,
                integrate: bool) -> tuple[list[float], bool]:
        """The command for the law's input.

        Parameters
        ----------
        u : sequence of 4 floats
            [ū (N), τ1, τ2, τ3 (N·m)].
        omega : sequence of 3 floats
            The measured body rates, rad/s.
        t : float
            Autopilot time of the step, s (the integrator copy's clock).
        integrate : bool
            Whether the autopilot flies this command (OFFBOARD): then the integrator copy
            runs; otherwise it is reset.

        Returns
        -------
        command : list of 4 floats
            [t (normalized collective thrust, clipped to [0, 1]), ω_sp (3, rad/s)].
        saturated : bool
            The thrust was clipped.
        """
        loop = self.loop
        thrust_n = loop.thrust.normalized(float(u[0]))
        x = loop.thrust.command(float(u[0]))
        tau = np.asarray(u[1:4], float)
        w = np.asarray(omega, float)
        J = self.J
        wdot = (tau - np.cross(w, J * w)) / J  # the law's angular acceleration
        want = np.linalg.solve(loop.torque_gain(max(x, 0.05)), tau)  # normalized torque
        w_sp = (want + loop.d * wdot - self.integral + loop.p * w) / (loop.p + loop.ff)
        if integrate:
            dt = t - self._last_t if math.isfinite(self._last_t) else 0.0
            err = w_sp - w
            factor = np.clip(1.0 - (err / I_FACTOR_RATE) ** 2, 0.0, None)
            self.integral = np.clip(self.integral + factor * loop.i * err * max(dt, 0.0),
                                    -loop.int_lim, loop.int_lim)
            self._last_t = t
        else:
            self.reset()
        sat = not 0.0 <= thrust_n <= 1.0
        return [min(max(thrust_n, 0.0), 1.0), *w_sp.tolist()], sat


class RateOutput:
    """Collective thrust and body rates → SET_ATTITUDE_TARGET (attitude ignored), what a PX4
    ≥ 1.14 flies in OFFBOARD; the emulated autopilot flies it the same way.

    Non-finite commands, a thrust outside [0, 1] beyond rounding and body rates beyond
    :data:`MAX_RATE` are refused (:class:`FlightError`).

    Parameters
    ----------
    client : MavlinkClient
        The link, clock and target system the commands go out with.
    tick : bool
        Follow each command with the client's keep-alive, for a lockstep emulator, whose clock
        only its tick messages move (SET_ATTITUDE_TARGET is none); never against a PX4.
    """

    name = "SET_ATTITUDE_TARGET"

    def __init__(self, client: MavlinkClient, tick: bool = False) -> None:
        self.client = client
        self.tick = tick

    def send(self, command: Sequence[float] | np.ndarray) -> None:
        """Send one command.

        Parameters
        ----------
        command : sequence of 4 floats
            [t, p, q, r]: normalized collective thrust in [0, 1]; FRD body rates, rad/s.

        Raises
        ------
        FlightError
            When the command is not finite or out of range.
        """
        try:
            thrust, *rates = (float(v) for v in command)
            ok = (len(rates) == 3 and math.isfinite(thrust + sum(rates))
                  and -_ROUNDING <= thrust <= 1 + _ROUNDING
                  and max(map(abs, rates)) <= MAX_RATE)
        except (TypeError, ValueError):  # not 4 numbers
            ok = False
        if not ok:
            raise FlightError(f"refusing to send the rate command {list(command)}")
        c = self.client
        c.link.send(mavlink.MAVLink_set_attitude_target_message(
            int(c.time_usec() // 1000) & 0xFFFFFFFF, c.target_system, AUTOPILOT_COMPID,
            _IGNORE_ATTITUDE, _IDENTITY_Q, *rates, min(max(thrust, 0.0), 1.0)))
        if self.tick:
            c.keepalive()


class RateGuidance(MotorGuidance):
    """A thesis-state controller → (ū, τ) → :class:`RateStage` → :class:`RateOutput`.

    Parameters
    ----------
    make, plan, airframe
        As for :class:`offboard.flight.guidance.MotorGuidance`.
    output : RateOutput
        Where (t, ω_sp) goes.

    Notes
    -----
    :meth:`configure` must give it the autopilot's rate loop before the first step.
    """

    def __init__(self, make, plan, airframe: Airframe, output: RateOutput) -> None:
        super().__init__(make, plan, airframe, output)
        self.stage: RateStage | None = None

    def configure(self, loop: RateLoop) -> None:
        """Take the model of the autopilot's rate loop.

        Parameters
        ----------
        loop : RateLoop
            From :meth:`RateLoop.from_params`.
        """
        self.stage = RateStage(self.airframe, loop)

    def step(self, tau: float, est: Estimate) -> list[float]:
        """See :meth:`offboard.flight.guidance.Guidance.step`; the command is [t, ω_sp]."""
        if self.stage is None:
            raise FlightError("the rate stage has no model of the autopilot's rate loop")
        if tau <= 0.0:
            self.ctrl.reset(0.0, est.x)
        out = self.ctrl(tau, est.values)
        cmd, sat = self.stage.command(out.u, est.values[13:16], tau, tau > 0.0)
        self._last = (tau, est, out, cmd, sat)
        return cmd

    def record(self) -> dict:
        """See :meth:`offboard.flight.guidance.Guidance.record`; also ``u``, ``rate_sp``
        (t, ω_sp), ``sat``, ``degraded``, ``status``."""
        tau, est, out, cmd, sat = self._last
        ref = self.traj(tau)[:, 0].tolist()
        err = math.dist(est.values[:3], ref[:3])
        return {"ref": ref, "err": err, "u": out.u, "rate_sp": cmd, "sat": sat,
                "degraded": out.degraded or est.singular, "status": out.status}


def read_params(client: MavlinkClient, names: Iterable[str],
                timeout: float = PARAM_TIMEOUT_S) -> dict[str, float]:
    """Read parameters from the autopilot (PARAM_REQUEST_READ by name, repeated for the
    missing ones); what it does not have is left out.

    Parameters
    ----------
    client : MavlinkClient
        Connected (its target system known); what else arrives meanwhile goes to its
        telemetry.
    names : iterable of str
        Parameter names.
    timeout : float
        Wall-clock seconds in all.

    Returns
    -------
    dict of str to float
        The values that came (an INT32 parameter as its integer value).
    """
    wanted = list(dict.fromkeys(names))
    got: dict[str, float] = {}
    deadline = time.monotonic() + timeout
    tries = 0
    while time.monotonic() < deadline and len(got) < len(wanted) and tries < 3:
        tries += 1
        for name in wanted:
            if name not in got:
                client.send(mavlink.MAVLink_param_request_read_message(
                    client.target_system, AUTOPILOT_COMPID, name.encode(), -1))
        quiet = time.monotonic() + min(0.5, max(0.0, deadline - time.monotonic()))
        while time.monotonic() < quiet and len(got) < len(wanted):
            for m in client.link.receive(0.02):
                if m.get_type() == "PARAM_VALUE" and m.get_srcSystem() == client.target_system:
                    name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode()
                    name = name.split("\x00", 1)[0]
                    if name in wanted:
                        got[name] = _param_number(m)
                        quiet = time.monotonic() + 0.3
                else:
                    client.tel.update(m)
    return got


def set_param(client: MavlinkClient, name: str, value: float,
              timeout: float = PARAM_TIMEOUT_S) -> None:
    """Set a REAL32 parameter of the autopilot (PARAM_SET) and check it took the value.

    Parameters
    ----------
    client : MavlinkClient
        Connected.
    name : str
        Parameter name.
    value : float
        New value.
    timeout : float
        Wall-clock seconds for the check.

    Raises
    ------
    FlightError
        When the autopilot does not report the new value.
    """
    client.send(mavlink.MAVLink_param_set_message(
        client.target_system, AUTOPILOT_COMPID, name.encode(), float(value),
        mavlink.MAV_PARAM_TYPE_REAL32), param=name, value=float(value))
    got = read_params(client, [name], timeout).get(name)
    if got is None or abs(got - value) > 1e-6 * max(1.0, abs(value)):
        raise FlightError(f"the autopilot did not take {name} = {value:g} (it reports {got})")


def _param_number(m: mavlink.MAVLink_param_value_message) -> float:
    """A PARAM_VALUE's value: PX4 sends integers bit for bit in the float (as QGroundControl
    reads them)."""
    if m.param_type in (mavlink.MAV_PARAM_TYPE_INT32, mavlink.MAV_PARAM_TYPE_UINT32,
                        mavlink.MAV_PARAM_TYPE_INT8, mavlink.MAV_PARAM_TYPE_UINT8,
                        mavlink.MAV_PARAM_TYPE_INT16, mavlink.MAV_PARAM_TYPE_UINT16):
        return float(np.frombuffer(np.float32(m.param_value).tobytes(), dtype=np.int32)[0])
    return float(m.param_value)
