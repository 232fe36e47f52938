"""The simulated slung-load vehicle: a hybrid taut/slack cable plant with ground contact.

:class:`SlungLoadPlant` integrates the Newton–Euler equations of :mod:`sim_bridge.rigid_body`
with fixed-step RK4 at the physics rate (1 kHz by default). Between steps it handles the hybrid
events: the cable releases when its tension would turn compressive and tightens, with an
inelastic jerk, when the bodies separate to the cable length; the vehicle lands on its legs and
takes off when its thrust wins; the load lands on and lifts off the ground. The equations and the
event rules are written out in ``docs/physics.md``.

The plant knows nothing of the controller: its state is reported in the thesis' coordinates by
:meth:`SlungLoadPlant.thesis_state`, and :func:`thesis_xdot` maps its accelerations to them so
that the controller's model can be checked against it.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from airframe import Airframe, Body, load_airframe
from sim_bridge import frames
from sim_bridge.rigid_body import (
    BODY_RATES,
    LOAD_POSITION,
    LOAD_VELOCITY,
    QUATERNION,
    STATE_SIZE,
    VEHICLE_POSITION,
    VEHICLE_VELOCITY,
    CompiledTautStep,
    Constants,
    chain_length,
    compiled_taut_function,
    derivative,
    normalize_quaternion,
    project_onto_cable,
    rk4_step,
)

_PB, _VB, _QUAT, _OMEGA, _P, _V = (
    VEHICLE_POSITION, VEHICLE_VELOCITY, QUATERNION, BODY_RATES, LOAD_POSITION, LOAD_VELOCITY)


@dataclass(frozen=True)
class PlantState:
    """A snapshot of the plant (SI units, NED world, FRD body).

    Attributes
    ----------
    t : float
        Simulated time, s.
    vehicle_position : ndarray, shape (3,)
        Vehicle centre of mass, m, NED.
    vehicle_velocity : ndarray, shape (3,)
        Vehicle velocity, m/s, NED.
    quaternion : ndarray, shape (4,)
        Attitude ``(w, x, y, z)``, body FRD to NED.
    body_rates : ndarray, shape (3,)
        Body rates, rad/s, FRD.
    load_position : ndarray, shape (3,)
        Load position, m, NED.
    load_velocity : ndarray, shape (3,)
        Load velocity, m/s, NED.
    motors : ndarray, shape (4,)
        Normalized motor commands after the motor lag, in [0, 1], PX4 quad-X order.
    cable_taut : bool
        The cable is taut (the distance constraint is active).
    vehicle_landed : bool
        The vehicle stands on its legs.
    load_grounded : bool
        The load rests on the ground.
    tension : float
        Cable tension, N (0 when slack).
    """

    t: float  # simulated time, s
    vehicle_position: np.ndarray  # (3,) m
    vehicle_velocity: np.ndarray  # (3,) m/s
    quaternion: np.ndarray  # (4,) (w, x, y, z), body -> NED
    body_rates: np.ndarray  # (3,) rad/s, FRD
    load_position: np.ndarray  # (3,) m
    load_velocity: np.ndarray  # (3,) m/s
    motors: np.ndarray  # (4,) lagged normalized motor commands in [0, 1]
    cable_taut: bool
    vehicle_landed: bool
    load_grounded: bool
    tension: float  # cable tension, N (0 when slack)


def clamp_motor_commands(W: Sequence[float] | np.ndarray) -> tuple[np.ndarray, int]:
    """Normalized motor commands (4,) made safe to apply, and how many entries had to change.

    NaN becomes 0 (motor off); values outside [0, 1] (infinities included) are clipped.

    Parameters
    ----------
    W : sequence of float or ndarray, shape (4,)
        Normalized motor commands, PX4 quad-X order.

    Returns
    -------
    safe : ndarray, shape (4,)
        The commands, NaN as 0 and clipped to [0, 1].
    changed : int
        How many entries had to change.

    Raises
    ------
    ValueError
        Not 4 commands.
    """
    safe, changed = clamp_motor_list(W)
    return np.array(safe), changed


def clamp_motor_list(W: Sequence[float] | np.ndarray) -> tuple[list[float], int]:
    """:func:`clamp_motor_commands` on plain floats.

    Parameters
    ----------
    W : sequence of float or ndarray, shape (4,)
        Normalized motor commands.

    Returns
    -------
    safe : list of float
        The 4 commands, NaN as 0 and clipped to [0, 1].
    changed : int
        How many entries had to change.
    """
    vals = list(map(float, W))
    if len(vals) != 4:
        raise ValueError(f"expected 4 motor commands, got {len(vals)}")
    safe = [0.0 if v != v or v < 0.0 else 1.0 if v > 1.0 else v for v in vals]
    return safe, sum(map(operator.ne, safe, vals))  # entries changed (NaN != 0.0)


def _substeps(dt: float, rate_hz: float) -> int:
    """How many equal RK4 substeps no longer than ``1 / rate_hz`` make up ``dt``."""
    return max(1, math.ceil(dt * rate_hz - 1e-9))


def _constants(body: Body, *, drag: bool, friction: float, slip_speed: float) -> Constants:
    J1, J2, J3 = body.J
    return Constants(
        body.m_q, body.m_p, body.L, J1, J2, J3, body.g,
        body.drag_q if drag else 0.0, body.drag_p if drag else 0.0, friction, slip_speed,
    )  # fmt: skip


def _finite(name: str, value: Sequence[float] | np.ndarray | None, n: int) -> tuple[float, ...]:
    """``value`` (``n`` numbers: a sequence or a flat array) as ``n`` finite floats (zeros for
    ``None``); a ValueError names it otherwise."""
    if value is None:
        return (0.0,) * n
    try:
        vals = tuple(map(float, value))
    except (TypeError, ValueError):
        vals = ()
    if len(vals) != n or not all(map(math.isfinite, vals)):
        raise ValueError(f"{name} must be {n} finite numbers, got {value!r}")
    return vals


def state_from_thesis(x: Sequence[float] | np.ndarray, L: float) -> list[float]:
    """Plant state (19 floats, taut cable) of a thesis-coordinate state ``x`` (16,).

    The vehicle sits at ``p - L q`` and moves with ``v - L q_dot``.

    Parameters
    ----------
    x : sequence of float or ndarray, shape (16,)
        ``[p, alpha, beta, phi, theta, psi, v, gamma_alpha, gamma_beta, omega]`` (thesis 2.17):
        load position (m, NED), cable angles (rad), ZYX Euler angles (rad), load velocity
        (m/s), cable-angle rates (rad/s), body rates (rad/s, FRD).
    L : float
        Cable length, m.

    Returns
    -------
    list of float, length 19
        Vehicle position (m), velocity (m/s), quaternion (w, x, y, z), body rates (rad/s), load
        position (m), velocity (m/s): the order of :mod:`sim_bridge.rigid_body`.
    """
    x = np.asarray(x, dtype=float).reshape(16)
    alpha, beta, phi, theta, psi = x[3:8]
    q = frames.cable_direction(alpha, beta)
    qd = frames.cable_direction_rate(alpha, beta, x[11], x[12])
    s = np.empty(STATE_SIZE)
    s[_PB] = x[0:3] - L * q
    s[_VB] = x[8:11] - L * qd
    s[_QUAT] = frames.quat_from_euler(phi, theta, psi)
    s[_OMEGA] = x[13:16]
    s[_P] = x[0:3]
    s[_V] = x[8:11]
    return s.tolist()


def thesis_from_state(s: Sequence[float]) -> np.ndarray:
    """Thesis-coordinate state (16,) of a plant state (19 floats), the cable as ``p - p_bar``.

    Parameters
    ----------
    s : sequence of float, length 19
        Plant state in the order of :mod:`sim_bridge.rigid_body` (m, m/s, quaternion, rad/s).

    Returns
    -------
    ndarray, shape (16,)
        ``[p, alpha, beta, phi, theta, psi, v, gamma_alpha, gamma_beta, omega]`` (m, rad, m/s,
        rad/s); with a slack cable the angles describe the direction from vehicle to load.
    """
    a = np.asarray(s, dtype=float)
    r = a[_P] - a[_PB]
    rn = float(np.linalg.norm(r))
    q = r / rn
    u = a[_V] - a[_VB]
    qd = (u - q * float(q @ u)) / rn
    alpha, beta = frames.cable_angles(q)
    alpha_d, beta_d = frames.cable_angle_rates(q, qd)
    R = frames.quat_to_rotation(a[_QUAT] / np.linalg.norm(a[_QUAT]))
    return np.concatenate(
        [a[_P], [alpha, beta], frames.euler_from_rotation(R), a[_V], [alpha_d, beta_d], a[_OMEGA]]
    )


def thesis_xdot(
    x: Sequence[float] | np.ndarray,
    u: Sequence[float] | np.ndarray,
    d_q: Sequence[float] | np.ndarray | None = None,
    body: Body | Airframe | None = None,
) -> np.ndarray:
    """The plant's time derivative (16,) in thesis coordinates, taut cable, no drag or ground.

    The state is mapped to the plant's coordinates, the Newton–Euler accelerations are evaluated,
    and the result is mapped back: cable-angle rates and accelerations from the cable direction's
    derivatives, Euler rates from the quaternion's derivative.

    Parameters
    ----------
    x : sequence of float or ndarray, shape (16,)
        Thesis state ``[p, alpha, beta, phi, theta, psi, v, gamma_alpha, gamma_beta, omega]``
        (m, rad, m/s, rad/s).
    u : sequence of float or ndarray, shape (4,)
        ``[ubar (N), tau1, tau2, tau3 (N·m, FRD)]``.
    d_q : sequence of float or ndarray, shape (3,), optional
        Disturbance force on the vehicle, N, NED (default zero).
    body : Body or Airframe, optional
        The vehicle parameters (default: the packaged airframe).

    Returns
    -------
    ndarray, shape (16,)
        ``x_dot`` in the same order: ``[p_dot (m/s), alpha_dot, beta_dot, phi_dot, theta_dot,
        psi_dot (rad/s), v_dot (m/s^2), gamma_alpha_dot, gamma_beta_dot (rad/s^2), omega_dot
        (rad/s^2)]``.
    """
    if body is None:
        body = load_airframe().body
    elif isinstance(body, Airframe):
        body = body.body
    c = _constants(body, drag=False, friction=0.0, slip_speed=1.0)
    uu = np.asarray(u, dtype=float).reshape(4)
    w = (*uu.tolist(), *_finite("d_q", d_q, 3))
    s = state_from_thesis(x, body.L)
    ds = np.asarray(derivative(s, w, c, True, False, False)[0])
    a = np.asarray(s)
    q = (a[_P] - a[_PB]) / body.L
    qd = (a[_V] - a[_VB]) / body.L
    qdd = (ds[16:19] - ds[3:6]) / body.L
    alpha_d, beta_d = frames.cable_angle_rates(q, qd)
    alpha_dd, beta_dd = frames.cable_angle_accels(q, qd, qdd)
    quat = a[_QUAT]
    R = frames.quat_to_rotation(quat)
    eta_d = frames.euler_rates(R, frames.quat_rotation_rate(quat, ds[6:10]))
    return np.concatenate(
        [ds[13:16], [alpha_d, beta_d], eta_d, ds[16:19], [alpha_dd, beta_dd], ds[10:13]]
    )


class SlungLoadPlant:
    """A quadrotor with a cable-suspended point load, ground contact and motor lag.

    The plant starts landed at the origin (with ground) or hovering with the load at the origin
    (without).

    Parameters
    ----------
    airframe : Airframe, optional
        Vehicle parameters (default: the packaged airframe).
    physics_rate_hz : float
        The RK4 rate, Hz (>= 1000).
    ground_z : float or None
        NED height of the ground, m; ``None`` for no ground, as the thesis' simulations.
    leg_height : float
        Height of the vehicle's centre of mass above the ground when landed, m (in (0, L)).
    friction : float
        Coulomb coefficient between load and ground (dimensionless).
    compiled : bool
        Take substeps on a taut cable in flight as compiled calls (see :meth:`step`); False:
        the plain-Python equations throughout.
    tick : float, optional
        The step (s) most calls of :meth:`step` take (the control period), whose substeps are
        then compiled now, chained into few calls, rather than on its first use in flight.

    Raises
    ------
    ValueError
        ``physics_rate_hz`` below 1000 or ``leg_height`` outside (0, L).
    """

    def __init__(
        self,
        airframe: Airframe | None = None,
        *,
        physics_rate_hz: float = 1000.0,
        ground_z: float | None = 0.0,
        leg_height: float = 0.1,
        friction: float = 0.8,
        compiled: bool = True,
        tick: float | None = None,
    ) -> None:
        if not physics_rate_hz >= 1000.0:
            raise ValueError(f"physics_rate_hz must be >= 1000, got {physics_rate_hz}")
        self.airframe = airframe if airframe is not None else load_airframe()
        body = self.airframe.body
        if not 0.0 < leg_height < body.L:
            raise ValueError(f"leg_height must be in (0, L={body.L}) m, got {leg_height}")
        self.physics_rate_hz = float(physics_rate_hz)
        self.ground_z = ground_z
        self.leg_height = float(leg_height)
        self._c = _constants(body, drag=True, friction=friction, slip_speed=0.01)
        self._tau_motor = self.airframe.rotors.time_constant
        self._B: list[list[float]] | None = None  # the mixer's effectiveness matrix, on first use
        self._compiled = compiled and compiled_taut_function() is not None
        self._fast: dict[int, CompiledTautStep] = {}  # by substeps per step, built on first use
        if tick is not None:
            self._fast_for(_substeps(tick, self.physics_rate_hz))
        self.motor_commands_clamped = 0  # entries changed by clamp_motor_commands, in total
        if ground_z is None:
            self.reset_hover((0.0, 0.0, 0.0))
        else:
            self.reset_landed()

    # ------------------------------------------------------------------ resets
    def _reset(self, s: Sequence[float], taut: bool, landed: bool, grounded: bool) -> None:
        self._s = [float(v) for v in s]
        self._taut, self._landed, self._grounded = taut, landed, grounded
        self._t = 0.0
        self._cmd = [0.0] * 4
        self._motors = [0.0] * 4
        self._motor_input = False  # the held input is motor commands (else a wrench)
        self._w = (0.0,) * 7
        self._tension = 0.0

    def reset_hover(self, load_position: Sequence[float], yaw: float = 0.0) -> None:
        """Hover trim: load at ``load_position`` on a taut vertical cable, at rest.

        Vehicle level, ``L`` above the load; the input is the trim ``ubar = (m_q + m_p) g``, zero
        torque (and the motors, lag included, at its command).

        Parameters
        ----------
        load_position : sequence of float, shape (3,)
            Load position, m, NED.
        yaw : float
            Vehicle heading, rad.

        Raises
        ------
        ValueError
            The state would be below the ground.
        """
        p = np.asarray(load_position, dtype=float).reshape(3)
        x = np.zeros(16)
        x[0:3] = p
        x[7] = yaw
        self._check_above_ground(state_from_thesis(x, self._c.L))
        self._reset(state_from_thesis(x, self._c.L), True, False, False)
        b = self.airframe.body
        trim = (b.m_q + b.m_p) * b.g
        self._w = (trim, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        w_hover = math.sqrt(min(1.0, trim / (4.0 * self.airframe.rotors.k_u)))
        self._cmd = [w_hover] * 4
        self._motors = self._cmd[:]
        self._tension = self._constraint_forces()[0]

    def reset_landed(
        self,
        position: Sequence[float] = (0.0, 0.0),
        yaw: float = 0.0,
        load_offset: Sequence[float] = (0.0, 0.0),
    ) -> None:
        """On the ground: vehicle level on its legs, load resting on the ground. Motors off.

        The cable is slack, or just taut if the offset puts the load at the cable's length.

        Parameters
        ----------
        position : sequence of float, shape (2,)
            Vehicle's NED (x, y), m.
        yaw : float
            Vehicle heading, rad.
        load_offset : sequence of float, shape (2,)
            Load's horizontal (x, y) offset from the vehicle, m (NED).

        Raises
        ------
        ValueError
            No ground (``ground_z is None``), or the offset puts the load beyond the cable.
        """
        if self.ground_z is None:
            raise ValueError("reset_landed needs a ground (ground_z is None)")
        x0, y0 = (float(v) for v in position)
        ox, oy = (float(v) for v in load_offset)
        dist = math.sqrt(ox * ox + oy * oy + self.leg_height**2)
        L = self._c.L
        if dist > L * (1 + 1e-9):
            raise ValueError(f"load_offset puts it {dist:.3f} m away, beyond the cable ({L} m)")
        zg = self.ground_z
        s = [x0, y0, zg - self.leg_height, 0.0, 0.0, 0.0, *frames.quat_from_euler(0.0, 0.0, yaw),
             0.0, 0.0, 0.0, x0 + ox, y0 + oy, zg, 0.0, 0.0, 0.0]  # fmt: skip
        self._reset(s, dist >= L * (1 - 1e-9), True, True)

    def set_thesis_state(self, x: Sequence[float] | np.ndarray) -> None:
        """Set the plant from a thesis-coordinate state: taut cable, both bodies in the air.

        The time and motor state are kept; the input is held until the next :meth:`step`.

        Parameters
        ----------
        x : sequence of float or ndarray, shape (16,)
            ``[p, alpha, beta, phi, theta, psi, v, gamma_alpha, gamma_beta, omega]`` (m, rad,
            m/s, rad/s), thesis 2.17.

        Raises
        ------
        ValueError
            A non-finite state, or one below the ground.
        """
        s = state_from_thesis(x, self._c.L)
        if not all(math.isfinite(v) for v in s):
            raise ValueError("thesis state must be finite")
        self._check_above_ground(s)
        self._s = s
        self._taut, self._landed, self._grounded = True, False, False
        self._tension = self._constraint_forces()[0]

    def set_state(self, state: PlantState) -> None:
        """Set the whole plant from a snapshot (e.g. an edited :attr:`state`).

        The cable must not be longer than ``L`` (it is taut when at ``L``, within 1e-9 relative,
        and ``state.cable_taut``); the bodies must not be below the ground. Landed and grounded
        flags are taken from the snapshot.

        Parameters
        ----------
        state : PlantState
            The snapshot; its quaternion is normalized and its motors clamped to [0, 1].

        Raises
        ------
        ValueError
            A non-finite or incomplete state, bodies farther apart than ``L``, or below ground.
        """
        q = np.asarray(state.quaternion, dtype=float)
        parts = (state.vehicle_position, state.vehicle_velocity, q / np.linalg.norm(q),
                 state.body_rates, state.load_position, state.load_velocity)  # fmt: skip
        s = np.concatenate([np.ravel(a) for a in parts]).tolist()
        if len(s) != STATE_SIZE or not all(math.isfinite(v) for v in s):
            raise ValueError("state must be finite and complete")
        dist = math.dist(s[13:16], s[0:3])
        if dist > self._c.L * (1 + 1e-9):
            raise ValueError(f"bodies {dist:.6f} m apart, beyond the cable ({self._c.L} m)")
        self._check_above_ground(s)
        self._s = s
        self._t = float(state.t)
        self._motors = clamp_motor_list(state.motors)[0]
        self._taut = bool(state.cable_taut) and dist >= self._c.L * (1 - 1e-9)
        self._landed = bool(state.vehicle_landed)
        self._grounded = bool(state.load_grounded)
        self._tension = self._constraint_forces()[0] if self._taut else 0.0

    def _check_above_ground(self, s: Sequence[float]) -> None:
        zg = self.ground_z
        if zg is not None and (s[2] > zg - self.leg_height + 1e-9 or s[15] > zg + 1e-9):
            raise ValueError(
                f"state is below the ground (z = {zg} m, NED): vehicle z {s[2]:.3f}, load z "
                f"{s[15]:.3f}; use ground_z=None for the thesis' ground-free simulations"
            )

    # ------------------------------------------------------------------ stepping
    def step(
        self,
        dt: float,
        *,
        motors: Sequence[float] | np.ndarray | None = None,
        wrench: Sequence[float] | np.ndarray | None = None,
        d_q: Sequence[float] | np.ndarray | None = None,
        on_substep: Callable[[], None] | None = None,
    ) -> None:
        """Advance by ``dt`` in equal RK4 substeps no longer than 1 / physics_rate_hz.

        The input is held over ``dt``; with neither ``motors`` nor ``wrench``, the previous input
        is held (motor commands keep going through the lag).

        While the cable is taut and neither body touches the ground, the substeps are compiled
        calls (:class:`~sim_bridge.rigid_body.CompiledTautStep`); from the first substep that
        has an event (the cable would push, a body reaches the ground, a non-finite value) on,
        the general path takes them, with the hybrid rules of ``docs/physics.md``.

        Parameters
        ----------
        dt : float
            The step, s (> 0).
        motors : sequence of float or ndarray, shape (4,), optional
            Normalized motor commands W in PX4 quad-X order (clamped to [0, 1], NaN to 0, then
            through the motor lag and the mixer's forward map).
        wrench : sequence of float or ndarray, shape (4,), optional
            ``[ubar (N), tau1, tau2, tau3 (N·m, FRD)]``, applied as is.
        d_q : sequence of float or ndarray, shape (3,), optional
            Disturbance force on the vehicle, N, NED (default zero).
        on_substep : callable, optional
            Called with no arguments after each substep but the last, with :attr:`t` and the
            state at that substep (telemetry faster than ``dt``); the result is the same as
            without it.

        Raises
        ------
        ValueError
            Both ``motors`` and ``wrench``, ``dt <= 0``, or a non-finite ``wrench`` / ``d_q``.
        """
        if motors is not None and wrench is not None:
            raise ValueError("give motors or wrench, not both")
        if not dt > 0.0:
            raise ValueError(f"dt must be > 0, got {dt}")
        d = _finite("d_q", d_q, 3)
        if motors is not None:
            self._cmd, changed = clamp_motor_list(motors)
            self.motor_commands_clamped += changed
            self._motor_input = True
        elif wrench is not None:
            self._w = (*_finite("wrench", wrench, 4), *d)
            self._motor_input = False
        n = _substeps(dt, self.physics_rate_hz)
        h = dt / n
        motors, inputs = self._substep_inputs(n, h, d)
        fast = self._fast_for(n)
        zg = self.ground_z
        z_legs = math.inf if zg is None else zg - self.leg_height
        z_load = math.inf if zg is None else zg
        t0 = self._t
        observed = on_substep is not None
        i = 0
        while i < n:
            if (fast is not None and n - i >= fast.chain and self._taut
                    and not (self._landed or self._grounded)):
                done, states = fast.run(self._s, inputs[i:i + fast.chain], h, z_legs, z_load,
                                        every=observed)
                if observed:  # each substep's state reported, as the general path does
                    for self._s, self._tension in states:
                        self._motors, self._w = motors[i], inputs[i]
                        i += 1
                        if i < n:
                            self._t = t0 + i * h
                            on_substep()
                elif done:  # the last state alone
                    self._s, self._tension = states[-1]
                    i += done
                    self._motors, self._w = motors[i - 1], inputs[i - 1]
                if done == fast.chain:
                    continue
            # an event in the next substep, or no compiled call for it: the general path
            self._motors, self._w = motors[i], inputs[i]
            k1 = self._select_constraints()
            self._s = rk4_step(self._s, h, self._w, self._c, self._taut, self._landed,
                               self._grounded, k1)  # fmt: skip
            self._resolve_events()
            i += 1
            if observed and i < n:
                self._t = t0 + i * h
                on_substep()
        self._t = t0 + dt

    def _substep_inputs(self, n: int, h: float, d: tuple[float, ...]
                        ) -> tuple[list[list[float]], list[tuple[float, ...]]]:
        """The motors and the input ``(*wrench, *d)`` of each of the ``n`` substeps of ``h`` s:
        with motor commands, the motors move from where they are towards the held command,
        ``m += (1 - exp(-h / tau)) (cmd - m)`` per substep (at once without a lag), and the
        wrench is the mixer's forward map of them; with a wrench, that wrench throughout."""
        if not self._motor_input:
            return [self._motors] * n, [(*self._w[:4], *d)] * n
        if self._tau_motor <= 0.0:
            return [self._cmd[:]] * n, [(*self._wrench_of(self._cmd), *d)] * n
        decay = 1.0 - math.exp(-h / self._tau_motor)
        m, cmd = self._motors, self._cmd
        motors, inputs = [], []
        for _ in range(n):
            m = [a + decay * (c - a) for a, c in zip(m, cmd, strict=True)]
            motors.append(m)
            inputs.append((*self._wrench_of(m), *d))
        return motors, inputs

    def _fast_for(self, n: int) -> CompiledTautStep | None:
        """The compiled substeps for a step of ``n`` substeps (None without LLVM or with
        ``compiled=False``)."""
        if not self._compiled:
            return None
        if n not in self._fast:
            self._fast[n] = CompiledTautStep(self._c, chain_length(n))
        return self._fast[n]

    def _mixer_rows(self) -> list[list[float]]:
        """The mixer's effectiveness matrix (thesis eq. 2.4) as rows of floats, on first use."""
        if self._B is None:
            from mixer.mixer import effectiveness_matrix

            self._B = effectiveness_matrix(self.airframe.rotors).tolist()
        return self._B

    def _wrench_of(self, W: Sequence[float]) -> tuple[float, float, float, float]:
        """The mixer's forward map (thesis eq. 2.4), ``B @ W²`` with W (4,) clipped to [0, 1],
        on plain floats: ``(ubar (N), tau1, tau2, tau3 (N m))``."""
        (u0, u1, u2, u3), (p0, p1, p2, p3), (q0, q1, q2, q3), (y0, y1, y2, y3) = (
            self._mixer_rows())
        a, b, c, d = (0.0 if w < 0.0 else 1.0 if w > 1.0 else w * w for w in W)
        return (u0 * a + u1 * b + u2 * c + u3 * d, p0 * a + p1 * b + p2 * c + p3 * d,
                q0 * a + q1 * b + q2 * c + q3 * d, y0 * a + y1 * b + y2 * c + y3 * d)

    def _constraint_forces(self) -> tuple[float, float]:
        _, T, N = derivative(self._s, self._w, self._c, self._taut, self._landed, self._grounded)
        return T, N

    def _select_constraints(self) -> list[float]:
        """Choose the active constraints for the next substep; return the derivative there.

        A constraint whose force would have to push (tension or normal force < 0) is released,
        the most negative first; a landed vehicle takes off when the net vertical force on it
        (thrust, weight, disturbance, cable pull) points up.
        """
        s, w, c = self._s, self._w, self._c
        k1, T, N = derivative(s, w, c, self._taut, self._landed, self._grounded)
        for _ in range(3):
            release_T = self._taut and T < 0.0
            release_N = self._grounded and N < 0.0
            lift = False
            if self._landed and not (release_T or release_N):
                nz = (s[15] - s[2]) / math.dist(s[13:16], s[0:3]) if self._taut else 0.0
                b3 = 1.0 - 2.0 * (s[7] * s[7] + s[8] * s[8])
                lift = c.m_q * c.g - w[0] * b3 + w[6] + T * nz < 0.0
            if not (release_T or release_N or lift):
                break
            if lift:
                self._landed = False
            elif release_T and (not release_N or T <= N):
                self._taut = False
            else:
                self._grounded = False
            k1, T, N = derivative(s, w, c, self._taut, self._landed, self._grounded)
        self._tension = max(T, 0.0) if self._taut else 0.0
        return k1

    def _resolve_events(self) -> None:
        """After a substep: renormalize, keep the cable constraint, apply jerk and contacts."""
        s = self._s
        normalize_quaternion(s)
        c = self._c
        rx, ry, rz = s[13] - s[0], s[14] - s[1], s[15] - s[2]
        # taut: drift removed; reaching L while slack: tightening jerk if separating
        reaches = self._taut or rx * rx + ry * ry + rz * rz >= c.L * c.L
        if reaches and project_onto_cable(s, c, vehicle_fixed=self._landed,
                                          jerk_only_if_separating=not self._taut):
            self._taut = True
        if self.ground_z is not None:
            self._ground_contact(s)

    def _ground_contact(self, s: list[float]) -> None:
        zg = self.ground_z
        z_legs = zg - self.leg_height
        if not self._landed and s[2] >= z_legs:
            s[2] = z_legs
            if s[5] >= 0.0:  # touch-down: the legs stop and level the vehicle, heading kept
                self._landed = True
                psi = frames.euler_from_rotation(frames.quat_to_rotation(s[6:10]))[2]
                s[3:6] = [0.0, 0.0, 0.0]
                s[6:10] = frames.quat_from_euler(0.0, 0.0, psi).tolist()
                s[10:13] = [0.0, 0.0, 0.0]
        if self._grounded and s[18] < 0.0:
            self._grounded = False  # lifted (e.g. by the cable's jerk)
        if s[15] >= zg and (self._grounded or s[18] >= 0.0):
            self._grounded = True  # resting or touching down (inelastic)
            s[15] = zg
            s[18] = 0.0
        elif s[15] > zg:
            s[15] = zg

    # ------------------------------------------------------------------ reading
    @property
    def t(self) -> float:
        """Simulated time (s)."""
        return self._t

    @property
    def vehicle_landed(self) -> bool:
        """The vehicle stands on its legs."""
        return self._landed

    def substep(self, dt: float) -> float:
        """The RK4 substep :meth:`step` takes for ``dt``: how finely the state can be observed.

        Parameters
        ----------
        dt : float
            The step, s.

        Returns
        -------
        float
            The substep, s (``dt`` over a whole number of substeps, each <= 1 / physics_rate_hz).
        """
        return dt / _substeps(dt, self.physics_rate_hz)

    def raw_state(self) -> list[float]:
        """The integrated state (a copy).

        Returns
        -------
        list of float, length 19
            Vehicle position (m, NED), velocity (m/s), quaternion (w, x, y, z), body rates
            (rad/s, FRD), load position (m), velocity (m/s): the order of
            :mod:`sim_bridge.rigid_body`.
        """
        return self._s[:]

    @property
    def state(self) -> PlantState:
        """A snapshot of the whole plant."""
        a = np.asarray(self._s)
        return PlantState(
            t=self._t,
            vehicle_position=a[_PB].copy(),
            vehicle_velocity=a[_VB].copy(),
            quaternion=a[_QUAT].copy(),
            body_rates=a[_OMEGA].copy(),
            load_position=a[_P].copy(),
            load_velocity=a[_V].copy(),
            motors=np.array(self._motors),
            cable_taut=self._taut,
            vehicle_landed=self._landed,
            load_grounded=self._grounded,
            tension=self._tension,
        )

    def vehicle_position(self) -> np.ndarray:
        """Vehicle centre of mass.

        Returns
        -------
        ndarray, shape (3,)
            Position, m, NED.
        """
        return np.array(self._s[_PB])

    def vehicle_velocity(self) -> np.ndarray:
        """Vehicle velocity.

        Returns
        -------
        ndarray, shape (3,)
            Velocity, m/s, NED.
        """
        return np.array(self._s[_VB])

    def quaternion(self) -> np.ndarray:
        """Attitude quaternion.

        Returns
        -------
        ndarray, shape (4,)
            ``(w, x, y, z)``, body FRD to NED.
        """
        return np.array(self._s[_QUAT])

    def body_rates(self) -> np.ndarray:
        """Body rates.

        Returns
        -------
        ndarray, shape (3,)
            Angular velocity, rad/s, FRD.
        """
        return np.array(self._s[_OMEGA])

    def load_position(self) -> np.ndarray:
        """Load position.

        Returns
        -------
        ndarray, shape (3,)
            Position, m, NED.
        """
        return np.array(self._s[_P])

    def load_velocity(self) -> np.ndarray:
        """Load velocity.

        Returns
        -------
        ndarray, shape (3,)
            Velocity, m/s, NED.
        """
        return np.array(self._s[_V])

    def cable_tension(self) -> float:
        """Cable tension at the start of the last substep.

        Returns
        -------
        float
            Tension, N; 0 when slack.
        """
        return self._tension

    def accelerations(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Accelerations under the current input and constraints.

        Returns
        -------
        vehicle : ndarray, shape (3,)
            Vehicle acceleration, m/s^2, NED.
        load : ndarray, shape (3,)
            Load acceleration, m/s^2, NED.
        angular : ndarray, shape (3,)
            Body angular acceleration, rad/s^2, FRD.
        """
        ds = derivative(self._s, self._w, self._c, self._taut, self._landed, self._grounded)[0]
        return np.array(ds[3:6]), np.array(ds[16:19]), np.array(ds[10:13])

    def specific_force(self) -> np.ndarray:
        """What an accelerometer at the vehicle's centre of mass reads.

        Returns
        -------
        ndarray, shape (3,)
            ``R^T (a - g e3)``, m/s^2, FRD body (about ``[0, 0, -g]`` at rest).
        """
        a = self.accelerations()[0]
        a[2] -= self._c.g
        return frames.quat_to_rotation(self.quaternion()).T @ a

    def thesis_state(self) -> np.ndarray:
        """The state in thesis coordinates.

        Returns
        -------
        ndarray, shape (16,)
            ``[p, alpha, beta, phi, theta, psi, v, gamma_alpha, gamma_beta, omega]`` (m, rad,
            m/s, rad/s). With a slack cable the angles describe the direction from vehicle to
            load.
        """
        return thesis_from_state(self._s)

    def thesis_xdot(
        self,
        x: Sequence[float] | np.ndarray,
        u: Sequence[float] | np.ndarray,
        d_q: Sequence[float] | np.ndarray | None = None,
    ) -> np.ndarray:
        """:func:`thesis_xdot` with this plant's airframe.

        Parameters
        ----------
        x : sequence of float or ndarray, shape (16,)
            Thesis state (m, rad, m/s, rad/s).
        u : sequence of float or ndarray, shape (4,)
            ``[ubar (N), tau1, tau2, tau3 (N·m, FRD)]``.
        d_q : sequence of float or ndarray, shape (3,), optional
            Disturbance force on the vehicle, N, NED.

        Returns
        -------
        ndarray, shape (16,)
            ``x_dot`` in thesis order (see :func:`thesis_xdot`).
        """
        return thesis_xdot(x, u, d_q, self.airframe.body)
