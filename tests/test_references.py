"""The project's own rotations, step metrics and gain designs against independent libraries.

Quaternions, rotation matrices, ZYX Euler angles and cable angles (``sim_bridge.frames``,
``offboard.flight.estimation``) against ``scipy.spatial.transform.Rotation``; the settling time
and overshoot of ``step_metrics``, the pole placement, the LQR gains and the offset response of
``offboard.control.gains`` against python-control (``control.step_info``, ``control.place``,
``control.lqr``, ``control.initial_response``).
"""

from __future__ import annotations

import math

import control
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from offboard.control.gains import (
    chain_matrices,
    design_channel,
    gains_from_poles,
    lqr_channel,
    offset_response,
)
from offboard.control.interface import step_metrics
from offboard.flight import estimation
from sim_bridge import frames

RNG_SEED = 20


def _random_rotations(n: int) -> Rotation:
    return Rotation.random(n, random_state=RNG_SEED)


def _wxyz(r: Rotation) -> np.ndarray:
    """scipy's scalar-last quaternion as the project's (w, x, y, z)."""
    x, y, z, w = r.as_quat()
    return np.array([w, x, y, z])


# ----------------------------------------------------------------------------- rotations
@pytest.mark.parametrize("quat_to_rotation", [frames.quat_to_rotation,
                                              estimation.quat_to_rotation],
                         ids=["frames", "estimation"])
def test_rotation_matrix_of_a_quaternion(quat_to_rotation) -> None:
    for r in _random_rotations(200):
        np.testing.assert_allclose(quat_to_rotation(_wxyz(r)), r.as_matrix(), atol=1e-14)


def test_rotate_is_the_rotation_of_a_body_vector() -> None:
    rng = np.random.default_rng(RNG_SEED)
    for r in _random_rotations(200):
        v = rng.normal(size=3)
        np.testing.assert_allclose(estimation.rotate(tuple(_wxyz(r)), tuple(v)), r.apply(v),
                                   atol=1e-14)


def test_zyx_euler_angles_of_quaternions_and_matrices() -> None:
    """scipy's intrinsic "ZYX" sequence is R = Rz(psi) Ry(theta) Rx(phi), the thesis' (2.2)."""
    for r in _random_rotations(200):
        psi, theta, phi = r.as_euler("ZYX")
        q = _wxyz(r)
        assert estimation.euler_zyx(q) == pytest.approx((phi, theta, psi), abs=1e-12)
        assert estimation.euler_zyx(3.0 * q) == pytest.approx((phi, theta, psi), abs=1e-12)
        assert frames.euler_from_rotation(r.as_matrix()) == pytest.approx((phi, theta, psi),
                                                                          abs=1e-12)
        got = frames.quat_from_euler(phi, theta, psi)
        want = Rotation.from_euler("ZYX", [psi, theta, phi])
        np.testing.assert_allclose(frames.quat_to_rotation(got), want.as_matrix(), atol=1e-14)
        assert abs(abs(got @ _wxyz(want)) - 1.0) < 1e-14  # the same quaternion up to sign


def test_rotation_and_euler_rates_along_a_body_rate() -> None:
    """R(t) = R0 exp(t [w]x) (body rates w): the quaternion's rotation rate is R0 [w]x, and the
    Euler-angle rates are the derivatives of scipy's angles along that motion."""
    rng = np.random.default_rng(RNG_SEED)
    h = 1e-6
    for r in _random_rotations(100):
        if abs(r.as_euler("ZYX")[1]) > 1.4:  # keep away from theta = +-90 deg
            continue
        w = rng.normal(size=3)
        q = _wxyz(r)
        qd = 0.5 * np.array([-q[1:] @ w, *(q[0] * w + np.cross(q[1:], w))])  # q (x) [0, w] / 2
        Rd = frames.quat_rotation_rate(q, qd)
        np.testing.assert_allclose(Rd, r.as_matrix() @ frames.skew(w), atol=1e-12)
        ahead, behind = (r * Rotation.from_rotvec(s * h * w) for s in (1.0, -1.0))
        want = (ahead.as_euler("ZYX") - behind.as_euler("ZYX"))[::-1] / (2 * h)
        np.testing.assert_allclose(frames.euler_rates(r.as_matrix(), Rd), want, atol=1e-6)


def test_cable_direction_is_the_thesis_rotation_of_the_vertical() -> None:
    """q = Rx(alpha) Ry(beta) e3 (thesis eq. 2.7), and the angles read back from q."""
    rng = np.random.default_rng(RNG_SEED)
    L = 1.3
    for alpha, beta in zip(rng.uniform(-3.0, 3.0, 100), rng.uniform(-1.5, 1.5, 100)):
        q = Rotation.from_euler("XY", [alpha, beta]).apply([0.0, 0.0, 1.0])
        np.testing.assert_allclose(frames.cable_direction(alpha, beta), q, atol=1e-15)
        assert frames.cable_angles(q) == pytest.approx((alpha, beta), abs=1e-12)
        p_vehicle = rng.normal(size=3)
        a, b, *_ = estimation.cable_angles(p_vehicle, np.zeros(3), p_vehicle + L * q,
                                           np.zeros(3), L)
        assert (a, b) == pytest.approx((alpha, beta), abs=1e-12)


