"""The emulated autopilot's own flight controller: PX4's multicopter cascade, in PX4's units.

Structure as PX4's ``mc_pos_control`` → ``mc_att_control`` → ``mc_rate_control``:

1. position P loop → velocity setpoint (plus feed-forward), limited to the velocity limits;
2. velocity PID (gains in m/s² per m/s, derivative on the measured acceleration) → acceleration
   setpoint (plus feed-forward) → thrust vector via the hover thrust, tilt limited;
3. thrust direction and yaw → attitude setpoint; quaternion attitude P loop → body-rate setpoint;
4. rate PID (derivative on the measurement, integrator limited) → normalized torque.

PX4's torque and thrust setpoints are normalized: thrust 1 is all motors at full command and a
torque of ±1 on an axis is full differential authority on that axis.
:meth:`CascadedController.wrench` turns them into newtons and newton-metres for the airframe,
and the mixer turns those into motor commands. Simplification: the attitude loop uses one
quaternion error for all axes (no separate yaw weighting).

NaN components are handled as PX4's ``PositionControl``: a position term is added to the velocity
setpoint only where it is finite, the velocity loop acts only on axes with a finite velocity
setpoint (elsewhere the acceleration feed-forward alone drives the axis and the integrator is
held), and a setpoint that leaves an axis without any value, or sets x and y unpaired, is
replaced by PX4's failsafe setpoint (stop: zero velocity). An :class:`AttitudeSetpoint`
(SET_ATTITUDE_TARGET) skips the position and velocity loops.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

# PX4 defaults (mc_pos_control, mc_att_control, mc_rate_control parameter files).
DEFAULT_GAINS: dict[str, float] = {
    "MPC_XY_P": 0.95,
    "MPC_Z_P": 1.0,
    "MPC_XY_VEL_P_ACC": 1.8,
    "MPC_XY_VEL_I_ACC": 0.4,
    "MPC_XY_VEL_D_ACC": 0.2,
    "MPC_Z_VEL_P_ACC": 4.0,
    "MPC_Z_VEL_I_ACC": 2.0,
    "MPC_Z_VEL_D_ACC": 0.0,
    "MPC_XY_VEL_MAX": 12.0,
    "MPC_Z_VEL_MAX_UP": 3.0,
    "MPC_Z_VEL_MAX_DN": 1.5,
    "MPC_TILTMAX_AIR": 45.0,
    "MPC_THR_MIN": 0.12,
    "MPC_THR_MAX": 1.0,
    "MC_ROLL_P": 6.5,
    "MC_PITCH_P": 6.5,
    "MC_YAW_P": 2.8,
    "MC_ROLLRATE_P": 0.15,
    "MC_ROLLRATE_I": 0.2,
    "MC_ROLLRATE_D": 0.003,
    "MC_PITCHRATE_P": 0.15,
    "MC_PITCHRATE_I": 0.2,
    "MC_PITCHRATE_D": 0.003,
    "MC_YAWRATE_P": 0.2,
    "MC_YAWRATE_I": 0.1,
    "MC_YAWRATE_D": 0.0,
    "MC_RR_INT_LIM": 0.3,
    "MC_PR_INT_LIM": 0.3,
    "MC_YR_INT_LIM": 0.3,
    "MC_ROLLRATE_MAX": 220.0,
    "MC_PITCHRATE_MAX": 220.0,
    "MC_YAWRATE_MAX": 200.0,
}

_NAN3 = (math.nan, math.nan, math.nan)


@dataclass
class Setpoint:
    """A trajectory setpoint as PX4's ``trajectory_setpoint``: NaN components are unset.

    Each component of position, velocity and acceleration acts on its own: a finite position
    component is tracked with the velocity component as feed-forward; where the position is NaN
    a finite velocity is tracked; the acceleration is added as feed-forward where finite, and
    alone drives an axis with neither position nor velocity.

    Parameters
    ----------
    position : tuple of float, shape (3,)
        NED, m.
    velocity : tuple of float, shape (3,)
        NED, m/s.
    acceleration : tuple of float, shape (3,)
        NED, m/s².
    yaw : float
        Heading, rad (NaN: hold the current heading).
    yaw_rate : float
        Yaw-rate feed-forward, rad/s (NaN: none).
    max_up, max_down : float
        Further limits of the vertical speed, m/s (e.g. take-off and landing).
    """

    position: tuple[float, float, float] = _NAN3
    velocity: tuple[float, float, float] = _NAN3
    acceleration: tuple[float, float, float] = _NAN3
    yaw: float = math.nan
    yaw_rate: float = math.nan
    max_up: float = math.inf
    max_down: float = math.inf


# PX4's generateFailsafeSetpoint with a valid velocity estimate: stop and hold the heading.
FAILSAFE_SETPOINT = Setpoint(velocity=(0.0, 0.0, 0.0))


@dataclass
class AttitudeSetpoint:
    """An attitude or body-rate setpoint as PX4 takes SET_ATTITUDE_TARGET.

    Parameters
    ----------
    thrust : float
        PX4's normalized collective thrust in [0, 1] (1: all motors at full command), passed to
        the mixer as is.
    quat : tuple of float, shape (4,), optional
        Attitude ``(w, x, y, z)``, body FRD → NED, unit; tracked by the attitude loop.
    body_rates : tuple of float, shape (3,)
        Body rates, rad/s, tracked by the rate loop when ``quat`` is None (a NaN axis holds its
        current rate).
    yaw_rate : float
        Yaw-rate feed-forward to the attitude loop, rad/s (NaN: none).
    """

    thrust: float
    quat: tuple[float, float, float, float] | None = None
    body_rates: tuple[float, float, float] = _NAN3
    yaw_rate: float = math.nan


@dataclass
class VehicleState:
    """What the controller measures (an ideal estimator).

    Parameters
    ----------
    position : ndarray, shape (3,)
        NED, m.
    velocity : ndarray, shape (3,)
        NED, m/s.
    acceleration : ndarray, shape (3,)
        NED, m/s².
    quat : ndarray, shape (4,)
        Attitude ``(w, x, y, z)``, body FRD → NED.
    rates : ndarray, shape (3,)
        Body rates (FRD), rad/s.
    angular_accel : ndarray, shape (3,)
        Body angular acceleration (FRD), rad/s².
    """

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    quat: np.ndarray
    rates: np.ndarray
    angular_accel: np.ndarray = field(default_factory=lambda: np.zeros(3))


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of two 3-vectors (``np.cross`` is slow on tiny arrays)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def _quat_from_body_z_yaw(body_z: np.ndarray, yaw: float) -> np.ndarray:
    """Attitude with body z axis ``body_z`` (unit, NED) and heading ``yaw`` (as PX4's)."""
    y_c = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
    body_x = _cross(y_c, body_z)
    if body_z[2] < 0.0:
        body_x = -body_x
    n = np.linalg.norm(body_x)
    body_x = np.array([1.0, 0.0, 0.0]) if n < 1e-9 else body_x / n
    body_y = _cross(body_z, body_x)
    R = np.column_stack([body_x, body_y, body_z])
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = [0.0] * 4
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    qa = np.array(q)
    return qa / np.linalg.norm(qa)


def _yaw_of(quat: np.ndarray) -> float:
    w, x, y, z = quat
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _add_if_finite(base: np.ndarray, term: np.ndarray) -> np.ndarray:
    """Add ``term`` where it is finite, as PX4's ``addIfNotNanVector3f``.

    ``base + term`` where ``term`` is finite (a NaN ``base`` counts as 0 there), ``base``
    elsewhere.
    """
    finite = np.isfinite(term)
    return np.where(finite, term + np.where(np.isfinite(base), base, 0.0), base)


def input_valid(sp: Setpoint) -> bool:
    """Check a setpoint as PX4's ``PositionControl::_inputValid``.

    Parameters
    ----------
    sp : Setpoint
        The setpoint.

    Returns
    -------
    bool
        True when every axis has a position, velocity or acceleration setpoint, and x and y
        are set in pairs.
    """
    pos, vel, acc = (np.isfinite(np.asarray(v, float))
                     for v in (sp.position, sp.velocity, sp.acceleration))
    return bool(np.all(pos | vel | acc)) and all(v[0] == v[1] for v in (pos, vel, acc))


class CascadedController:
    """PX4's position → velocity → attitude → rate cascade for one vehicle.

    Parameters
    ----------
    params : dict of str to float
        A live mapping of the :data:`DEFAULT_GAINS` names (the autopilot's parameter table):
        gains are read on every update, so PARAM_SET takes effect at once, as in PX4.
    hover_thrust : float
        Normalized collective thrust that holds the vehicle and load still, in [0, 1].
    thrust_max_n : float
        Collective thrust at normalized thrust 1, N.
    torque_max_nm : array_like, shape (3,)
        Torque at normalized torque 1 on each body axis, N·m.
    gravity : float
        Gravitational acceleration, m/s².
    """

    def __init__(self, params: dict[str, float], *, hover_thrust: float,
                 thrust_max_n: float, torque_max_nm: np.ndarray, gravity: float) -> None:
        self.p = params
        self.hover_thrust = hover_thrust
        self.thrust_max_n = thrust_max_n
        self.torque_max_nm = np.asarray(torque_max_nm, float)
        self.g = gravity
        self.reset()

    def reset(self) -> None:
        """Clear the integrators (on arming, landing and mode entry where PX4 does)."""
        self._vel_int = np.zeros(3)
        self._rate_int = np.zeros(3)
        self.thrust_norm = 0.0
        self.torque_norm = np.zeros(3)

    def update(self, dt: float, state: VehicleState,
               sp: Setpoint | AttitudeSetpoint) -> tuple[float, np.ndarray]:
        """Run one control period.

        Parameters
        ----------
        dt : float
            Control period, s.
        state : VehicleState
            The measured state.
        sp : Setpoint or AttitudeSetpoint
            The setpoint; an invalid :class:`Setpoint` (see :func:`input_valid`) is replaced by
            :data:`FAILSAFE_SETPOINT`.

        Returns
        -------
        thrust : float
            Normalized collective thrust in [0, 1].
        torque : ndarray, shape (3,)
            Normalized torque in [-1, 1]³.
        """
        if isinstance(sp, AttitudeSetpoint):
            return self._attitude_target(dt, state, sp)
        if not input_valid(sp):
            sp = FAILSAFE_SETPOINT
        body_z, collective = self._position_velocity(dt, state, sp)
        yaw_sp = sp.yaw if math.isfinite(sp.yaw) else _yaw_of(state.quat)
        rate_sp = self.attitude_control(state, _quat_from_body_z_yaw(body_z, yaw_sp), sp.yaw_rate)
        torque = self.rate_control(dt, state, rate_sp)
        self.thrust_norm = collective
        return collective, torque

    def _attitude_target(self, dt: float, state: VehicleState,
                         sp: AttitudeSetpoint) -> tuple[float, np.ndarray]:
        """SET_ATTITUDE_TARGET: attitude loop (or body rates directly), the thrust as given."""
        if sp.quat is not None:
            rate_sp = self.attitude_control(state, np.array(sp.quat, float), sp.yaw_rate)
        else:
            rates = np.array(sp.body_rates, float)
            rate_sp = np.where(np.isfinite(rates), rates, state.rates)
        torque = self.rate_control(dt, state, rate_sp)
        self.thrust_norm = sp.thrust
        return sp.thrust, torque

    def _velocity_setpoint(self, state: VehicleState, sp: Setpoint) -> np.ndarray:
        """Run PX4's ``_positionControl``: the velocity setpoint (3,), m/s.

        P on the finite position components plus the velocity feed-forward, limited; NaN where
        neither is set.
        """
        p = self.p
        kp = np.array([p["MPC_XY_P"], p["MPC_XY_P"], p["MPC_Z_P"]])
        vel_sp = _add_if_finite(np.array(sp.velocity, float),
                                kp * (np.array(sp.position, float) - state.position))
        vxy = math.hypot(vel_sp[0], vel_sp[1])
        if vxy > p["MPC_XY_VEL_MAX"]:
            vel_sp[:2] *= p["MPC_XY_VEL_MAX"] / vxy
        if math.isfinite(vel_sp[2]):
            up = min(p["MPC_Z_VEL_MAX_UP"], sp.max_up)
            down = min(p["MPC_Z_VEL_MAX_DN"], sp.max_down)
            vel_sp[2] = min(max(vel_sp[2], -up), down)
        return vel_sp

    def _position_velocity(self, dt: float, state: VehicleState,
                           sp: Setpoint) -> tuple[np.ndarray, float]:
        """Run the position and velocity loops: thrust direction (unit, NED) and collective thrust.

        As PX4's ``_velocityControl``, velocity PID only on the axes with a velocity setpoint.
        """
        p = self.p
        vel_err = self._velocity_setpoint(state, sp) - state.velocity
        kv = np.array([p["MPC_XY_VEL_P_ACC"], p["MPC_XY_VEL_P_ACC"], p["MPC_Z_VEL_P_ACC"]])
        ki = np.array([p["MPC_XY_VEL_I_ACC"], p["MPC_XY_VEL_I_ACC"], p["MPC_Z_VEL_I_ACC"]])
        kd = np.array([p["MPC_XY_VEL_D_ACC"], p["MPC_XY_VEL_D_ACC"], p["MPC_Z_VEL_D_ACC"]])
        acc_pid = kv * vel_err + self._vel_int - kd * state.acceleration
        acc_sp = _add_if_finite(np.array(sp.acceleration, float), acc_pid)
        body_z = np.array([-acc_sp[0], -acc_sp[1], self.g])
        body_z /= np.linalg.norm(body_z)
        body_z = self._limit_tilt(body_z, math.radians(p["MPC_TILTMAX_AIR"]))
        thr_z = (acc_sp[2] - self.g) * (self.hover_thrust / self.g)  # negative: up
        collective = -thr_z / max(body_z[2], 1e-3)
        thr_min, thr_max = p["MPC_THR_MIN"], p["MPC_THR_MAX"]
        int_rate = np.where(np.isfinite(vel_err), ki * vel_err, 0.0)
        # anti-windup as PX4: no vertical integration further into a thrust limit
        if ((collective >= thr_max and int_rate[2] < 0)
                or (collective <= thr_min and int_rate[2] > 0)):
            int_rate[2] = 0.0
        collective = min(max(collective, thr_min), thr_max)
        self._vel_int = self._vel_int + int_rate * dt
        self._vel_int[2] = min(max(self._vel_int[2], -self.g), self.g)
        return body_z, collective

    def attitude_control(self, state: VehicleState, q_sp: np.ndarray,
                         yaw_rate_ff: float) -> np.ndarray:
        """Run the quaternion attitude P loop.

        Parameters
        ----------
        state : VehicleState
            The measured state.
        q_sp : ndarray, shape (4,)
            Attitude setpoint ``(w, x, y, z)``.
        yaw_rate_ff : float
            Yaw-rate feed-forward, rad/s, added where finite.

        Returns
        -------
        ndarray, shape (3,)
            Body-rate setpoint, rad/s, limited to the MC_*RATE_MAX rates.
        """
        p = self.p
        q = state.quat
        q_err = _quat_mul(np.array([q[0], -q[1], -q[2], -q[3]]), q_sp)
        e = 2.0 * math.copysign(1.0, q_err[0]) * q_err[1:]
        ka = np.array([p["MC_ROLL_P"], p["MC_PITCH_P"], p["MC_YAW_P"]])
        rate_sp = ka * e
        if math.isfinite(yaw_rate_ff):
            rate_sp[2] += yaw_rate_ff
        rmax = np.radians([p["MC_ROLLRATE_MAX"], p["MC_PITCHRATE_MAX"], p["MC_YAWRATE_MAX"]])
        return np.clip(rate_sp, -rmax, rmax)

    def rate_control(self, dt: float, state: VehicleState, rate_sp: np.ndarray) -> np.ndarray:
        """Run PX4's rate PID.

        Parameters
        ----------
        dt : float
            Control period, s.
        state : VehicleState
            The measured state.
        rate_sp : ndarray, shape (3,)
            Body-rate setpoint, rad/s.

        Returns
        -------
        ndarray, shape (3,)
            Normalized torque in [-1, 1]³.
        """
        p = self.p
        kp = np.array([p["MC_ROLLRATE_P"], p["MC_PITCHRATE_P"], p["MC_YAWRATE_P"]])
        ki = np.array([p["MC_ROLLRATE_I"], p["MC_PITCHRATE_I"], p["MC_YAWRATE_I"]])
        kd = np.array([p["MC_ROLLRATE_D"], p["MC_PITCHRATE_D"], p["MC_YAWRATE_D"]])
        lim = np.array([p["MC_RR_INT_LIM"], p["MC_PR_INT_LIM"], p["MC_YR_INT_LIM"]])
        err = rate_sp - state.rates
        torque = kp * err + self._rate_int - kd * state.angular_accel
        self._rate_int = np.clip(self._rate_int + ki * err * dt, -lim, lim)
        self.torque_norm = np.clip(torque, -1.0, 1.0)
        return self.torque_norm

    @staticmethod
    def _limit_tilt(body_z: np.ndarray, max_tilt: float) -> np.ndarray:
        up = np.array([0.0, 0.0, 1.0])
        angle = math.acos(min(1.0, max(-1.0, float(body_z @ up))))
        if angle <= max_tilt:
            return body_z
        axis = _cross(up, body_z)
        n = np.linalg.norm(axis)
        if n < 1e-9:
            return up
        axis /= n
        # rotate the vertical by max_tilt about ``axis`` (Rodrigues, up ⟂ axis)
        return up * math.cos(max_tilt) + _cross(axis, up) * math.sin(max_tilt)

    def wrench(self, thrust_norm: float, torque_norm: np.ndarray) -> np.ndarray:
        """Convert normalized thrust and torque to the physical input.

        Parameters
        ----------
        thrust_norm : float
            Normalized collective thrust.
        torque_norm : array_like, shape (3,)
            Normalized torque.

        Returns
        -------
        ndarray, shape (4,)
            ``u = [ū (N), τ1, τ2, τ3 (N·m)]``.
        """
        return np.concatenate([[thrust_norm * self.thrust_max_n],
                               np.asarray(torque_norm) * self.torque_max_nm])
