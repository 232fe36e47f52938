"""The DEA tracking controller on the independent plant: thesis Chapter 3.

The figures held here are those of docs/thesis-reproduction.md (``sls reproduce all``, 500 Hz):
errors bounded at about 1.6 times the documented value, settling times, overshoots and margins
to their printed digits.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from airframe import load_airframe
from offboard.control.gains import design_channel, offset_response
from offboard.control.interface import step_metrics
from offboard.control.tracking import DEAController
from offboard.control.trajectory import hold
from offboard.reproduce import CASES, axis_metrics, case_gains, lti_deviation, simulate

AIRFRAME = load_airframe()
#: docs/thesis-reproduction.md, stabilize-far: 10 % settling (s) and overshoot of x, y, z
FAR_SETTLING, FAR_OVERSHOOT = (2.89, 2.89, 2.91), (0.149, 0.148, 0.151)


def test_hover_is_the_trim():
    ctrl = DEAController(AIRFRAME.body, hold((0.0, 0.0, 0.0)))
    out = ctrl(0.0, np.zeros(16))
    assert not out.degraded
    np.testing.assert_allclose(out.u, [ctrl.hover_thrust, 0, 0, 0], atol=1e-9)


def test_spec_design_meets_spec_on_the_lti_chain():
    d = design_channel(7, 3.0, 0.15)
    t = np.linspace(0, 18, 3000)
    ts, os_ = step_metrics(t, offset_response(d.K, t))
    assert ts == pytest.approx(3.0, abs=0.15) and os_ == pytest.approx(0.15, abs=0.01)
    assert np.all(d.poles.real < 0)


def _sorted_poles(poles: np.ndarray) -> np.ndarray:
    return np.sort_complex(np.round(poles, 3))


def test_designs_are_the_documented_ones():
    """The poles and offset responses docs/thesis-reproduction.md prints for both designs."""
    spec = design_channel(7, 3.0, 0.15)
    np.testing.assert_allclose(
        _sorted_poles(spec.poles),
        np.sort_complex([-6.547, -5.590, -4.633, -3.675, -1.355 + 2.357j, -1.355 - 2.357j,
                         -0.069]), atol=1e-9)
    yaw = design_channel(2, 3.0, 0.15, integral=False)
    np.testing.assert_allclose(_sorted_poles(yaw.poles),
                               np.sort_complex([-0.804 + 1.331j, -0.804 - 1.331j]), atol=1e-9)
    fast = design_channel(7, 3.0, 0.15, slow_integral=0.3)
    np.testing.assert_allclose(
        _sorted_poles(fast.poles),
        np.sort_complex([-11.980, -9.586, -7.192, -4.798, -2.380 + 0.339j, -2.380 - 0.339j,
                         -0.721]), atol=1e-9)
    assert fast.settling == pytest.approx(4.69, abs=0.005)
    assert fast.overshoot == pytest.approx(0.35, abs=0.005)


def _last_5_s(log: np.ndarray) -> np.ndarray:
    return log[log[:, 0] >= log[-1, 0] - 5.0]


@pytest.fixture(scope="module")
def far():
    return simulate("dea", CASES["stabilize-far"], AIRFRAME, rate_hz=500.0)  # 20 s


def test_stabilize_far_meets_the_spec(far):
    log, margins = far
    for (settle, overshoot), doc_settle, doc_overshoot in zip(axis_metrics(log), FAR_SETTLING,
                                                              FAR_OVERSHOOT):
        assert settle == pytest.approx(doc_settle, abs=0.01)
        assert overshoot == pytest.approx(doc_overshoot, abs=0.001)
    assert log[:, -1].sum() == 0  # never degraded
    # the slow integral mode: 126 mm still to go over the last 5 s
    assert np.max(np.abs(_last_5_s(log)[:, 13:16])) == pytest.approx(0.126, abs=0.001)
    # singular points (3.18), the far case being the tightest
    assert margins["min_thrust"] == pytest.approx(5.2, abs=0.05)
    assert margins["min_g_minus_xi1"] == pytest.approx(4.7, abs=0.05)
    for name, doc in (("min_cos_theta", 0.83), ("min_cos_beta", 0.84), ("min_cos_phi", 0.87),
                      ("min_cable_thrust", 0.59)):
        assert margins[name] == pytest.approx(doc, abs=0.005), name


def test_error_follows_the_designed_lti_loop(far):
    """The only difference is the discrete-time implementation: 6.3 mm at 500 Hz, half of it
    when the rate doubles."""
    log, _ = far
    gains = case_gains(CASES["stabilize-far"])
    at_500 = lti_deviation(log, gains, (3.0, 3.0, 4.0))
    assert at_500 < 0.01
    fine, _ = simulate("dea", CASES["stabilize-far"], AIRFRAME, rate_hz=1000.0, duration=8.0)
    assert lti_deviation(fine, gains, (3.0, 3.0, 4.0)) / at_500 == pytest.approx(0.5, abs=0.05)


def test_stabilize_near_has_the_smaller_transient(far):
    near, _ = simulate("dea", CASES["stabilize-near"], AIRFRAME, rate_hz=500.0)  # 20 s
    far_log, _ = far
    assert np.max(np.abs(near[:, 13:16])) < np.max(np.abs(far_log[:, 13:16]))
    # exponential stability: the same error shape scaled by the initial offset
    np.testing.assert_allclose(near[:, 13] / 1.0, far_log[:, 13] / 3.0, atol=0.01)
    for (settle, overshoot), doc_overshoot in zip(axis_metrics(near), (0.150, 0.150, 0.151)):
        assert settle == pytest.approx(2.90, abs=0.01)
        assert overshoot == pytest.approx(doc_overshoot, abs=0.001)
    assert lti_deviation(near, case_gains(CASES["stabilize-near"]), (1.0, 1.0, 2.0)) < 0.005
    assert np.max(np.abs(_last_5_s(near)[:, 13:16])) == pytest.approx(0.063, abs=0.001)


def test_disturbance_is_rejected_with_tilted_vehicle():
    log, _ = simulate("dea", CASES["disturbance"], AIRFRAME, rate_hz=500.0)  # 40 s
    assert np.max(np.abs(_last_5_s(log)[:, 13:16])) < 1e-9  # rounding: measured 2e-11 m
    assert np.max(np.abs(log[-1, 4:6])) < 1e-13  # alpha, beta -> 0 (rounding)
    # phi, theta hold the wind
    assert (log[-1, 6], log[-1, 7]) == pytest.approx((0.0875, 0.0585), abs=5e-4)


def test_tracking_converges():
    log, margins = simulate("dea", CASES["track"], AIRFRAME, rate_hz=500.0)  # 40 s
    tail = _last_5_s(log)
    assert np.max(np.abs(tail[:, 13:16])) < 1e-3  # documented 0.63 mm
    assert np.max(np.abs(tail[:, 16])) < 1.5e-5  # yaw, documented 9e-6 rad
    assert log[:, -1].sum() == 0 and margins["min_thrust"] == pytest.approx(14.6, abs=0.05)


def test_compiled_step_matches_the_python_step():
    """The generated tracking step (one LLVM call) and the same step in Python around the
    generated law agree along 20 noisy runs: u, compensator and integral states."""
    from offboard.control.trajectory import thesis_tracking

    fast = DEAController(AIRFRAME.body, thesis_tracking())
    ref = DEAController(AIRFRAME.body, thesis_tracking(), compiled_step=False)
    if fast._step is None:
        pytest.skip("symengine has no LLVM backend here")
    rng = np.random.default_rng(0)
    for _ in range(20):
        x0 = rng.normal(0.0, 0.1, 16) + np.r_[1.0, 0.0, -3.0, np.zeros(13)]
        fast.reset(0.0, x0)
        ref.reset(0.0, x0)
        for k in range(50):
            x = x0 + rng.normal(0.0, 0.02, 16)
            a, b = fast(0.004 * k, x), ref(0.004 * k, x)
            assert a.degraded == b.degraded
            np.testing.assert_allclose(a.u, b.u, rtol=1e-9, atol=1e-9)
            np.testing.assert_allclose(fast.xi, ref.xi, rtol=1e-9, atol=1e-9)
            np.testing.assert_allclose(fast.integral, ref.integral, rtol=1e-9, atol=1e-12)


def test_compiled_margins_match_the_geometry():
    """The singularity margins the compiled step returns with the law are those the Python
    step computes, and q . R e3 is the cosine between the cable and the thrust axis, here from
    rotation matrices (an independent formulation), over wide random states."""
    from offboard.control.trajectory import thesis_tracking

    fast = DEAController(AIRFRAME.body, thesis_tracking())
    ref = DEAController(AIRFRAME.body, thesis_tracking(), compiled_step=False)
    if fast._step is None:
        pytest.skip("symengine has no LLVM backend here")
    rng = np.random.default_rng(5)

    def rot(axis: int, a: float) -> np.ndarray:  # right-handed rotation about x, y or z
        c, s = np.cos(a), np.sin(a)
        i, j = (axis + 1) % 3, (axis + 2) % 3
        R = np.eye(3)
        R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
        return R

    for _ in range(200):
        x = np.r_[rng.normal(0.0, 1.0, 3), rng.uniform(-1.5, 1.5, 5), rng.normal(0.0, 1.0, 8)]
        fast.reset(0.0, x)
        ref.reset(0.0, x)
        fast(0.0, x)
        ref(0.0, x)
        alpha, beta, phi, theta, psi = x[3:8]
        thrust_axis = (rot(2, psi) @ rot(1, theta) @ rot(0, phi))[:, 2]
        cable = rot(0, alpha) @ rot(1, beta) @ [0.0, 0.0, 1.0]  # q, vehicle to load
        want = (np.cos(theta), np.cos(beta), np.cos(phi), cable @ thrust_axis)
        for m in (fast.margins, ref.margins):
            got = (m.cos_theta, m.cos_beta, m.cos_phi, m.cable_thrust)
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("bad", [
    np.full(16, np.nan),
    np.r_[np.zeros(6), np.pi / 2 - 1e-3, np.zeros(9)],  # theta near 90 deg
    np.r_[np.zeros(4), 1.55, np.zeros(11)],  # beta near 90 deg
])
def test_near_singular_states_degrade_safely(bad):
    ctrl = DEAController(AIRFRAME.body, hold((0.0, 0.0, 0.0)))
    out = ctrl(0.0, bad)
    assert out.degraded and out.status
    assert np.all(np.isfinite(out.u))


def test_free_fall_compensator_degrades():
    ctrl = DEAController(AIRFRAME.body, hold((0.0, 0.0, 0.0)))
    ctrl.reset(0.0, np.zeros(16), xi=np.array([AIRFRAME.body.g, 0, 0, 0]))
    out = ctrl(0.0, np.zeros(16))
    assert out.degraded and "free fall" in out.status
    assert np.all(np.isfinite(out.u))


@pytest.mark.parametrize("toml, field", [
    ("[vehicle]\nmass = -1.0\n", "vehicle.mass"),
    ("[vehicle]\nmass = 0\n", "vehicle.mass"),
    ("[load]\ncable_length = 0.0\n", "load.cable_length"),
    ("[vehicle]\ninertia = [0.03, -0.03, 0.05]\n", "vehicle.inertia[1]"),
    ("[load]\nmass = nan\n", "load.mass"),
    ("[load]\ncolour = 1\n", "load.colour"),
])
def test_bad_airframe_is_one_line_naming_the_field(tmp_path, toml, field):
    path = tmp_path / "bad.toml"
    path.write_text(toml)
    proc = subprocess.run([sys.executable, "-m", "offboard", "reproduce", "track",
                           "--airframe", str(path), "--out", str(tmp_path)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode != 0
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and field in lines[0], proc.stderr


def test_cached_law_starts_without_symbolic_packages():
    """The second start loads the compiled law without importing sympy or scipy."""
    from offboard.control.tracking import sls_law

    sls_law(AIRFRAME.body)  # make sure it is cached
    code = ("import sys, numpy as np\n"
            "from airframe import Body\n"
            "from offboard.control.tracking import sls_law\n"
            "u = sls_law(Body()).evaluate(np.zeros(20)).u\n"
            "assert 'sympy' not in sys.modules and 'scipy' not in sys.modules\n"
            "print(u[0])\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert float(proc.stdout) == pytest.approx(1.76 * 9.81)
