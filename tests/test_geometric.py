"""The geometric baseline on the independent plant: trim, stabilization, tracking, guards."""

from __future__ import annotations

import math

import numpy as np
import pytest

from airframe import Body
from offboard.control.geometric import (
    GeometricController,
    GeometricGains,
    attitude_command,
    rotation_zyx,
)
from offboard.control.interface import ControlOutput, simulate, step_metrics
from offboard.control.trajectory import hold, thesis_tracking
from sim_bridge.physics import SlungLoadPlant

BODY = Body()


def _plant() -> SlungLoadPlant:
    return SlungLoadPlant(physics_rate_hz=1000.0, ground_z=None)


def _at_rest(p0) -> np.ndarray:
    x = np.zeros(16)
    x[:3] = p0
    return x


def test_hover_is_the_trim():
    for p in ((0.0, 0.0, 0.0), (2.0, -1.0, -5.0)):
        c = GeometricController(BODY, hold(p))
        c.reset(0.0, _at_rest(p))
        out = c(0.0, _at_rest(p))
        np.testing.assert_allclose(out.u, [(BODY.m_q + BODY.m_p) * BODY.g, 0, 0, 0], atol=1e-12)
        assert not out.degraded and out.status == ""


def test_attitude_command_has_the_reference_yaw_and_thrust_axis():
    rng = np.random.default_rng(0)
    for _ in range(50):
        b3 = rng.normal(size=3) * [1, 1, 0.2] + [0, 0, 1.0]  # pointing down: upright
        b3 /= np.linalg.norm(b3)
        psi = rng.uniform(-math.pi, math.pi)
        Rc = attitude_command(b3, psi)
        np.testing.assert_allclose(Rc.T @ Rc, np.eye(3), atol=1e-12)
        assert np.linalg.det(Rc) == pytest.approx(1.0)
        np.testing.assert_allclose(Rc[:, 2], b3, atol=1e-12)
        assert math.atan2(Rc[1, 0], Rc[0, 0]) == pytest.approx(psi, abs=1e-12)
        theta = -math.asin(Rc[2, 0])
        phi = math.atan2(Rc[2, 1], Rc[2, 2])
        np.testing.assert_allclose(rotation_zyx(phi, theta, psi), Rc, atol=1e-12)


def test_near_start_converges_on_the_independent_plant():
    """Thesis stabilize-near: rest at p(0) = [1, 1, 2] m, y_d = 0."""
    c = GeometricController(BODY, hold((0.0, 0.0, 0.0)))
    run = simulate(c, _plant(), _at_rest((1.0, 1.0, 2.0)), 15.0)
    err = np.linalg.norm(run.x[:, :3], axis=1)
    assert err[-1] < 1e-4  # measured 5e-5 m
    assert np.max(err[run.t >= 10.0]) < 3e-3  # measured 1.8 mm
    for i, (ts_max, os_max) in enumerate(((3.4, 0.15), (3.4, 0.15), (3.3, 0.17))):
        ts, os = step_metrics(run.t, run.x[:, i])  # measured 3.37 s / 14.5 % (p3 3.24 / 16.7)
        assert ts < ts_max and os < os_max
    assert np.max(np.abs(run.x[:, 7])) < 0.02  # yaw stays put: measured 14 mrad
    assert not run.degraded.any()


def test_tracks_the_thesis_reference():
    traj = thesis_tracking()
    c = GeometricController(BODY, traj)
    run = simulate(c, _plant(), np.zeros(16), 20.0)
    yd = np.array([traj(t)[:, 0] for t in run.t])
    err = np.abs(run.x[:, [0, 1, 2, 7]] - yd)
    late = run.t >= 12.0
    # measured 2 mm, 11 mm, 1.4 mm: the filtered part of the command derivatives lags
    assert np.all(np.max(err[late, :3], axis=0) < [0.003, 0.013, 0.002])
    assert np.max(err[late, 3]) < 6e-4  # rad, measured 0.31 mrad
    assert np.min(run.u[:, 0]) > 10.0 and not run.degraded.any()


def test_invalid_state_gives_a_finite_degraded_hover():
    c = GeometricController(BODY, hold((0.0, 0.0, 0.0)))
    x = _at_rest((1.0, 0.0, 0.0))
    c.reset(0.0, x)
    for bad in (math.nan, math.inf):
        y = x.copy()
        y[6] = bad
        out = c(0.004, y)
        assert isinstance(out, ControlOutput)
        assert out.degraded and out.status == "invalid state"
        assert np.all(np.isfinite(out.u)) and out.u[0] == pytest.approx(17.2656)
    good = c(0.008, x)
    assert not good.degraded and np.all(np.isfinite(good.u))


def test_thrust_saturates_at_zero():
    """A target far below asks for a downward force: thrust 0, flagged."""
    c = GeometricController(BODY, hold((0.0, 0.0, 100.0)))
    c.reset(0.0, np.zeros(16))
    out = c(0.0, np.zeros(16))
    assert out.u[0] == 0.0 and out.degraded and "saturated" in out.status


def test_bad_gains_and_rate():
    with pytest.raises(ValueError, match="k_x"):
        GeometricGains(k_x=-1.0)
    with pytest.raises(ValueError, match="filter_hz"):
        GeometricGains(filter_hz=math.nan)
    with pytest.raises(ValueError, match="rate_hz"):
        GeometricController(BODY, hold((0, 0, 0)), rate_hz=0.0)
