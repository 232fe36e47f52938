"""Telemetry → thesis state x16: cable angles and rates, Euler angles, flags."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.flight.estimation import cable_angles, estimate, euler_zyx, quat_to_rotation


def _direction(alpha: float, beta: float) -> np.ndarray:
    return np.array([math.sin(beta), -math.sin(alpha) * math.cos(beta),
                     math.cos(alpha) * math.cos(beta)])


def _quat(phi: float, theta: float, psi: float) -> np.ndarray:
    cr, sr = math.cos(phi / 2), math.sin(phi / 2)
    cp, sp = math.cos(theta / 2), math.sin(theta / 2)
    cy, sy = math.cos(psi / 2), math.sin(psi / 2)
    return np.array([cy * cp * cr + sy * sp * sr, cy * cp * sr - sy * sp * cr,
                     cy * sp * cr + sy * cp * sr, sy * cp * cr - cy * sp * sr])


@pytest.mark.parametrize("alpha,beta,ad,bd", [
    (0.3, -0.2, 0.5, -1.1), (-1.2, 0.7, -0.3, 0.4), (2.5, 0.1, 1.0, 0.0), (0.0, 0.0, 0.0, 0.0)])
def test_cable_angles_and_rates_round_trip(alpha: float, beta: float, ad: float, bd: float) -> None:
    L, h = 1.3, 1e-6
    p = np.array([0.4, -2.0, -1.5])
    v = np.array([0.2, 0.1, -0.3])
    q = _direction(alpha, beta)
    qd = (_direction(alpha + ad * h, beta + bd * h)
          - _direction(alpha - ad * h, beta - bd * h)) / (2 * h)
    pbar, vbar = p - L * q, v - L * qd
    a, b, a_d, b_d, ratio, singular = cable_angles(pbar, vbar, p, v, L)
    assert (a, b) == pytest.approx((alpha, beta), abs=1e-12)
    assert (a_d, b_d) == pytest.approx((ad, bd), abs=1e-6)
    assert ratio == pytest.approx(1.0) and not singular


def test_euler_of_quaternion_and_rotation_agree() -> None:
    angles = (0.2, -0.4, 2.9)
    q = _quat(*angles)
    assert euler_zyx(q) == pytest.approx(angles, abs=1e-12)
    R = quat_to_rotation(q)
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-12)
    # thesis (2.2): R = Rz(psi) Ry(theta) Rx(phi); its third row gives -sin(theta)
    assert R[2, 0] == pytest.approx(-math.sin(angles[1]))


def test_estimate_layout_and_flags() -> None:
    L = 1.0
    q = _direction(0.1, 0.2)
    p = np.array([1.0, 2.0, -3.0])
    rates = np.array([0.01, -0.02, 0.03])
    e = estimate(_quat(0.05, -0.06, 0.7), rates, p - L * q, np.zeros(3), p, np.ones(3), L)
    assert e.x.shape == (16,)
    assert e.x[0:3] == pytest.approx(p)
    assert e.x[3:8] == pytest.approx([0.1, 0.2, 0.05, -0.06, 0.7])
    assert e.x[8:11] == pytest.approx(np.ones(3))
    assert e.x[13:16] == pytest.approx(rates)
    assert e.cable_angle == pytest.approx(math.acos(math.cos(0.1) * math.cos(0.2)))
    assert not e.slack and not e.singular
    # load resting on the ground half a cable below the vehicle: slack, direction still unit
    slack = estimate(_quat(0, 0, 0), rates, p - 0.5 * np.array([0, 0, 1.0]), np.zeros(3), p,
                     np.zeros(3), L)
    assert slack.slack and slack.cable_ratio == pytest.approx(0.5)
    assert slack.x[3:5] == pytest.approx([0.0, 0.0])
    # cable horizontal along x: beta = 90 deg, rates undefined -> flagged, finite
    sing = estimate(_quat(0, 0, 0), rates, p - np.array([L, 0, 0]), np.zeros(3), p,
                    np.array([0.0, 1.0, 0.0]), L)
    assert sing.singular and np.all(np.isfinite(sing.x))
