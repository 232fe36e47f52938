"""The learning problem (thesis 4.21-4.29) as a batched environment, and the law it is built on.

Oracle checks: the exact model and the ideal correction linearize the true vehicle (loss 4.28
at rounding level); the nominal law without correction does not; the plant against the
project's independent Newton–Euler plant; Gymnasium's API and checker.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

from airframe import Airframe, Body  # noqa: E402
from offboard.control.model import parameter_vector  # noqa: E402
from offboard.control.tracking import sls_law, spec_gains  # noqa: E402
from offboard.learning import ENV_ID, make_vec_env  # noqa: E402
from offboard.learning import plant as lp  # noqa: E402
from offboard.learning.problem import INPUTS, N_INPUTS, compiled_problem  # noqa: E402
from offboard.learning.uncertainty import parse_uncertainty  # noqa: E402

OTHER = Body(m_q=1.28, m_p=0.2, L=0.8, J=(0.02, 0.04, 0.06), g=9.7)


def _states(rng: np.random.Generator, n: int) -> np.ndarray:
    """Random extended thesis states away from the singular points."""
    x = np.zeros((n, 20))
    x[:, :3] = rng.normal(0.0, 1.0, (n, 3))
    x[:, 3:8] = rng.uniform(-0.3, 0.3, (n, 5))
    x[:, 8:16] = rng.normal(0.0, 0.5, (n, 8))
    x[:, 16:20] = rng.normal(0.0, 1.0, (n, 4))
    return x


def _episode(env, steps: int, action=None):
    """Run ``steps`` steps; per step the loss, the position error and the plant states."""
    ell, err, states = [], [], []
    for _ in range(steps):
        a = np.zeros(env.action_space.shape) if action is None else action(env)
        _, _, term, trunc, info = env.step(a)
        ell.append(info.get("ell", np.full(env.num_envs, np.nan)))
        err.append(info["position_error"])
        states.append(env.plant_states)
        if (term | trunc).any():
            break
    return np.array(ell), np.array(err), np.array(states)


def _ideal(env) -> np.ndarray:
    return env.ideal_action()


# --- the law generated once for any vehicle ---------------------------------------------------

def test_parametric_law_is_the_law_of_each_vehicle():
    """The law with the parameters as inputs, bound to a vehicle, equals the law generated for
    that vehicle's values; b, A, beta = -A^-1 b and alpha = A^-1 of any parameter vector."""
    from offboard.control.systems import slung_load_system
    from offboard.dea.codegen import compile_system

    law = sls_law()
    assert law.param_names == ("m_q", "m_p", "L", "J1", "J2", "J3", "g")
    rng = np.random.default_rng(1)
    for body in (Body(), OTHER):
        s = slung_load_system(body)
        ref = compile_system(s.f, s.g, s.h, s.x, s.x0)
        bound = sls_law(body)
        for x in _states(rng, 50):
            v_r = rng.normal(size=4)
            got = bound.into(x, v_r, np.empty(bound.layout.size))
            want = ref.into(x, v_r, np.empty(ref.layout.size))
            np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-10)
            out = law.evaluate(x, v_r, params=parameter_vector(body))
            np.testing.assert_allclose(out.A @ out.alpha, np.eye(4), atol=1e-9)
            np.testing.assert_allclose(out.beta + out.alpha @ v_r, out.vbar, rtol=1e-9,
                                       atol=1e-9)


def test_parametric_law_batches_and_rebinds():
    law = sls_law()
    other = law.bind(parameter_vector(OTHER))
    assert other.params == tuple(parameter_vector(OTHER)) and law.params != other.params
    rng = np.random.default_rng(2)
    x = _states(rng, 8)
    rows = np.column_stack([x, rng.normal(size=(8, 4)), np.tile(other.params, (8, 1))])
    flat = law.batch(rows)
    for row, want in zip(rows, flat, strict=True):
        np.testing.assert_allclose(other.into(row[:20], row[20:24], np.empty(law.layout.size)),
                                   want, rtol=1e-12, atol=1e-12)
    with pytest.raises(ValueError, match="takes 7 parameters"):
        law.bind([1.0, 2.0])


# --- the compiled problem -----------------------------------------------------------------------

def test_plant_coordinates_round_trip():
    x = _states(np.random.default_rng(3), 100)
    np.testing.assert_allclose(lp.thesis_state(lp.plant_state(x)), x, atol=1e-12)


