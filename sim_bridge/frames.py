"""Frames and coordinate maps: quaternions, ZYX Euler angles, and the thesis' cable angles.

Conventions (see ``docs/physics.md``): NED world, FRD body; a quaternion ``(w, x, y, z)`` rotates
body vectors into NED (``v_ned = R(q) v_body``); ZYX Euler angles ``(phi, theta, psi)`` with
``R = Rz(psi) Ry(theta) Rx(phi)``; the cable direction from vehicle to load is
``q = [sin b, -sin a cos b, cos a cos b]`` for the thesis' angles ``a = alpha``, ``b = beta``.

Euler angles and cable angles appear only here, where the plant's state is reported in (or set
from) thesis coordinates; the plant itself integrates the quaternion and the two positions.
"""

from __future__ import annotations

import math

import numpy as np


def quat_to_rotation(quat: np.ndarray) -> np.ndarray:
    """Convert a unit quaternion to its rotation matrix.

    Parameters
    ----------
    quat : array_like, shape (4,)
        Unit quaternion ``(w, x, y, z)``, body FRD to NED.

    Returns
    -------
    ndarray, shape (3, 3)
        Rotation matrix R, body FRD to NED (``v_ned = R @ v_body``).
    """
    w, x, y, z = (float(c) for c in quat)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def quat_from_euler(phi: float, theta: float, psi: float) -> np.ndarray:
    """Convert ZYX Euler angles to a quaternion, ``R = Rz(psi) Ry(theta) Rx(phi)``.

    Parameters
    ----------
    phi, theta, psi : float
        Roll, pitch and yaw, rad.

    Returns
    -------
    ndarray, shape (4,)
        Unit quaternion ``(w, x, y, z)``, body FRD to NED.
    """
    cr, sr = math.cos(phi / 2), math.sin(phi / 2)
    cp, sp = math.cos(theta / 2), math.sin(theta / 2)
    cy, sy = math.cos(psi / 2), math.sin(psi / 2)
    return np.array(
        [
            cy * cp * cr + sy * sp * sr,
            cy * cp * sr - sy * sp * cr,
            cy * sp * cr + sy * cp * sr,
            sy * cp * cr - cy * sp * sr,
        ]
    )


def euler_from_rotation(R: np.ndarray) -> tuple[float, float, float]:
    """Extract the ZYX Euler angles of a rotation matrix.

    Parameters
    ----------
    R : ndarray, shape (3, 3)
        Rotation matrix, body FRD to NED.

    Returns
    -------
    tuple of float
        ``(phi, theta, psi)``, rad, with theta in [-pi/2, pi/2].
    """
    theta = -math.asin(min(1.0, max(-1.0, float(R[2, 0]))))
    return math.atan2(R[2, 1], R[2, 2]), theta, math.atan2(R[1, 0], R[0, 0])


def euler_rates(R: np.ndarray, Rd: np.ndarray) -> np.ndarray:
    """Compute the Euler-angle rates from a rotation matrix and its rate.

    Differentiates the angle extraction of :func:`euler_from_rotation`, so no Euler-rate matrix is
    used; singular at ``theta = +-pi/2``.

    Parameters
    ----------
    R : ndarray, shape (3, 3)
        Rotation matrix, body FRD to NED.
    Rd : ndarray, shape (3, 3)
        Its time derivative, 1/s.

    Returns
    -------
    ndarray, shape (3,)
        ``(phi_d, theta_d, psi_d)``, rad/s.
    """
    phi_d = (R[2, 2] * Rd[2, 1] - R[2, 1] * Rd[2, 2]) / (R[2, 1] ** 2 + R[2, 2] ** 2)
    theta_d = -Rd[2, 0] / math.sqrt(1.0 - R[2, 0] ** 2)
    psi_d = (R[0, 0] * Rd[1, 0] - R[1, 0] * Rd[0, 0]) / (R[0, 0] ** 2 + R[1, 0] ** 2)
    return np.array([phi_d, theta_d, psi_d])


def quat_rotation_rate(quat: np.ndarray, quat_d: np.ndarray) -> np.ndarray:
    """Compute the rate of :func:`quat_to_rotation` along a quaternion derivative.

    Parameters
    ----------
    quat : array_like, shape (4,)
        Unit quaternion ``(w, x, y, z)``.
    quat_d : array_like, shape (4,)
        Its time derivative, 1/s.

    Returns
    -------
    ndarray, shape (3, 3)
        dR/dt, 1/s.
    """
    w, x, y, z = (float(c) for c in quat)
    wd, xd, yd, zd = (float(c) for c in quat_d)
    xy, xz, yz = xd * y + x * yd, xd * z + x * zd, yd * z + y * zd
    wx, wy, wz = wd * x + w * xd, wd * y + w * yd, wd * z + w * zd
    return 2.0 * np.array(
        [
            [-2 * (y * yd + z * zd), xy - wz, xz + wy],
            [xy + wz, -2 * (x * xd + z * zd), yz - wx],
            [xz - wy, yz + wx, -2 * (x * xd + y * yd)],
        ]
    )


