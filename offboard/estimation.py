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
from dataclasses import dataclass

import numpy as np

#: Cable counts as slack when the measured distance is below this fraction of L.
SLACK_RATIO = 0.98
#: |cos β| below this is treated as the pendulum-angle singularity.
SINGULAR_COS = 1e-3


@dataclass(frozen=True, slots=True)
class Estimate:
    """One state estimate.

    x: thesis state (16,). cable_ratio: measured vehicle–load distance / L. slack: the cable
    is not taut (ratio below :data:`SLACK_RATIO`). singular: cos β ≈ 0, the cable-angle rates
    are not defined (reported as 0). cable_angle: angle of the cable from the downward vertical,
    rad.
    """

    x: np.ndarray
    cable_ratio: float
    slack: bool
    singular: bool
    cable_angle: float


def quat_to_rotation(quat: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3), body FRD → NED, of a unit quaternion (w, x, y, z)."""
    w, x, y, z = (float(c) for c in quat)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def euler_zyx(quat: np.ndarray) -> tuple[float, float, float]:
    """ZYX Euler angles (φ, θ, ψ), rad, of a quaternion (w, x, y, z) (R = Rz(ψ) Ry(θ) Rx(φ))."""
    w, x, y, z = (float(c) for c in quat)
    n = w * w + x * x + y * y + z * z
    phi = math.atan2(2 * (w * x + y * z), n - 2 * (x * x + y * y))
    theta = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x) / n)))
    psi = math.atan2(2 * (w * z + x * y), n - 2 * (y * y + z * z))
    return phi, theta, psi


def cable_angles(p_vehicle: np.ndarray, v_vehicle: np.ndarray, p_load: np.ndarray,
                 v_load: np.ndarray, L: float) -> tuple[float, float, float, float, float, bool]:
    """(α, β, α̇, β̇, distance ratio, singular) of the cable from NED positions (m) and
    velocities (m/s) of vehicle and load and the cable length L (m); see the module docstring."""
    d = np.asarray(p_load, float) - np.asarray(p_vehicle, float)
    dist = math.sqrt(float(d @ d))
    if not dist > 1e-9:
        return 0.0, 0.0, 0.0, 0.0, 0.0, False
    q = d / dist
    dv = np.asarray(v_load, float) - np.asarray(v_vehicle, float)
    qd = (dv - q * float(q @ dv)) / dist  # rate of the unit direction
    q1, q2, q3 = (float(c) for c in q)
    beta = math.asin(max(-1.0, min(1.0, q1)))
    alpha = math.atan2(-q2, q3)
    cb = math.cos(beta)
    if abs(cb) < SINGULAR_COS:
        return alpha, beta, 0.0, 0.0, dist / L, True
    ca, sa = math.cos(alpha), math.sin(alpha)
    beta_d = float(qd[0]) / cb
    alpha_d = -(ca * float(qd[1]) + sa * float(qd[2])) / cb
    return alpha, beta, alpha_d, beta_d, dist / L, False


def estimate(quat: np.ndarray, rates: np.ndarray, p_vehicle: np.ndarray, v_vehicle: np.ndarray,
             p_load: np.ndarray, v_load: np.ndarray, L: float) -> Estimate:
    """The thesis state x16 from one set of measurements.

    quat: vehicle attitude (w, x, y, z), FRD → NED. rates: FRD body rates (3,), rad/s.
    p_vehicle, v_vehicle, p_load, v_load: NED positions (m) and velocities (m/s), (3,) each.
    L: cable length, m.
    """
    alpha, beta, alpha_d, beta_d, ratio, singular = cable_angles(
        p_vehicle, v_vehicle, p_load, v_load, L)
    phi, theta, psi = euler_zyx(quat)
    x = np.empty(16)
    x[0:3] = p_load
    x[3:8] = (alpha, beta, phi, theta, psi)
    x[8:11] = v_load
    x[11:13] = (alpha_d, beta_d)
    x[13:16] = rates
    tilt = math.acos(max(-1.0, min(1.0, math.cos(alpha) * math.cos(beta))))
    return Estimate(x, ratio, ratio < SLACK_RATIO, singular, tilt)
