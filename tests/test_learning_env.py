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


def test_plant_follows_the_independent_newton_euler_plant():
    """The same inputs from the same state give the same trajectory as
    ``sim_bridge.physics.SlungLoadPlant`` (its own coordinates and code; no drag, no ground),
    both RK4 at 1 kHz, over one second: to 1e-9."""
    from sim_bridge.physics import SlungLoadPlant

    body = Body()
    env = make_vec_env(1, reward="tracking", action="inputs", seed=0)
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
        sim.step(1 / 250, wrench=[hover * (1 + a[0]), *(10.0 * np.array(body.J) * a[1:])])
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


# --- the Gymnasium environment ------------------------------------------------------------------

@pytest.mark.parametrize("kw", [{}, {"uncertainty": {"m_q": (0.7, 0.9)}},
                                {"action": "unstructured"},
                                {"reward": "tracking", "action": "inputs"}])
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
])
def test_bad_options_are_one_clear_error(kw, match):
    with pytest.raises(ValueError, match=match):
        make_vec_env(2, **kw)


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
