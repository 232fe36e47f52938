"""Reference trajectories: analytic derivatives against sympy, joints, input checks."""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp

from offboard.control import trajectory as tr

T = sp.Symbol("t", real=True)


def _symbolic_check(traj: tr.Trajectory, exprs: list[sp.Expr], times: np.ndarray) -> None:
    """traj(t)[:, k] equals the k-th derivative of ``exprs`` at ``times``."""
    derivs = [[sp.lambdify(T, sp.diff(e, T, k)) for k in range(7)] for e in exprs]
    for t in times:
        got = traj(float(t))
        want = np.array([[float(f(t)) for f in row] for row in derivs])
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)


def test_thesis_tracking_is_eq_3_19():
    exprs = [-1.5 * sp.sin(sp.pi * T / 4) + 1, 0.75 * sp.sin(sp.pi * T / 2),
             2 * sp.sin(sp.pi * T / 4) - 3, 0.01 * T]  # fmt: skip
    traj = tr.thesis_tracking()
    assert traj.duration == math.inf
    _symbolic_check(traj, exprs, np.random.default_rng(1).uniform(0, 40, 8))


def test_figure8_options():
    c, a, period = (2.0, -1.0, -5.0), (0.5, 1.0, -0.3), 6.0
    w = 2 * sp.pi / period
    exprs = [c[0] + a[0] * sp.sin(w * T), c[1] + a[1] * sp.sin(2 * w * T),
             c[2] + a[2] * sp.sin(w * T), sp.Float(0.7)]  # fmt: skip
    _symbolic_check(tr.figure8(c, a, period, yaw=0.7), exprs,
                    np.random.default_rng(2).uniform(-3, 30, 8))  # fmt: skip


def _sigma(s: sp.Expr) -> sp.Expr:
    return s**7 * sum(sp.binomial(6 + j, j) * (1 - s) ** j for j in range(7))


def test_point_to_point_against_sympy_and_rest_to_rest():
    start, end, dur = (1.0, -2.0, -1.0), (4.0, 0.5, -3.0), 5.0
    traj = tr.point_to_point(start, end, dur, yaw0=0.2, yaw1=-1.0)
    a, b = [*start, 0.2], [*end, -1.0]
    exprs = [a[i] + (b[i] - a[i]) * _sigma(T / dur) for i in range(4)]
    _symbolic_check(traj, exprs, np.random.default_rng(3).uniform(0, dur, 8))
    for t, val in ((0.0, a), (dur, b), (-1.0, a), (dur + 2.0, b)):
        y = traj(t)
        np.testing.assert_allclose(y[:, 0], val, atol=1e-12)
        np.testing.assert_allclose(y[:, 1:], 0.0, atol=1e-12)