# ----------------------------------------------------------------------------- step metrics
def _second_order(zeta: float, wn: float, t: np.ndarray) -> np.ndarray:
    sys = control.tf([wn * wn], [1.0, 2.0 * zeta * wn, wn * wn])
    return control.step_response(sys, T=t).outputs


@pytest.mark.parametrize("zeta, wn, band", [(0.5, 2.0, 0.1), (0.2, 1.0, 0.02), (0.9, 3.0, 0.05),
                                            (1.0, 1.5, 0.1)])
def test_step_metrics_match_step_info(zeta: float, wn: float, band: float) -> None:
    """step_metrics of the error e = 1 - y of a unit step response y is step_info's settling
    time (same band, ``SettlingTimeThreshold``) and overshoot (a fraction, not %)."""
    t = np.linspace(0.0, 30.0, 6001)
    y = _second_order(zeta, wn, t)
    info = control.step_info(y, T=t, SettlingTimeThreshold=band, yfinal=1.0)
    settling, overshoot = step_metrics(t, 1.0 - y, band=band)
    assert settling == pytest.approx(info["SettlingTime"], abs=1e-12)
    assert 100.0 * overshoot == pytest.approx(info["Overshoot"], abs=1e-9)
    # the same along a negative error: the metrics are relative to |e(0)|
    assert step_metrics(t, y - 1.0, band=band) == pytest.approx((settling, overshoot))


# ----------------------------------------------------------------------------- gains
def _closed_loop(K: np.ndarray) -> np.ndarray:
    A, B = chain_matrices(K.size)
    return A + B @ K[None, :]


def _initial_response(K: np.ndarray, t: np.ndarray, integral: bool) -> np.ndarray:
    """e(t)/e0 from python-control's simulation of the closed chain from the offset."""
    n = K.size
    idx = 1 if integral else 0
    z0 = np.zeros(n)
    z0[idx] = 1.0
    C = np.zeros((1, n))
    C[0, idx] = 1.0
    sys = control.ss(_closed_loop(K), np.zeros((n, 1)), C, 0.0)
    return control.initial_response(sys, T=t, X0=z0).outputs


@pytest.fixture(scope="module")
def designs() -> dict[str, object]:
    return {"spec": design_channel(7, 3.0, 0.15),
            "tracking": design_channel(7, 3.0, 0.15, slow_integral=0.3),
            "yaw": design_channel(2, 3.0, 0.15, integral=False)}


@pytest.mark.parametrize("name", ["spec", "tracking", "yaw"])
def test_pole_placement_matches_control_place(designs, name: str) -> None:
    d = designs[name]
    A, B = chain_matrices(d.K.size)
    K_place = control.place(A, B, d.poles)  # eig(A - B K) = poles
    np.testing.assert_allclose(gains_from_poles(d.poles), -K_place.ravel(), rtol=1e-8)
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(_closed_loop(d.K))),
                               np.sort_complex(d.poles), rtol=1e-6)


@pytest.mark.parametrize("name", ["spec", "tracking", "yaw"])
def test_design_meets_its_spec_by_control_step_info(designs, name: str) -> None:
    """The offset response, simulated by python-control and measured by step_info (10 %
    band), has the settling time and overshoot the design reports."""
    d = designs[name]
    integral = name != "yaw"
    t = np.linspace(0.0, 18.0, 3000)
    e = _initial_response(d.K, t, integral)
    np.testing.assert_allclose(offset_response(d.K, t, integral), e, atol=1e-10)
    info = control.step_info(1.0 - e, T=t, SettlingTimeThreshold=0.1, yfinal=1.0)
    assert info["SettlingTime"] == pytest.approx(d.settling, abs=1e-9)
    assert info["Overshoot"] == pytest.approx(100.0 * d.overshoot, abs=1e-6)


@pytest.mark.parametrize("order, integral", [(7, True), (2, False)])
def test_lqr_matches_control_lqr(order: int, integral: bool) -> None:
    A, B = chain_matrices(order)
    K, _, _ = control.lqr(A, B, np.eye(order), np.eye(1))
    np.testing.assert_allclose(lqr_channel(order, integral=integral).K, -np.ravel(K),
                               rtol=1e-8)


def test_offset_response_with_repeated_poles() -> None:
    """Repeated closed-loop poles (a defective A_cl, where a modal decomposition fails):
    a double pole against (1 + a t) exp(-a t), and a 4-fold pole with the integral state
    against python-control; unevenly spaced times too."""
    a = 1.7
    t = np.linspace(0.0, 8.0, 801)
    K2 = gains_from_poles(np.array([-a, -a]))
    np.testing.assert_allclose(offset_response(K2, t, integral=False),
                               (1.0 + a * t) * np.exp(-a * t), atol=1e-12)
    K4 = gains_from_poles(np.full(4, -2.0))
    np.testing.assert_allclose(offset_response(K4, t), _initial_response(K4, t, True),
                               atol=1e-10)
    uneven = np.sort(np.random.default_rng(RNG_SEED).uniform(0.0, 8.0, 50))
    np.testing.assert_allclose(offset_response(K2, uneven, integral=False),
                               (1.0 + a * uneven) * np.exp(-a * uneven), atol=1e-12)
    assert math.isfinite(step_metrics(t, offset_response(K4, t))[0])
    with pytest.raises(ValueError, match="non-decreasing"):
        offset_response(K2, t[::-1], integral=False)
