"""State estimation from telemetry: the thesis state x16 from vehicle and load measurements.

The autopilot reports the vehicle (attitude quaternion, FRD body rates, NED position and
velocity); the payload tracker reports the load (NED position and velocity). The thesis state
(2.17) is

    x = [p (3, load position, m), α, β, φ, θ, ψ (rad), v (3, load velocity, m/s),
         α̇, β̇ (rad/s), ω (3, FRD body rates, rad/s)]

with the cable direction from vehicle to load q = (p − p̄)/L = [sβ, −sα cβ, cα cβ], hence
β = asin(q1), α = atan2(−q2, q3), and the cable rates from q̇ = (v − v̄)/L:
β̇ = q̇1 / cβ, α̇ = −(cα q̇2 + sα q̇3) / cβ. The pendulum angles are singular at cβ = 0
(cable horizontal along the world x axis); such samples are flagged.

A measured vehicle–load distance shorter than L (slack cable, e.g. load on the ground) is
normalized to a unit direction and reported as ``slack``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

#: Where the load's position (m, NED) and the heading ψ (rad) are in the thesis state x16.
LOAD_POS, YAW = slice(0, 3), 7
#: Cable counts as slack when the measured distance is below this fraction of L.
SLACK_RATIO = 0.98
#: |cos β| below this is treated as the pendulum-angle singularity.
SINGULAR_COS = 1e-3


class Estimate(NamedTuple):
    """One state estimate.

    Attributes
    ----------
    values : list of float, length 16
        Thesis state x16 ``[p (m), α, β, φ, θ, ψ (rad), v (m/s), α̇, β̇, ω (rad/s)]``
        (:attr:`x` as an array).
    cable_ratio : float
        Measured vehicle–load distance / L (dimensionless).
    slack : bool
        The cable is not taut (ratio below :data:`SLACK_RATIO`).
    singular : bool
        cos β ≈ 0: the cable-angle rates are not defined (reported as 0).
    cable_angle : float
        Angle of the cable from the downward vertical, rad.
    """

    values: list[float]
    cable_ratio: float
    slack: bool
    singular: bool
    cable_angle: float

    @property
    def x(self) -> np.ndarray:
        """The thesis state (16,) as a new array (the control loop reads :attr:`values`)."""
        return np.array(self.values)


def quat_to_rotation(quat: np.ndarray) -> np.ndarray:
    """Rotation matrix, body FRD → NED, of a unit quaternion.

    Parameters
    ----------
    quat : ndarray or sequence of float, shape (4,)
        Unit quaternion (w, x, y, z).

    Returns
    -------
    ndarray, shape (3, 3)
        R with ``v_ned = R v_body``.
    """
    w, x, y, z = (float(c) for c in quat)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def rotate(quat: Sequence[float], v: Sequence[float]) -> tuple[float, float, float]:
    """R(quat) v: a body FRD vector in NED; the product with :func:`quat_to_rotation` on floats.

    Parameters
    ----------
    quat : sequence of float, shape (4,)
        Unit quaternion (w, x, y, z), FRD → NED.
    v : sequence of float, shape (3,)
        The vector in FRD body axes (any unit).

    Returns
    -------
    tuple of 3 float
        The vector in NED, same unit.
    """
    w, x, y, z = quat
    a, b, c = v
    return ((1 - 2 * (y * y + z * z)) * a + 2 * (x * y - w * z) * b + 2 * (x * z + w * y) * c,
            2 * (x * y + w * z) * a + (1 - 2 * (x * x + z * z)) * b + 2 * (y * z - w * x) * c,
            2 * (x * z - w * y) * a + 2 * (y * z + w * x) * b + (1 - 2 * (x * x + y * y)) * c)


def euler_zyx(quat: Sequence[float]) -> tuple[float, float, float]:
    """ZYX Euler angles of a quaternion (R = Rz(ψ) Ry(θ) Rx(φ)).

    Parameters
    ----------
    quat : sequence of float, shape (4,)
        Quaternion (w, x, y, z), FRD → NED; need not be unit.

    Returns
    -------
    tuple of 3 float
        (φ, θ, ψ), rad.
    """
    w, x, y, z = quat
    n = w * w + x * x + y * y + z * z
    phi = math.atan2(2 * (w * x + y * z), n - 2 * (x * x + y * y))
    theta = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x) / n)))
    psi = math.atan2(2 * (w * z + x * y), n - 2 * (y * y + z * z))
    return phi, theta, psi


def cable_angles(p_vehicle: Sequence[float], v_vehicle: Sequence[float],
                 p_load: Sequence[float], v_load: Sequence[float],
                 L: float) -> tuple[float, float, float, float, float, bool]:
    """The thesis' cable angles and their rates from the two bodies' positions and velocities.

    See the module docstring for the formulas; with the bodies closer than 1e-9 m, all zeros.

    Parameters
    ----------
    p_vehicle, v_vehicle : sequence of float, shape (3,)
        Vehicle position (m) and velocity (m/s), NED.
    p_load, v_load : sequence of float, shape (3,)
        Load position (m) and velocity (m/s), NED.
    L : float
        Cable length, m.

    Returns
    -------
    alpha, beta : float
        Cable angles, rad.
    alpha_dot, beta_dot : float
        Their rates, rad/s (0 where singular).
    ratio : float
        Vehicle–load distance / L.
    singular : bool
        |cos β| below :data:`SINGULAR_COS`.
    """
    return _cable(p_vehicle, v_vehicle, p_load, v_load, L)[:6]


def _cable(p_vehicle: Sequence[float], v_vehicle: Sequence[float], p_load: Sequence[float],
           v_load: Sequence[float], L: float
           ) -> tuple[float, float, float, float, float, bool, float]:
    """:func:`cable_angles` and the cable direction's downward component q3."""
    (a0, a1, a2), (b0, b1, b2) = p_vehicle, p_load
    d0, d1, d2 = b0 - a0, b1 - a1, b2 - a2
    dist = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    if not dist > 1e-9:
        return 0.0, 0.0, 0.0, 0.0, 0.0, False, 1.0
    q1, q2, q3 = d0 / dist, d1 / dist, d2 / dist
    (a0, a1, a2), (b0, b1, b2) = v_vehicle, v_load
    e0, e1, e2 = b0 - a0, b1 - a1, b2 - a2
    along = q1 * e0 + q2 * e1 + q3 * e2
    beta = math.asin(max(-1.0, min(1.0, q1)))
    alpha = math.atan2(-q2, q3)
    cb = math.cos(beta)
    if abs(cb) < SINGULAR_COS:
        return alpha, beta, 0.0, 0.0, dist / L, True, q3
    # rate of the unit direction: the relative velocity without its part along the cable
    qd1, qd2, qd3 = (e0 - q1 * along) / dist, (e1 - q2 * along) / dist, (e2 - q3 * along) / dist
    ca, sa = math.cos(alpha), math.sin(alpha)
    beta_d = qd1 / cb
    alpha_d = -(ca * qd2 + sa * qd3) / cb
    return alpha, beta, alpha_d, beta_d, dist / L, False, q3