def skew(v: np.ndarray) -> np.ndarray:
    """Build the skew-symmetric matrix of a 3-vector.

    Parameters
    ----------
    v : array_like, shape (3,)
        The vector.

    Returns
    -------
    ndarray, shape (3, 3)
        ``S`` with ``S @ b == cross(v, b)``.
    """
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def cable_direction(alpha: float, beta: float) -> np.ndarray:
    """Compute the unit cable direction from vehicle to load, eq. 2.7.

    Parameters
    ----------
    alpha, beta : float
        The thesis' cable angles, rad.

    Returns
    -------
    ndarray, shape (3,)
        ``q = [sin b, -sin a cos b, cos a cos b]`` (NED).
    """
    sa, ca, sb, cb = math.sin(alpha), math.cos(alpha), math.sin(beta), math.cos(beta)
    return np.array([sb, -sa * cb, ca * cb])


def cable_direction_rate(alpha: float, beta: float, alpha_d: float, beta_d: float) -> np.ndarray:
    """Compute the time derivative of :func:`cable_direction`.

    Parameters
    ----------
    alpha, beta : float
        Cable angles, rad.
    alpha_d, beta_d : float
        Their rates, rad/s.

    Returns
    -------
    ndarray, shape (3,)
        dq/dt, 1/s.
    """
    sa, ca, sb, cb = math.sin(alpha), math.cos(alpha), math.sin(beta), math.cos(beta)
    return np.array(
        [cb * beta_d, -ca * cb * alpha_d + sa * sb * beta_d, -sa * cb * alpha_d - ca * sb * beta_d]
    )


def cable_angles(q: np.ndarray) -> tuple[float, float]:
    """Compute the thesis' cable angles of a cable direction.

    Parameters
    ----------
    q : array_like, shape (3,)
        Unit cable direction, vehicle to load (NED).

    Returns
    -------
    tuple of float
        ``(alpha, beta)``, rad.
    """
    beta = math.asin(min(1.0, max(-1.0, float(q[0]))))
    return math.atan2(-q[1], q[2]), beta


def cable_angle_rates(q: np.ndarray, qd: np.ndarray) -> tuple[float, float]:
    """Compute the cable angle rates from the cable direction and its rate.

    From ``alpha = atan2(-q2, q3)`` and ``beta = asin(q1)``; singular at ``cos(beta) = 0``.

    Parameters
    ----------
    q : array_like, shape (3,)
        Unit cable direction.
    qd : array_like, shape (3,)
        Its rate, 1/s.

    Returns
    -------
    tuple of float
        ``(alpha_d, beta_d)``, rad/s.
    """
    rho2 = q[1] * q[1] + q[2] * q[2]  # cos(beta)^2
    alpha_d = (q[1] * qd[2] - q[2] * qd[1]) / rho2
    return alpha_d, qd[0] / math.sqrt(rho2)


def cable_angle_accels(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> tuple[float, float]:
    """Compute the cable angle accelerations from the cable direction and its derivatives.

    Second derivatives of the maps in :func:`cable_angle_rates`.

    Parameters
    ----------
    q : array_like, shape (3,)
        Unit cable direction.
    qd : array_like, shape (3,)
        Its rate, 1/s.
    qdd : array_like, shape (3,)
        Its second derivative, 1/s^2.

    Returns
    -------
    tuple of float
        ``(alpha_dd, beta_dd)``, rad/s^2.
    """
    rho2 = q[1] * q[1] + q[2] * q[2]
    alpha_d, beta_d = cable_angle_rates(q, qd)
    # alpha = atan2(y, x) with y = -q2, x = q3
    x, y, xd, yd, xdd, ydd = q[2], -q[1], qd[2], -qd[1], qdd[2], -qdd[1]
    alpha_dd = (x * ydd - y * xdd) / rho2 - 2.0 * alpha_d * (x * xd + y * yd) / rho2
    # q1 = sin(beta): q1'' = cos(beta) beta'' - sin(beta) beta'^2
    beta_dd = (qdd[0] + q[0] * beta_d * beta_d) / math.sqrt(rho2)
    return alpha_dd, beta_dd
