"""Mixer: geometry and signs against PX4, inverse/desaturation, safety of the output."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mixer import Rotors, effectiveness_matrix, forward, inverse, mixer_for, pwm_us

ROTORS = Rotors()  # default airframe: quad X, 45°, 0.25 m, K_u 8 N, K_tau 0.1 N·m


def px4_effectiveness(px, py, ct, km):
    """PX4's 6×n effectiveness, built as ActuatorEffectivenessRotors does: thrust = ct·axis,
    moment = ct·(r × axis) − ct·km·axis with axis = (0, 0, −1); rows Mx, My, Mz, Fx, Fy, Fz."""
    axis = np.array([0.0, 0.0, -1.0])
    cols = []
    for x, y, c, k in zip(px, py, ct, km, strict=True):
        r = np.array([x, y, 0.0])
        moment = c * np.cross(r, axis) - c * k * axis
        cols.append(np.concatenate([moment, c * axis]))
    return np.array(cols).T


def ours_in_px4_rows(B):
    """Our [ū, τ1, τ2, τ3] rows as PX4's [Mx, My, Mz, Fz] (ū is the thrust magnitude, −Fz)."""
    return np.vstack([B[1], B[2], B[3], -B[0]])


def test_effectiveness_equals_px4_quad_x():
    # PX4 quad X parameters CA_ROTORn_PX/PY (a non-square frame, so Θ != 45° and a
    # roll/pitch cos/sin mix-up would show) and CA_ROTORn_KM (+ for CCW rotors 0 and 1).
    px, py = [0.15, -0.15, 0.15, -0.15], [0.25, -0.25, -0.25, 0.25]
    km = [0.05, 0.05, -0.05, -0.05]
    ct = 6.5
    rotors = Rotors(configuration="x", arm_length=math.hypot(0.15, 0.25),
                    arm_angle_deg=math.degrees(math.atan2(0.25, 0.15)), k_u=ct, k_tau=0.05 * ct)
    E = px4_effectiveness(px, py, [ct] * 4, km)
    assert np.allclose(E[3:5], 0.0)
    np.testing.assert_allclose(ours_in_px4_rows(effectiveness_matrix(rotors)),
                               E[[0, 1, 2, 5]], atol=1e-12)


def test_effectiveness_equals_px4_quad_plus():
    # PX4 quad +: motor 1 right CCW, 2 left CCW, 3 front CW, 4 rear CW.
    ell, ct, km = 0.2, 5.0, 0.04
    rotors = Rotors(configuration="+", arm_length=ell, k_u=ct, k_tau=km * ct)
    E = px4_effectiveness([0, 0, ell, -ell], [ell, -ell, 0, 0], [ct] * 4, [km, km, -km, -km])
    np.testing.assert_allclose(ours_in_px4_rows(effectiveness_matrix(rotors)),
                               E[[0, 1, 2, 5]], atol=1e-12)


def test_signs_from_geometry():
    B = effectiveness_matrix(ROTORS)
    # Motor 1 (front-right, CCW): lifts the right side (roll left, τ1 < 0), the front
    # (pitch up, τ2 > 0) and its reaction torque turns the body clockwise from above (τ3 > 0).
    assert B[0, 0] == pytest.approx(8.0)
    assert B[1, 0] < 0 < B[2, 0] and B[3, 0] > 0
    # Motor 3 (front-left, CW): roll right, pitch up, yaw left.
    assert B[1, 2] > 0 and B[2, 2] > 0 and B[3, 2] < 0


def test_thesis_eq_2_4_differs_only_in_yaw_sign_at_45_degrees():
    ku, kt, ell, c = ROTORS.k_u, ROTORS.k_tau, ROTORS.arm_length, math.cos(math.pi / 4)
    thesis = np.array([[ku, ku, ku, ku],
                       [-c * ku * ell, c * ku * ell, c * ku * ell, -c * ku * ell],
                       [c * ku * ell, -c * ku * ell, c * ku * ell, -c * ku * ell],
                       [-kt, -kt, kt, kt]])
    B = effectiveness_matrix(ROTORS)
    np.testing.assert_allclose(B[:3], thesis[:3], atol=1e-12)
    np.testing.assert_allclose(B[3], -thesis[3], atol=1e-12)