@pytest.mark.slow
def test_figure8_ramp_starts_at_rest_and_matches_the_plain_curve_later():
    ramped = tr.figure8(ramp=4.0)
    y0 = ramped(0.0)
    np.testing.assert_allclose(y0[:, 0], [1.0, 0.0, -3.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(y0[:, 1:], 0.0, atol=1e-12)
    r = tr.blend  # the ramp r(t) times the plain curve's sinusoids (Leibniz) against sympy:
    assert r(2.0, 4.0)[0] == pytest.approx(0.5)
    exprs = [1 - 1.5 * _sigma(T / 4) * sp.sin(sp.pi * T / 4),
             0.75 * _sigma(T / 4) * sp.sin(sp.pi * T / 2),
             -3 + 2 * _sigma(T / 4) * sp.sin(sp.pi * T / 4), sp.Integer(0)]  # fmt: skip
    _symbolic_check(ramped, exprs, np.random.default_rng(4).uniform(0, 4, 6))
    np.testing.assert_allclose(ramped(9.3), tr.figure8()(9.3), atol=1e-12)


def test_numerical_differentiation_agrees():
    """Column k+1 is the time derivative of column k (central differences)."""
    h = 1e-4
    rng = np.random.default_rng(5)
    trajs = [tr.thesis_tracking(), tr.point_to_point((0, 0, 0), (1, 2, 3), 3.0, 0, 1),
             tr.figure8((0, 0, -2), ramp=2.0)]  # fmt: skip
    for traj in trajs:
        for t in rng.uniform(0.1, 2.9, 5):
            num = (traj(t + h) - traj(t - h)) / (2 * h)
            scale = np.maximum(1.0, np.abs(traj(t)[:, 1:]))
            np.testing.assert_array_less(np.abs(num[:, :-1] - traj(t)[:, 1:]) / scale, 1e-5)


def test_hold_and_setpoint():
    for f in (tr.hold, tr.setpoint):
        y = f((1.0, 2.0, -3.0), yaw=0.5)(12.0)
        assert y.shape == (4, 7)
        np.testing.assert_array_equal(y[:, 0], [1.0, 2.0, -3.0, 0.5])
        np.testing.assert_array_equal(y[:, 1:], 0.0)
        assert f((0, 0, 0)).duration == math.inf


def test_transfer_then_figure8_is_continuous():
    f8 = tr.figure8(center=(1.0, 0.0, -3.0), ramp=4.0, duration=20.0)
    plan = tr.chain([tr.point_to_point((0, 0, 0), (1.0, 0.0, -3.0), 6.0), f8])
    assert plan.duration == 26.0
    eps = 1e-9
    np.testing.assert_allclose(plan(6.0 - eps), plan(6.0 + eps), atol=1e-6)
    np.testing.assert_allclose(plan(6.0 + 3.0), f8(3.0))
    later = tr.shifted(tr.figure8(), 26.0)
    np.testing.assert_allclose(later(30.0), tr.figure8()(4.0))
    assert later.duration == math.inf


def test_chain_rejects_a_jump_unless_allowed():
    a = tr.point_to_point((0, 0, 0), (1, 0, 0), 2.0)
    with pytest.raises(ValueError, match="segments 0 and 1 do not join: output 1"):
        tr.chain([a, tr.hold((1.0, 0.5, 0.0))])
    steps = tr.chain([tr.setpoint((0, 0, 0), duration=1.0), tr.setpoint((1, 0, 0))],
                     continuous=False)  # fmt: skip
    assert steps(0.5)[0, 0] == 0.0 and steps(1.5)[0, 0] == 1.0
    with pytest.raises(ValueError, match="finite duration"):
        tr.chain([tr.hold((0, 0, 0)), a])
    with pytest.raises(ValueError, match="at least one"):
        tr.chain([])


@pytest.mark.parametrize("make, match", [
    (lambda: tr.hold((math.nan, 0, 0)), "position must be 3 finite"),
    (lambda: tr.setpoint((0, 0)), "position must be 3 finite"),
    (lambda: tr.hold((0, 0, 0), yaw=math.inf), "yaw must be finite"),
    (lambda: tr.point_to_point((0, 0, 0), (1, 1, 1), 0.0), "duration must be > 0"),
    (lambda: tr.point_to_point((0, 0, 0), (1, 1, 1), -2.0), "duration must be > 0"),
    (lambda: tr.point_to_point((0, 0, 0), (1, math.nan, 1), 2.0), "end must be 3 finite"),
    (lambda: tr.figure8(period=0.0), "period must be > 0"),
    (lambda: tr.figure8(ramp=-1.0), "ramp must be >= 0"),
    (lambda: tr.figure8(duration=-1.0), "duration must be > 0"),
    (lambda: tr.hold((0, 0, 0))(math.nan), "time must be finite"),
])  # fmt: skip
def test_bad_input(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def _all_kinds() -> dict[str, tr.Trajectory]:
    from offboard.flight.guidance import make_plan

    p0 = np.array([0.1, 0.2, -0.5])
    return {"hold": tr.hold((1.0, 2.0, -3.0), 0.3),
            "point_to_point": tr.point_to_point((0, 0, -1), (1, 2, -3), 4.0, 0.1, 0.5),
            "figure8": tr.thesis_tracking(), "faded": tr.figure8(ramp=3.0, duration=20.0),
            "shifted": tr.shifted(tr.figure8(ramp=2.0), 1.5),
            "plan": make_plan("figure8", None, 20.0, p0, 0.3).traj,
            "step": make_plan("setpoint", (1.0, 2.0, -3.0), 10.0, p0, 0.3).traj}


@pytest.mark.parametrize("name", sorted(_all_kinds()))
def test_sample_is_the_trajectory_at_each_time(name: str) -> None:
    """One vectorized pass gives what calls time by time give, before, inside and after every
    segment and fade (to 1e-9 relative: the blend's power series of degree 13 is summed in
    another order)."""
    traj = _all_kinds()[name]
    ts = np.concatenate([np.random.default_rng(3).uniform(-2.0, 30.0, 300),
                         [0.0, 1.0, 2.0, 3.0, 3.5, 4.0, 1e-12]])
    got = tr.sample(traj, ts)
    want = np.array([traj(float(t)) for t in ts])
    assert got.shape == (ts.size, 4, 7)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)


def test_sample_of_a_plain_callable_and_bad_times() -> None:
    class Plain:
        duration = math.inf

        def __call__(self, t: float) -> np.ndarray:
            return np.full((4, 7), t)

    np.testing.assert_array_equal(tr.sample(Plain(), [1.0, 2.0])[:, 0, 0], [1.0, 2.0])
    with pytest.raises(ValueError, match="finite"):
        tr.sample(tr.thesis_tracking(), [0.0, math.nan])
