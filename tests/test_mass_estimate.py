"""The online mass estimate (``offboard.control.mass_estimate``) and the controllers that use it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from airframe import Body
from offboard.control.mass_estimate import MassEstimator
from offboard.control.tracking import DEAController
from offboard.control.trajectory import hold


def _hover(est: MassEstimator, thrust: float, seconds: float, dt: float = 0.004) -> float:
    x = np.zeros(16)
    for _ in range(round(seconds / dt)):
        est.update(dt, x, (thrust, 0.0, 0.0, 0.0))
    return est.m_hat


def test_hover_gives_the_mass_that_the_thrust_holds():
    """Held still by a thrust of (m + m_p) g, the estimate is m within 0.3 % after 0.5 s (0.17 %)
    and to 2e-5 after 2 s (9e-6; the memory is 0.3 s), starting from the nominal mass."""
    b = Body()
    est = MassEstimator(m_q=b.m_q, m_p=b.m_p, L=b.L, g=b.g)
    assert est.m_hat == b.m_q
    thrust = (1.25 * b.m_q + b.m_p) * b.g
    assert _hover(est, thrust, 0.5) == pytest.approx(1.25 * b.m_q, rel=3e-3)
    assert _hover(est, thrust, 1.5) == pytest.approx(1.25 * b.m_q, rel=2e-5)
    est.reset()
    assert est.m_hat == b.m_q


def test_estimate_is_bounded_and_ignores_non_finite_input():
    """A thrust far off the model's keeps the estimate at its bound; a non-finite state or
    command leaves it where it was."""
    b = Body()
    est = MassEstimator(m_q=b.m_q, m_p=b.m_p, L=b.L, g=b.g, bounds=(0.5, 2.0))
    assert _hover(est, 10.0 * b.m_q * b.g, 1.0) == pytest.approx(2.0 * b.m_q)
    m = est.m_hat
    bad = np.zeros(16)
    bad[3] = math.nan
    assert est.update(0.004, bad, (17.0, 0.0, 0.0, 0.0)) == m
    assert est.update(0.004, np.zeros(16), (math.inf, 0.0, 0.0, 0.0)) == m
    with pytest.raises(ValueError, match="filter_s"):
        MassEstimator(m_q=1.0, m_p=0.1, L=1.0, g=9.81, filter_s=0.0)


def test_controller_with_the_estimate_changes_only_the_thrust():
    """The thrust is the extension's at the estimated mass (a controller built on that mass
    commands the same), the torques and compensator the nominal law's."""
    b = Body()
    plain = DEAController(b, hold((0.0, 0.0, 0.0)), rate_hz=250.0)
    est = DEAController(b, hold((0.0, 0.0, 0.0)), rate_hz=250.0, estimate_mass=True)
    x = np.zeros(16)
    x[5], x[13] = 0.01, -0.02  # a small roll and roll rate: torques to take them back
    for c in (plain, est):
        c.reset(0.0, x)
    np.testing.assert_allclose(est(0.0, x).u, plain(0.0, x).u, rtol=1e-12)  # still nominal
    _hover(est.mass, (1.1 * b.m_q + b.m_p) * b.g, 2.0)  # as if it had seen a heavier vehicle
    u_est, u_plain = est(0.004, x).u, plain(0.004, x).u
    m_hat = est.mass.m_hat
    assert m_hat == pytest.approx(1.1 * b.m_q, rel=1e-3)
    heavy = DEAController(Body(m_q=m_hat), hold((0.0, 0.0, 0.0)), rate_hz=250.0)
    heavy.reset(0.0, x)
    heavy(0.0, x)
    assert u_est[0] == pytest.approx(heavy(0.004, x).u[0], rel=1e-9)
    assert u_est[0] > 1.05 * u_plain[0]
    np.testing.assert_allclose(u_est[1:], u_plain[1:], rtol=1e-12)
    np.testing.assert_allclose(est.xi, plain.xi, rtol=1e-12, atol=1e-15)
    assert est.hover_thrust == pytest.approx((m_hat + b.m_p) * b.g)


@pytest.mark.parametrize("factor, tail_mm", [(0.8, 4.94), (1.25, 3.98)])
def test_as_flown_mass_error_is_tracked_with_the_estimate(factor, tail_mm):
    """The tracking case (40 s) against the independent plant with the true vehicle, the
    controller's mass factor x true: without the estimate the load leaves the 1 m bound in
    1.2 s; with it, the estimate reaches the true mass and the error of the last 5 s is the
    one docs/learning.md states (4.94 mm and 3.98 mm)."""
    from offboard.learning.evaluate import fly_as_flown

    without = fly_as_flown(None, {"m_q": factor}, seconds=3.0).summary()
    assert without["ran"] < 1.3 and without["max_error"] > 1.0
    flight = fly_as_flown(None, {"m_q": factor}, estimate_mass=True).summary()
    assert flight["ran"] == pytest.approx(40.0)
    assert flight["tail_error"] < tail_mm * 1.1e-3


def test_estimate_mass_with_another_controller_is_one_line(capsys):
    """``--estimate-mass`` belongs to the DEA laws: with the geometric one, one line, exit 2."""
    from offboard.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["fly", "--controller", "geometric", "--estimate-mass"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--estimate-mass applies to dea and dea-learned" in err[0]