def test_roll_row_follows_sin_of_arm_angle():
    r = Rotors(arm_angle_deg=30.0)
    B = effectiveness_matrix(r)
    s, c = math.sin(math.radians(30)), math.cos(math.radians(30))
    np.testing.assert_allclose(B[1], r.k_u * r.arm_length * s * np.array([-1, 1, 1, -1]))
    np.testing.assert_allclose(B[2], r.k_u * r.arm_length * c * np.array([1, -1, 1, -1]))


@pytest.mark.parametrize("rotors", [ROTORS, Rotors(configuration="+"),
                                    Rotors(arm_angle_deg=60.0, k_u=5.0, k_tau=0.02)])
def test_forward_inverse_identity_inside_feasible_set(rotors):
    rng = np.random.default_rng(1)
    B = effectiveness_matrix(rotors)
    for y in rng.uniform(0.0, 1.0, size=(500, 4)):
        u = B @ y
        res = inverse(u, rotors)
        assert not res.saturated
        np.testing.assert_allclose(res.W ** 2, y, atol=1e-9)
        np.testing.assert_allclose(forward(res.W, rotors), u, atol=1e-9)
        np.testing.assert_allclose(res.achieved, u, atol=1e-9)
        np.testing.assert_allclose(res.deficit, 0.0, atol=1e-9)


def test_output_always_finite_and_in_range():
    rng = np.random.default_rng(2)
    specials = [np.nan, np.inf, -np.inf, 1e308, -1e308, 5e-324, 0.0]
    for _ in range(3000):
        u = rng.normal(size=4) * 10.0 ** rng.integers(-3, 300, size=4)
        if rng.random() < 0.3:
            u[rng.integers(0, 4)] = specials[rng.integers(0, len(specials))]
        res = inverse(u, ROTORS)
        for arr in (res.W, res.pwm_us, res.achieved):
            assert np.all(np.isfinite(arr))
        assert np.all((res.W >= 0.0) & (res.W <= 1.0))
        assert np.all((res.pwm_us >= ROTORS.pwm_min) & (res.pwm_us <= ROTORS.pwm_max))
        assert res.nonfinite_input == (not np.all(np.isfinite(u)))


def test_commands_are_the_inverse_without_its_arrays():
    # the flight's per-step path must give exactly what inverse() gives, saturating or not
    m = mixer_for(ROTORS)
    rng = np.random.default_rng(5)
    specials = [np.nan, np.inf, 0.0, 1e308]
    saturated = 0
    for _ in range(3000):
        u = np.array([16.0, 0.0, 0.0, 0.0]) + rng.normal(size=4) * [6.0, 0.8, 0.8, 0.1]
        if rng.random() < 0.1:
            u[rng.integers(0, 4)] = specials[rng.integers(0, len(specials))]
        W, sat = m.commands(u)
        res = m.inverse(u)
        assert type(W) is list and len(W) == 4
        assert res.W.tolist() == W and res.saturated == sat
        saturated += sat
    assert 300 < saturated < 2700  # both branches exercised


@pytest.mark.parametrize("bad", [[np.nan, 0, 0, 0], [16, np.inf, 0, 0], [16, 0, 0, -np.inf]])
def test_nonfinite_request_stops_motors(bad):
    res = inverse(bad, ROTORS)
    assert res.nonfinite_input and res.saturated
    np.testing.assert_array_equal(res.W, 0.0)
    np.testing.assert_array_equal(res.pwm_us, ROTORS.pwm_min)
    np.testing.assert_array_equal(res.achieved, 0.0)