def estimate(quat: Sequence[float], rates: Sequence[float], p_vehicle: Sequence[float],
             v_vehicle: Sequence[float], p_load: Sequence[float], v_load: Sequence[float],
             L: float) -> Estimate:
    """The thesis state x16 from one set of measurements.

    Sequences of floats or arrays alike.

    Parameters
    ----------
    quat : sequence of float, shape (4,)
        Vehicle attitude (w, x, y, z), FRD → NED.
    rates : sequence of float, shape (3,)
        FRD body rates, rad/s.
    p_vehicle, v_vehicle : sequence of float, shape (3,)
        Vehicle position (m) and velocity (m/s), NED.
    p_load, v_load : sequence of float, shape (3,)
        Load position (m) and velocity (m/s), NED.
    L : float
        Cable length, m.

    Returns
    -------
    Estimate
        The state and the cable's condition.
    """
    return estimate_from_euler(euler_zyx(quat), rates, p_vehicle, v_vehicle, p_load, v_load, L)


def estimate_from_euler(euler: Sequence[float], rates: Sequence[float],
                        p_vehicle: Sequence[float], v_vehicle: Sequence[float],
                        p_load: Sequence[float], v_load: Sequence[float], L: float) -> Estimate:
    """:func:`estimate` with the attitude as ZYX Euler angles.

    Parameters
    ----------
    euler : sequence of float, shape (3,)
        (φ, θ, ψ), rad, already taken from the quaternion by :func:`euler_zyx` (e.g. when the
        vehicle's sample came in).
    rates : sequence of float, shape (3,)
        FRD body rates, rad/s.
    p_vehicle, v_vehicle : sequence of float, shape (3,)
        Vehicle position (m) and velocity (m/s), NED.
    p_load, v_load : sequence of float, shape (3,)
        Load position (m) and velocity (m/s), NED.
    L : float
        Cable length, m.

    Returns
    -------
    Estimate
        The state and the cable's condition.
    """
    alpha, beta, alpha_d, beta_d, ratio, singular, q3 = _cable(
        p_vehicle, v_vehicle, p_load, v_load, L)
    phi, theta, psi = euler
    values = [*p_load, alpha, beta, phi, theta, psi, *v_load, alpha_d, beta_d, *rates]
    if type(p_load[0]) is not float or type(rates[0]) is not float:  # e.g. numpy scalars
        values = [float(v) for v in values]
    # the cable's angle from the downward vertical: cos = q3 = cos(alpha) cos(beta)
    tilt = math.acos(max(-1.0, min(1.0, q3)))
    return Estimate(values, ratio, ratio < SLACK_RATIO, singular, tilt)