def test_compiled_problem_is_the_law_in_plant_coordinates():
    """kinematics, nominal and decoupling (evaluated in the plant's coordinates, without
    trigonometric functions) against the generated law in the thesis' coordinates and the
    project's figure-8."""
    from offboard.control.trajectory import thesis_tracking

    fn = compiled_problem()
    rng = np.random.default_rng(4)
    n = 40
    x = _states(rng, n)
    t = rng.uniform(0.0, 8.0, n)
    traj = thesis_tracking()
    gains = spec_gains()
    rows = np.zeros((n, N_INPUTS))
    rows[:, INPUTS["state"]] = lp.plant_state(x)
    rows[:, INPUTS["t"].start] = t
    rows[:, INPUTS["trajectory"]] = [*traj.center, *traj.amplitude, 2 * np.pi / traj.period,
                                     traj.yaw, traj.yaw_rate]
    rows[:, INPUTS["integral"]] = rng.normal(0.0, 0.1, (n, 3))
    rows[:, INPUTS["dt"]] = 0.004
    rows[:, INPUTS["gains"]] = np.concatenate([d.K for d in (*gains.position, gains.yaw)])
    rows[:, INPUTS["nominal"]] = parameter_vector(OTHER)
    rows[:, INPUTS["true"]] = parameter_vector(Body())
    kin = fn.kinematics(rows, np.empty((n, fn.kinematics.n_out)))
    nom = fn.nominal(rows, np.empty((n, fn.nominal.n_out)))
    dec = fn.decoupling(rows, np.empty((n, fn.decoupling.n_out)))
    ref = traj.sample(t)
    ko, no, do = fn.kinematics.outputs, fn.nominal.outputs, fn.decoupling.outputs
    np.testing.assert_allclose(kin[:, ko["x"]], x, atol=1e-12)
    np.testing.assert_allclose(kin[:, ko["e_p"]], x[:, :3] - ref[:, :3, 0], atol=1e-12)
    nominal, true = sls_law(OTHER), sls_law(Body())
    K = [d.K for d in (*gains.position, gains.yaw)]
    for i in range(n):
        out = nominal.evaluate(x[i])
        np.testing.assert_allclose(nom[i, no["beta"]], out.beta, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(nom[i, no["alpha"]], out.alpha.ravel(), rtol=1e-9,
                                   atol=1e-12)
        z = rows[i, INPUTS["integral"]] + 0.004 * (out.lie[[0, 6, 12]] - ref[i, :3, 0])
        v_r = [ref[i, c, 6] + K[c] @ np.r_[z[c], out.lie[6 * c:6 * c + 6] - ref[i, c, :6]]
               for c in range(3)]
        v_r.append(ref[i, 3, 2] + K[3] @ (out.lie[18:20] - ref[i, 3, :2]))
        np.testing.assert_allclose(nom[i, no["v_r"]], v_r, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(nom[i, no["integral"]], z, rtol=1e-12, atol=1e-12)
        p = true.evaluate(x[i])
        np.testing.assert_allclose(dec[i, do["b"]], p.b, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(dec[i, do["A"]], p.A.ravel(), rtol=1e-9, atol=1e-9)


def test_extended_plant_is_the_law_s_extended_system():
    """One RK4 substep after another of the compiled extended plant (Newton–Euler
    coordinates) follows the DEA's extended system x' = f(x) + g(x) vbar (thesis 3.8, i = 4,
    the thesis' coordinates, true parameters), integrated by scipy, for a held vbar."""
    import symengine as se
    from scipy.integrate import solve_ivp

    from offboard.learning.problem import _dea_result

    result = _dea_result()
    X = [se.sympify(s) for s in result.x]
    P = [se.sympify(p) for p in result.params]
    w = [se.Symbol(f"vb{i}") for i in range(4)]
    field = [result.f_se[q] + sum((result.g_se[q][j] * w[j] for j in range(4)), se.Integer(0))
             for q in range(20)]
    rhs = se.Lambdify([*X, *w, *P], field, backend="llvm", cse=True)
    fn = compiled_problem().substep_extended
    rng = np.random.default_rng(5)
    params = parameter_vector(OTHER)
    for _ in range(3):
        x0 = _states(rng, 1)[0] * 0.5
        x0[16] = rng.uniform(-2.0, 2.0)
        vbar = np.r_[rng.normal(0.0, 2.0), rng.normal(0.0, 0.005, 3)]
        sol = solve_ivp(lambda _t, x, v=vbar: rhs(np.r_[x, v, params]), (0.0, 0.5), x0,
                        method="DOP853", rtol=1e-12, atol=1e-12)
        row = np.zeros((1, N_INPUTS))
        row[0, INPUTS["state"]] = lp.plant_state(x0)
        row[0, INPUTS["true"]] = params
        row[0, INPUTS["input"]] = vbar
        row[0, INPUTS["h"]] = 1e-4
        out = np.empty((1, fn.n_out))
        for _ in range(5000):
            fn(row, out)
            row[0, INPUTS["state"]] = out[0, :23]
        np.testing.assert_allclose(lp.thesis_state(row[0, :23]), sol.y[:, -1], atol=1e-8)


def test_extension_as_flown_changes_the_relative_degree():
    """The thrust of the extension computed with nominal parameters (as the controller flies
    it) on the true vehicle: with an m_q error tau enters p^(5) (relative degree 5, not the
    model's 6: thesis Assumption 1 fails); with an m_p error it does not."""
    import symengine as se

    from offboard.control.systems import slung_load_parametric_system
    from offboard.dea.algorithm import lie_derivative
    from offboard.learning.problem import _dea_result

    result = _dea_result()
    system, _ = slung_load_parametric_system()
    X = [se.sympify(v) for v in result.x]
    P = [se.sympify(v) for v in result.params]
    true = parameter_vector(Body())
    point = dict(zip(X, map(se.Float, np.random.default_rng(0).uniform(-0.2, 0.2, 20))))

    def tau_in_p5(factors):
        by_true = dict(zip(P, map(se.Float, true)))
        thrust = result.input_map[0][1].xreplace(dict(zip(P, map(se.Float, true * factors))))
        f = [se.sympify(e).xreplace(by_true) for e in system.f]
        g = [[se.sympify(system.g[i, j]).xreplace(by_true) for j in range(4)] for i in range(16)]
        F = [f[i] + g[i][0] * thrust for i in range(16)] + [X[17], X[18], X[19], se.Integer(0)]
        G = [[se.Integer(0), *g[i][1:]] for i in range(16)] + [[se.Integer(0)] * 4] * 3 + [
            [se.Integer(1), se.Integer(0), se.Integer(0), se.Integer(0)]]
        e = X[0]
        for _ in range(4):
            e = lie_derivative(e, F, X)
        return [float(lie_derivative(e, [G[q][j] for q in range(20)], X).xreplace(point))
                for j in range(1, 4)]

    assert np.allclose(tau_in_p5(np.ones(7)), 0.0, atol=1e-9)
    assert np.allclose(tau_in_p5(np.r_[1.0, 0.8, np.ones(5)]), 0.0, atol=1e-9)
    coefficient = tau_in_p5(np.r_[0.8, np.ones(6)])
    print(f"tau's coefficients in p1^(5), nominal m_q = 0.8 x true: {np.round(coefficient, 3)}")
    assert np.max(np.abs(coefficient)) > 1.0


@pytest.mark.parametrize("d_q", [None, [1.0, -1.5, -1.0]])
def test_plant_follows_the_independent_newton_euler_plant(d_q):
    """The same inputs from the same state give the same trajectory as
    ``sim_bridge.physics.SlungLoadPlant`` (its own coordinates and code; no drag, no ground),
    both RK4 at 1 kHz, over one second: to 1e-9; also under the thesis' disturbance force on
    the vehicle (Fig. 4.13)."""
    from sim_bridge.physics import SlungLoadPlant

    body = Body()
    env = make_vec_env(1, reward="tracking", action="inputs", seed=0, disturbance=d_q)
    env.reset()
    x0 = lp.reference_states(env.trajectory.sample(np.array([1.0])), body.g)
    x0[0, 3:8] += [0.05, -0.03, 0.02, 0.04, 0.1]
    x0[0, 11:16] += [0.1, -0.1, 0.2, -0.1, 0.05]
    env.set_states(x0, 1.0)
    sim = SlungLoadPlant(Airframe(body=body), ground_z=None, physics_rate_hz=1000.0)
    sim.set_thesis_state(x0[0, :16])
    hover = (body.m_q + body.m_p) * body.g
    worst = 0.0
    for k in range(250):
        t = k / 250
        a = np.array([0.02 * np.sin(3 * t), 0.01 * np.sin(5 * t), -0.01 * np.cos(4 * t),
                      0.005 * np.sin(2 * t)])
        env.step(a[None])
        sim.step(1 / 250, wrench=[hover * (1 + a[0]), *(10.0 * np.array(body.J) * a[1:])],
                 d_q=d_q)
        worst = max(worst, float(np.max(np.abs(env.thesis_states[0, :16]
                                                - sim.thesis_state()))))
    assert np.max(np.abs(env.thesis_states[0, :3] - x0[0, :3])) > 0.5  # it moved
    assert worst <= 1e-9


# --- oracles --------------------------------------------------------------------------------

def test_exact_model_linearizes_the_vehicle():
    """Exact model, no correction: the loss (4.28) stays at rounding level along a figure-8
    episode of 800 steps, and the load tracks."""
    env = make_vec_env(4, seed=0)
    env.reset()
    ell, err, _ = _episode(env, 800)
    assert len(ell) == 800
    assert np.max(ell) <= 1e-8
    assert np.max(err) < 0.2 and np.all(err[-1] < 0.3 * err[0])  # the initial error decays


def test_ideal_action_linearizes_the_nominal_law():
    """Nominal m_q = 0.8 x true with the exact correction: loss at rounding level; the load
    follows the exact model's trajectory to 1e-9 when z-tilde takes the true vehicle's output
    derivatives, and within a centimetre with the nominal model's."""
    runs = {}
    for name, kw in (("exact", {}), ("measured", {"uncertainty": {"m_q": 0.8},
                                                  "derivatives": "true"}),
                     ("nominal", {"uncertainty": {"m_q": 0.8}})):
        env = make_vec_env(4, seed=7, **kw)
        env.reset()
        runs[name] = _episode(env, 800, None if name == "exact" else _ideal)
    for name in ("measured", "nominal"):
        assert np.max(runs[name][0]) <= 1e-8
    exact_p = runs["exact"][2][..., :3]
    off = {name: float(np.max(np.abs(exact_p - runs[name][2][..., :3])))
           for name in ("measured", "nominal")}
    print(f"ideal correction, largest load distance from the exact model's run: {off}")
    assert off["measured"] <= 1e-9
    assert off["nominal"] < 0.01


def test_nominal_law_without_correction():
    """Nominal m_q = 0.8 x true, no correction: the loss is far from zero. On the thesis'
    extended plant (its extension of the true vehicle, 4.27) the load still tracks within
    centimetres over an episode; with the extension as the controller flies it (nominal
    thrust map) it leaves the bounds within the episode."""
    env = make_vec_env(4, uncertainty={"m_q": 0.8}, seed=0)
    env.reset()
    ell, err, _ = _episode(env, 800)
    assert len(ell) == 800
    assert np.median(ell) > 0.1 and np.max(ell) > 10.0
    assert np.max(err) < 0.2
    flown = make_vec_env(4, uncertainty={"m_q": 0.8}, reward="tracking", extension="nominal",
                         seed=0)
    flown.reset()
    _, err, _ = _episode(flown, 800)
    assert len(err) < 800 and np.max(err) > 1.0


@pytest.mark.slow
def test_nominal_law_over_forty_seconds():
    """The figures of docs/learning.md (printed with -s): 40 s of the figure-8 from the
    reference's state (init_noise 0); the largest load error of the last 5 s and the median
    loss; and when the plant as flown (nominal extension) leaves the bounds."""
    figures = {}
    for name, kw, ideal in (("exact", {}, False),
                            ("nominal", {"uncertainty": {"m_q": 0.8}}, False),
                            ("ideal", {"uncertainty": {"m_q": 0.8}}, True),
                            ("flown", {"uncertainty": {"m_q": 0.8}, "reward": "tracking",
                                       "extension": "nominal"}, False),
                            ("flown 5 %", {"uncertainty": {"m_q": 0.95}, "reward": "tracking",
                                           "extension": "nominal"}, False)):
        env = make_vec_env(1, seed=0, init_noise=0.0, max_steps=10000, **kw)
        env.reset()
        ell, err, _ = _episode(env, 10000, _ideal if ideal else None)
        figures[name] = (len(err) / 250.0, float(np.max(err)), float(np.max(err[-1250:])),
                         float(np.median(ell)))
    for name, (t, top, tail, ell) in figures.items():
        print(f"{name:10} ran {t:6.2f} s, max error {1e3 * top:8.2f} mm, last 5 s "
              f"{1e3 * tail:8.2f} mm, median loss {ell:.3g}")
    assert figures["exact"][0] == figures["nominal"][0] == figures["ideal"][0] == 40.0
    assert figures["exact"][2] < 1e-3 and figures["exact"][3] < 1e-20
    assert figures["nominal"][2] < 0.02 and figures["nominal"][3] > 0.1
    assert figures["ideal"][2] < 0.02 and figures["ideal"][3] < 1e-20
    assert figures["flown"][0] < 5.0 and figures["flown 5 %"][0] == 40.0


@pytest.mark.slow
def test_controller_as_flown_on_the_independent_plant():
    """The figures of docs/learning.md (printed with -s): ``DEAController`` with the nominal
    mass flown against ``sim_bridge``'s plant with the true one, from the reference's state,
    40 s: when the load leaves 1 m, or its largest error in the last 5 s."""
    import dataclasses

    from offboard.control.tracking import DEAController
    from offboard.control.trajectory import thesis_tracking
    from sim_bridge.physics import SlungLoadPlant

    traj = thesis_tracking()
    x0 = lp.reference_states(traj.sample(np.array([0.0])), Body().g)[0]
    ran = {}
    for factor in (0.8, 0.95):
        true = dataclasses.replace(Body(), m_q=Body().m_q / factor)
        sim = SlungLoadPlant(Airframe(body=true), ground_z=None)
        sim.set_thesis_state(x0[:16])
        ctrl = DEAController(Body(), traj, rate_hz=250.0)
        ctrl.reset(0.0, x0[:16], xi=x0[16:])
        err = []
        for k in range(10000):
            x = sim.thesis_state()
            err.append(float(np.linalg.norm(x[:3] - traj(k / 250)[:3, 0])))
            if err[-1] > 1.0:
                break
            sim.step(1 / 250, wrench=ctrl(k / 250, x).u)
        ran[factor] = len(err) / 250
        print(f"nominal m_q = {factor} x true: ran {ran[factor]:.2f} s, largest error in the "
              f"last 5 s {1e3 * max(err[-1250:]):.1f} mm")
    assert ran[0.8] < 5.0 and ran[0.95] == 40.0


@pytest.mark.slow
def test_episode_figures():
    """The episode figures of docs/learning.md (printed with -s): 64 figure-8 episodes of 800
    steps without correction, for the exact model and each parameter off: the loss, the
    return, and the 99th percentiles of the ideal action's entries (a_beta, a_alpha)."""
    returns = {}
    for name, unc in (("exact", None), ("m_q 0.8", {"m_q": 0.8}), ("m_p 0.8", {"m_p": 0.8}),
                      ("L 0.8", {"L": 0.8}), ("J 0.8", {"J": 0.8}), ("g 0.98", {"g": 0.98})):
        env = make_vec_env(64, uncertainty=unc, seed=0)
        env.reset()
        ell, ideal, total = [], [], np.zeros(64)
        for _ in range(800):
            ideal.append(np.abs(env.ideal_action()))
            _, r, term, _, info = env.step(np.zeros((64, 20)))
            ell.append(info["ell"])
            total += r
            assert not term.any()
        ell, ideal = np.array(ell), np.array(ideal)
        returns[name] = total.mean()
        print(f"{name:8} loss median {np.median(ell):.3g}, 90th percentile "
              f"{np.percentile(ell, 90):.3g}, largest {ell.max():.3g}; mean return "
              f"{total.mean():.0f} of 800; ideal action 99th percentile a_beta "
              f"{np.percentile(ideal[..., :4], 99):.3g}, a_alpha "
              f"{np.percentile(ideal[..., 4:], 99):.3g}")
    assert returns["exact"] == pytest.approx(800.0)
    assert all(v < 790.0 for k, v in returns.items() if k != "exact")


# --- the loss estimated from the output --------------------------------------------------------

def test_fit_weights_are_exact_on_polynomials():
    """The 6th derivative of a degree-6 polynomial and the 2nd of a parabola from samples; the
    periods' weights in the estimate sum to 1."""
    from offboard.learning.output_derivatives import fit_weights, period_kernel

    h, n = 1e-3, 65
    t = np.arange(n) * h - 0.01
    w = fit_weights(n, h, 6, 6)
    # to rounding: the weights add up to 0 only to about 1e-16 of their 4e12 (1/s^6)
    assert w @ (3.0 * t ** 6 + 2.0 * t ** 5 - t + 4.0) == pytest.approx(3.0 * 720.0, rel=1e-4)
    assert fit_weights(5, h, 2, 2) @ (0.7 * t[:5] ** 2 + t[:5]) == pytest.approx(1.4, rel=1e-9)
    assert period_kernel(w, 16, 4, h).sum() == pytest.approx(1.0, abs=1e-9)


def _estimate_figures(rate: float, window: int, steps: int, n: int = 8,
                      uncertainty=None, extension: str = "true", action_noise: float = 0.0,
                      seed: int = 0) -> dict[str, tuple[float, float]]:
    """Median and 90th percentile along figure-8 episodes of: the estimate of y^(r) against
    the exact one of its window (``y``: |y_hat - y|/|y|, 4 channels); the estimated loss against
    the exact loss of its window (``window``), of the step at the window's centre (``centre``)
    and of this step (``step``), relative; and the estimated loss itself (``ell``). The exact
    y^(6) of a period is the mean of b_p + A_p vbar at its start and its end."""
    from offboard.learning.problem import INPUTS as COLS

    env = make_vec_env(n, uncertainty=uncertainty or {"m_q": 0.8}, seed=seed,
                       loss="estimated", loss_window=window, physics_rate_hz=rate,
                       extension=extension)
    env.reset()
    fn, est = compiled_problem(), env.output_derivatives
    exact = extension == "true"
    rng = np.random.default_rng(seed)
    hist: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    out = {k: [] for k in ("y", "window", "centre", "step", "ell")}

    def y_r(rows, vbar):
        dec = fn.decoupling(rows, np.empty((n, fn.decoupling.n_out)))
        return dec, dec[:, :4] + np.einsum("nij,nj->ni", dec[:, 4:].reshape(-1, 4, 4), vbar)

    for _ in range(steps):
        a = action_noise * rng.normal(size=(n, 20))
        rows = env.input_rows
        rows[:, COLS["action"]] = a
        if exact:
            dec, _ = y_r(rows, np.zeros((n, 4)))
            rows[:, COLS["b"].start:COLS["A"].stop] = dec
        act = fn.act_structured(rows, np.empty((n, fn.act_structured.n_out)))
        vbar, ell = act[:, :4], act[:, 4]
        _, _, term, trunc, info = env.step(a)
        assert not (term | trunc).any()
        if exact:
            start, end = y_r(rows, vbar)[1], y_r(env.input_rows, vbar)[1]
            hist = [*hist[1 - window:], ((start + end) / 2, start[:, 3], ell)]
        if not info["_ell"].all():
            continue
        out["ell"].append(info["ell"])
        if not exact:
            continue
        y_hat, v_r = est.estimate()
        y = sum(k * h[0] for k, h in zip(est.kernel, hist, strict=True))
        y[:, 3] = hist[-1][1]
        ell_window = np.sum((v_r - y) ** 2, axis=1)
        out["y"].append(np.linalg.norm(y_hat - y, axis=1) / np.linalg.norm(y, axis=1))
        for name, ref in (("window", ell_window), ("centre", hist[window // 2][2]),
                          ("step", ell)):
            out[name].append(np.abs(info["ell"] - ref) / ref)
    return {k: (float(np.median(v)), float(np.percentile(v, 90))) for k, v in out.items() if v}


def test_estimated_loss_against_the_exact_one():
    """The loss from the output alone (1 kHz samples, a window of 16 control periods, nominal
    m_q = 0.8 x true) against the exact (4.28), 90th percentiles (docs: 1.1e-3 and 1.5 % on 16
    episodes of 300 steps): y^(r) of its window, relative, and the window's loss; the loss of
    this step it follows only loosely (median 0.35: the window's centre is 8 steps back)."""
    fig = _estimate_figures(1000.0, 16, 150, n=4)
    assert fig["y"][1] < 2.2e-3 and fig["window"][1] < 0.03
    assert fig["step"][0] < 0.7


def _estimated_losses(steps: int, n: int = 16, ideal: bool = False, **kw) -> np.ndarray:
    """The estimated losses of the environments still in their first episode, where defined."""
    env = make_vec_env(n, seed=0, loss="estimated", **kw)
    env.reset()
    alive, out = np.ones(n, bool), []
    for _ in range(steps):
        a = env.ideal_action() if ideal else np.zeros(env.action_space.shape)
        _, _, term, trunc, info = env.step(a)
        alive &= ~(term | trunc)
        out.append(info["ell"][alive & info["_ell"]])
    return np.concatenate(out)


def test_estimated_loss_is_defined_on_the_plant_as_flown():
    """With loss='estimated' the linearization reward runs on the extension as flown; the loss
    is undefined (masked, reward 0) until the window has filled; from the reference's state the
    exact model's estimated loss is small, nominal m_q = 0.8 x true's is not."""
    env = make_vec_env(2, seed=0, loss="estimated", loss_window=16, extension="nominal",
                       init_noise=0.0)
    env.reset()
    for k in range(40):
        _, r, _, _, info = env.step(np.zeros((2, 20)))
        assert info["_ell"].all() == (k >= 15)
        assert np.all(r == 0) if k < 15 else np.all(r > 0)
    kw = {"n": 2, "loss_window": 16, "extension": "nominal", "init_noise": 0.0}
    exact = _estimated_losses(200, **kw)
    flown = _estimated_losses(200, uncertainty={"m_q": 0.8}, **kw)
    assert np.median(flown) > 10 * np.median(exact)


@pytest.mark.slow
def test_estimated_loss_figures():
    """The figures of docs/learning.md (printed with -s): the estimated loss against the exact
    one for windows and sample rates (16 episodes of 300 steps, nominal m_q = 0.8 x true,
    zero actions, and random ones); the estimated loss itself over 800-step episodes on the
    thesis' plant and on the plant as flown."""
    print("\nrate  W  action | y^(r) vs its window's exact: median p90 | loss vs the window's "
          "exact | vs the window centre's step | vs this step's")
    for rate, window, noise in [(r, w, 0.0) for r in (1000.0, 2000.0, 4000.0)
                                for w in (4, 8, 16, 32)] + [(1000.0, 16, 0.02)]:
        f = _estimate_figures(rate, window, 300, n=16, action_noise=noise)
        print(f"{rate:5.0f} {window:2d} {noise:5.2f} | " + " | ".join(
            f"{f[k][0]:8.2g} {f[k][1]:8.2g}" for k in ("y", "window", "centre", "step")))
    figures = {}
    for name, kw in (("exact", {}), ("m_q 0.8", {"uncertainty": {"m_q": 0.8}}),
                     ("m_q 0.8 ideal", {"uncertainty": {"m_q": 0.8}, "ideal": True}),
                     ("flown exact", {"extension": "nominal"}),
                     ("flown m_q 0.95", {"extension": "nominal", "uncertainty": {"m_q": 0.95}}),
                     ("flown m_q 0.8", {"extension": "nominal", "uncertainty": {"m_q": 0.8}})):
        ell = _estimated_losses(800, loss_window=16, **kw)
        figures[name] = np.median(ell)
        print(f"{name:15} estimated loss (W = 16, 1 kHz) median {np.median(ell):.3g}, 90th "
              f"percentile {np.percentile(ell, 90):.3g}, largest {ell.max():.3g} "
              f"({ell.size} steps)")
    for window in (8, 32):
        ell = _estimated_losses(800, loss_window=window, extension="nominal",
                                uncertainty={"m_q": 0.95})
        print(f"flown m_q 0.95, W = {window}: median {np.median(ell):.3g}")
    assert figures["m_q 0.8"] > 10 * figures["exact"]
    assert figures["flown m_q 0.8"] > 10 * figures["flown exact"]


@pytest.mark.slow
def test_disturbance_figures():
    """The figures of docs/learning.md (printed with -s): the thesis' disturbance
    d_q = [1, -1.5, -1] N (Fig. 4.13) on the nominal law with the exact model and with nominal
    m_q = 0.8 x true, 40 s from the reference's state; the exact loss does not see it, the
    estimated one does, growing as |d_q|^2."""
    d_q = np.array([1.0, -1.5, -1.0])
    for name, unc in (("exact", None), ("m_q 0.8", {"m_q": 0.8})):
        env = make_vec_env(1, uncertainty=unc, seed=0, init_noise=0.0, max_steps=10000,
                           disturbance=d_q)
        env.reset()
        ell, err, _ = _episode(env, 10000)
        print(f"{name:8} with d_q: ran {len(err) / 250:.2f} s, largest error "
              f"{1e3 * err.max():.1f} mm, in the last 5 s {1e3 * err[-1250:].max():.1f} mm, "
              f"exact loss median {np.median(ell):.3g}")
        assert len(err) == 10000 and 0.05 < err[-1250:].max() < 0.5
    medians = []
    for scale in (0.01, 0.1, 1.0):
        ell = _estimated_losses(800, loss_window=16, disturbance=scale * d_q)
        medians.append(np.median(ell))
        print(f"exact model, {scale:4} d_q: estimated loss median {medians[-1]:.3g}, 90th "
              f"percentile {np.percentile(ell, 90):.3g}")
    assert 50 < medians[2] / medians[1] < 200


# --- the Gymnasium environment ------------------------------------------------------------------

@pytest.mark.parametrize("kw", [{}, {"uncertainty": {"m_q": (0.7, 0.9)}},
                                {"action": "unstructured"},
                                {"reward": "tracking", "action": "inputs"},
                                {"loss": "estimated", "disturbance": [1.0, -1.5, -1.0]}])
def test_gymnasium_checker_passes(kw):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(ENV_ID, **kw)
    check_env(env.unwrapped)
    obs, info = env.reset(seed=3)
    assert obs.shape == (24,) and obs.dtype == np.float32 and "position_error" in info


def test_vector_env_api_and_next_step_autoreset():
    env = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode="vector_entry_point",
                       max_steps=5)
    assert env.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    obs, info = env.reset(seed=0)
    assert obs.shape == (3, 24) and env.action_space.shape == (3, 20)
    zero = np.zeros((3, 20), np.float32)
    for _ in range(4):
        obs, r, term, trunc, info = env.step(zero)
        assert not (term | trunc).any() and np.all((r > 0) & (r <= 1))
    obs, r, term, trunc, info = env.step(zero)
    assert trunc.all() and not term.any()
    obs, r, term, trunc, info = env.step(zero)  # each starts a new episode, its action ignored
    assert np.all(r == 0) and not (term | trunc).any()
    assert np.all(info["ell"] == 0) and info["ell"].shape == (3,) and info["_ell"].all()


def test_leaving_the_bounds_terminates():
    env = make_vec_env(2, seed=0)
    env.reset()
    x = env.thesis_states
    x[1, 0] += 1.5  # the second load 1.5 m off its reference
    env.set_states(x, env.times)
    _, _, term, trunc, info = env.step(np.zeros((2, 20)))
    assert term.tolist() == [False, True] and not trunc.any()
    assert info["position_error"][1] > 1.0


def test_reset_draws_the_nominal_vehicles():
    env = make_vec_env(200, uncertainty={"m_q": (0.7, 0.9), "J": 1.2}, seed=5)
    env.reset()
    ratio = env.nominal_params / parameter_vector(Body())
    assert np.all((ratio[:, 0] >= 0.7) & (ratio[:, 0] <= 0.9)) and np.std(ratio[:, 0]) > 0.03
    np.testing.assert_allclose(ratio[:, 3:6], 1.2)
    np.testing.assert_allclose(ratio[:, [1, 2, 6]], 1.0)
    first = env.reset(seed=1)[0]
    np.testing.assert_array_equal(first, env.reset(seed=1)[0])


@pytest.mark.parametrize("kw, match", [
    ({"reward": "cost"}, "reward must be one of"),
    ({"action": "inputs"}, "needs a law"),
    ({"extension": "nominal"}, "tracking' only"),
    ({"trajectory": "circle"}, "trajectory must be one of"),
    ({"uncertainty": {"mass": 0.8}}, "unknown parameter 'mass'"),
    ({"uncertainty": {"m_q": -1}}, "must be > 0"),
    ({"uncertainty": {"m_q": (0.9, 0.7)}}, "low 0.9 > high 0.7"),
    ({"physics_rate_hz": 500.0}, "physics_rate_hz must be >= 1000"),
    ({"loss": "approximate"}, "loss must be one of"),
    ({"loss": "estimated", "loss_window": 1}, "loss_window must be"),
    ({"loss": "estimated", "loss_window": "16"}, "loss_window must be"),
    ({"loss": "estimated", "reward": "tracking", "action": "inputs"}, "needs a law"),
    ({"disturbance": [1.0, 2.0]}, "disturbance must be 3 finite numbers"),
    ({"disturbance": ([1.0, 0.0, 0.0], [0.0, 0.0, 0.0])}, "disturbance: low"),
])
def test_bad_options_are_one_clear_error(kw, match):
    with pytest.raises(ValueError, match=match):
        make_vec_env(2, **kw)


def test_disturbance_fixed_or_drawn_per_episode():
    """A fixed force is every environment's; a range draws each component per episode, inside
    it (the thesis' Fig. 4.13 force as the bounds' corner)."""
    env = make_vec_env(100, seed=2, disturbance=([0.0, -1.5, -1.0], [1.0, 0.0, 0.0]))
    env.reset()
    d = env.input_rows[:, INPUTS["disturbance"]]
    assert np.all((d >= [0.0, -1.5, -1.0]) & (d <= [1.0, 0.0, 0.0])) and np.all(d.std(0) > 0.2)
    fixed = make_vec_env(3, seed=2, disturbance=[1.0, -1.5, -1.0])
    fixed.reset()
    np.testing.assert_array_equal(fixed.input_rows[:, INPUTS["disturbance"]],
                                  np.tile([1.0, -1.5, -1.0], (3, 1)))


def test_uncertainty_spec():
    u = parse_uncertainty({"m_q": 0.8, "L": (0.9, 1.1)})
    assert u.low == (0.8, 1.0, 0.9, 1.0, 1.0, 1.0, 1.0)
    assert u.high == (0.8, 1.0, 1.1, 1.0, 1.0, 1.0, 1.0) and not u.fixed
    assert parse_uncertainty(None).fixed


def test_import_offboard_stays_light():
    """The main job's imports bring in neither Gymnasium nor torch."""
    code = ("import sys, offboard, offboard.control.tracking, offboard.flight.client\n"
            "assert 'gymnasium' not in sys.modules and 'torch' not in sys.modules\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0, proc.stderr