def test_yaw_is_given_up_first():
    # Thrust and roll/pitch feasible, yaw far beyond what is left.
    u = np.array([16.0, 0.3, -0.2, 1.0])
    res = inverse(u, ROTORS)
    assert res.saturated
    np.testing.assert_allclose(res.achieved[:3], u[:3], atol=1e-12)
    assert 0.0 < res.achieved[3] < u[3]
    assert res.yaw_scale == pytest.approx(res.achieved[3] / u[3])
    assert res.roll_pitch_scale == 1.0 and res.thrust_scale == 1.0
    # Maximal: a little more yaw on top of the result leaves [0, 1]².
    A = np.linalg.inv(effectiveness_matrix(ROTORS))
    y = res.W ** 2 + A @ np.array([0, 0, 0, 1e-6])
    assert np.any(y > 1.0) or np.any(y < 0.0)


def test_roll_pitch_scaled_together_and_thrust_kept():
    u = np.array([30.0, 2.0, 1.0, 0.05])
    res = inverse(u, ROTORS)
    assert res.saturated
    assert res.achieved[0] == pytest.approx(30.0)
    s = res.roll_pitch_scale
    assert 0.0 < s < 1.0
    np.testing.assert_allclose(res.achieved[1:3], s * u[1:3], atol=1e-12)  # direction kept
    assert res.achieved[3] == pytest.approx(res.yaw_scale * u[3])
    # Maximal: with 0.1 % more roll/pitch no yaw in [0, τ3] keeps the motors in range.
    A = np.linalg.inv(effectiveness_matrix(ROTORS))
    for t in np.linspace(0.0, 1.0, 201):
        y = A @ np.array([30.0, *(s * 1.001 * u[1:3]), t * u[3]])
        assert np.any(y > 1.0) or np.any(y < 0.0)


def test_yaw_used_to_reach_roll_pitch():
    # Full roll/pitch is out of range without yaw but in range with the requested yaw:
    # the request is feasible and must be met exactly.
    B = effectiveness_matrix(ROTORS)
    y = np.array([1.0, 1.0, 1.0, 0.0])
    u = B @ y
    A = np.linalg.inv(B)
    no_yaw = A @ np.array([*u[:3], 0.0])
    assert np.any(no_yaw > 1.0) or np.any(no_yaw < 0.0)
    res = inverse(u, ROTORS)
    assert not res.saturated
    np.testing.assert_allclose(res.achieved, u, atol=1e-12)


@pytest.mark.parametrize("thrust, kept", [(100.0, 32.0), (-5.0, 0.0)])
def test_thrust_clipped_to_range(thrust, kept):
    res = inverse([thrust, 0.1, 0.1, 0.01], ROTORS)
    assert res.saturated
    assert res.achieved[0] == pytest.approx(kept)
    np.testing.assert_allclose(res.achieved[1:], 0.0, atol=1e-12)


def test_pwm_scaling():
    r = Rotors(pwm_min=1100.0, pwm_max=1900.0)
    W = np.array([0.0, 0.25, 0.5, 1.0])
    np.testing.assert_allclose(pwm_us(W, r), [1100.0, 1300.0, 1500.0, 1900.0])
    res = inverse([10.0, 0.0, 0.0, 0.0], r)
    np.testing.assert_allclose(res.pwm_us, 1100.0 + 800.0 * res.W)


def test_forward_clips_commands_like_an_esc():
    np.testing.assert_allclose(forward(np.array([2.0, 2.0, 2.0, 2.0]), ROTORS),
                               [32.0, 0.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(forward(np.array([-1.0] * 4), ROTORS), 0.0)


def test_mixer_is_built_once_per_rotor_set():
    m = mixer_for(ROTORS)
    inverse(np.array([15.7, 0.1, -0.2, 0.05]), ROTORS)
    assert mixer_for(ROTORS) is m
