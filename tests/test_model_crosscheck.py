"""Two independent derivations agree: the simulator's Newton–Euler plant, mapped to thesis
coordinates, against the controller's Lagrangian model ``offboard.control.model`` (thesis eq. 2.17).

The test lives outside both packages: neither imports the other.
"""

from __future__ import annotations

import numpy as np

from airframe import load_airframe
from offboard.control.model import slung_load
from sim_bridge.physics import thesis_xdot

N_SAMPLES = 1000
TOL = 1e-9


def _samples(rng: np.random.Generator, n: int):
    for _ in range(n):
        x = np.empty(16)
        x[0:3] = rng.uniform(-10.0, 10.0, 3)  # load position, m
        x[3:5] = rng.uniform(-1.3, 1.3, 2)  # alpha, beta: |.| < 75 deg, away from cos(beta) = 0
        x[5:7] = rng.uniform(-1.3, 1.3, 2)  # phi, theta: away from cos(theta) = 0
        x[7] = rng.uniform(-np.pi, np.pi)  # psi
        x[8:11] = rng.uniform(-5.0, 5.0, 3)  # load velocity, m/s
        x[11:13] = rng.uniform(-4.0, 4.0, 2)  # cable angle rates, rad/s
        x[13:16] = rng.uniform(-4.0, 4.0, 3)  # body rates, rad/s
        u = np.concatenate([[rng.uniform(0.1, 40.0)], rng.uniform(-1.0, 1.0, 3)])
        d_q = rng.uniform(-3.0, 3.0, 3)
        yield x, u, d_q


def test_plant_accelerations_equal_the_controller_model() -> None:
    body = load_airframe().body
    model = slung_load(body)
    rng = np.random.default_rng(20240531)
    worst = 0.0
    for x, u, d_q in _samples(rng, N_SAMPLES):
        ours = thesis_xdot(x, u, d_q, body)
        theirs = model.xdot(x, u, d_q)
        err = np.max(np.abs(ours - theirs) / (1.0 + np.abs(theirs)))
        assert err <= TOL, f"x={x.tolist()} u={u.tolist()} d_q={d_q.tolist()}: {ours - theirs}"
        worst = max(worst, err)
    print(f"max error (abs, relative above 1) over {N_SAMPLES} samples: {worst:.2e}")


def test_agreement_holds_for_other_parameters_and_without_disturbance() -> None:
    af = load_airframe()
    body = type(af.body)(m_q=0.9, m_p=0.45, L=2.3, J=(0.011, 0.017, 0.029), g=9.80665)
    model = slung_load(body)
    rng = np.random.default_rng(7)
    for x, u, _ in _samples(rng, 200):
        np.testing.assert_allclose(thesis_xdot(x, u, None, body), model.xdot(x, u),
                                   rtol=TOL, atol=TOL)  # fmt: skip
