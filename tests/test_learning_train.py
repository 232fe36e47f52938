"""PPO training (offboard.learning.train), the policy file and the learned controller."""

from __future__ import annotations

import csv
import json
import math
import time

import numpy as np
import pytest

from airframe import Body
from offboard.control.tracking import DEAController
from offboard.control.trajectory import thesis_tracking
from offboard.learning.controller import LearnedController
from offboard.learning.policy import OBS_SCALE, Policy, PolicyError, load_policy

pytest.importorskip("gymnasium", reason="needs the learn extra (Gymnasium)")


def _policy(last_bias: float = 0.0, seed: int = 0) -> Policy:
    """A 3 x 100 tanh actor with random hidden layers; its output layer zero, bias aside."""
    rng = np.random.default_rng(seed)
    hidden = [(0.1 * rng.normal(size=(100, n)), np.zeros(100)) for n in (24, 100, 100)]
    return Policy([*hidden, (np.zeros((20, 100)), np.full(20, last_bias))])


def _start() -> tuple[np.ndarray, object]:
    traj = thesis_tracking()
    x = np.zeros(16)
    x[:3], x[8:11] = traj(0.0)[:3, 0], traj(0.0)[:3, 1]  # load position and velocity
    return x, traj


def test_zero_correction_is_the_nominal_law():
    x, traj = _start()
    nominal = DEAController(Body(), traj, rate_hz=250.0, compiled_step=False)
    learned = LearnedController(Body(), traj, policy=_policy(), rate_hz=250.0,
                                estimate_mass=False)
    nominal.reset(0.0, x)
    learned.reset(0.0, x)
    rng = np.random.default_rng(1)
    for k in range(20):
        xk = x + 0.01 * rng.normal(size=16)
        assert np.array_equal(nominal(k / 250.0, xk).u, learned(k / 250.0, xk).u)


class _Broken(Policy):
    """A policy whose output is ``value`` everywhere."""

    def __init__(self, value: float) -> None:
        super().__init__(_policy().layers)
        self.value = value

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return np.full(20, self.value)


@pytest.mark.parametrize("bad", [math.nan, math.inf, 1e308])
def test_non_finite_correction_falls_back_to_the_nominal_law(bad):
    x, traj = _start()
    nominal = DEAController(Body(), traj, rate_hz=250.0, compiled_step=False)
    learned = LearnedController(Body(), traj, policy=_Broken(bad), rate_hz=250.0,
                                estimate_mass=False)
    nominal.reset(0.0, x)
    learned.reset(0.0, x)
    for k in range(10):
        out = learned(k / 250.0, x)
        assert np.all(np.isfinite(out.u))
        assert out.status == "correction not finite: nominal law"
        assert np.array_equal(out.u, nominal(k / 250.0, x).u)
    out = learned(1.0, np.full(16, math.nan))  # and the DEA law's own guards
    assert out.degraded and np.all(np.isfinite(out.u))


def test_policy_file_round_trip(tmp_path):
    p = _policy(0.01)
    p.save(tmp_path / "p.npz")
    q = load_policy(tmp_path / "p.npz")
    obs = np.random.default_rng(2).normal(size=(5, 24))
    assert np.allclose(p(obs), q(obs), atol=1e-6)


def _one_line(exc: pytest.ExceptionInfo) -> str:
    text = str(exc.value)
    assert "\n" not in text
    return text


def test_corrupt_or_mismatched_policy_file(tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a policy")
    with pytest.raises(PolicyError) as exc:
        load_policy(bad)
    assert "not a policy file" in _one_line(exc)
    with pytest.raises(PolicyError) as exc:
        load_policy(tmp_path / "missing.npz")
    assert "not found" in _one_line(exc)
    other = _policy()
    other.meta["obs_scale"] = [2 * s for s in OBS_SCALE]
    other.save(tmp_path / "scale.npz")
    with pytest.raises(PolicyError) as exc:
        load_policy(tmp_path / "scale.npz")
    assert "another obs_scale" in _one_line(exc)
    np.savez(tmp_path / "shape.npz", meta=np.array('{"format": "slung-load-policy", '
             '"version": 1, "action": "structured", "obs_scale": ' + str(list(OBS_SCALE))
             + ', "output_scale": [10.0, 10.0, 10.0, 1.0]}'), w0=np.zeros((4, 24)),
             b0=np.zeros(4))
    with pytest.raises(PolicyError) as exc:
        load_policy(tmp_path / "shape.npz")
    assert "structured correction has 20" in _one_line(exc)


def test_fly_with_a_corrupt_policy_is_one_line(tmp_path, capsys):
    from offboard.cli import main

    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"\x00" * 64)
    rc = main(["fly", "--controller", "dea-learned", "--policy", str(bad),
               "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err and "not a policy file" in err


def test_short_training_run(tmp_path):
    """Seconds of PPO: the loss is finite, the policy moves off zero, the run resumes."""
    pytest.importorskip("stable_baselines3", reason="needs the learn extra (SB3, torch)")
    from offboard.learning.train import TrainConfig, train

    config = TrainConfig(uncertainty={"m_q": 0.8}, envs=16, steps=16 * 32 * 2, seed=0)
    train(config, tmp_path, checkpoint_every=math.inf)
    with (tmp_path / "progress.csv").open() as f:
        rows = list(csv.DictReader(f))
    losses = [float(r["train/loss"]) for r in rows if r.get("train/loss")]
    assert losses and all(math.isfinite(v) for v in losses)
    policy = load_policy(tmp_path / "policy.npz")
    assert np.any(policy.layers[-1][0] != 0.0)
    assert policy.meta["uncertainty"] == {"m_q": 0.8} and policy.meta["steps"] == 1024
    resumed = TrainConfig(uncertainty={}, steps=1)  # ignored: the folder's config is used
    (tmp_path / "config.json").write_text((tmp_path / "config.json").read_text()
                                          .replace("1024", "2048"))
    model = train(resumed, tmp_path, resume=True, checkpoint_every=math.inf)
    assert model.num_timesteps == 2048


def test_alpha_scale_and_log_reward(tmp_path):
    """``alpha_scale``: PPO's a_alpha reaches the environment times the scale, and the exported
    policy gives the environment's units (its a_alpha rows are the actor's times the scale).
    ``reward_shape="log"``: 1 at no cost, 0.8 at a cost of 9 (one decade of five), 0 from 1e5."""
    pytest.importorskip("stable_baselines3", reason="needs the learn extra (SB3, torch)")
    import torch

    from offboard.learning.train import TrainConfig, export_policy, make_env, make_model

    config = TrainConfig(uncertainty={"m_q": 0.8}, envs=4, steps=128, seed=0, alpha_scale=0.1,
                         reward_shape="log", initial_action=[0.0] * 4 + [0.05] * 16)
    env = make_env(config)
    assert env.env.reward_shape == "log"
    np.testing.assert_allclose(env.action_scale, [1.0] * 4 + [0.1] * 16)
    model = make_model(config, env)
    obs = np.random.default_rng(0).normal(size=(3, 24)).astype(np.float32)
    with torch.no_grad():
        mean = model.policy.get_distribution(torch.as_tensor(obs)).distribution.mean.numpy()
    np.testing.assert_allclose(mean[:, 4:], 0.5, atol=1e-6)  # 0.05 in PPO's units: 0.5
    policy = export_policy(model, config)
    np.testing.assert_allclose(policy(obs)[:, 4:], 0.1 * mean[:, 4:], rtol=1e-5)
    np.testing.assert_allclose(policy(obs)[:, :4], mean[:, :4], rtol=1e-5, atol=1e-7)
    assert policy.meta["alpha_scale"] == 0.1 and policy.meta["reward_shape"] == "log"
    e = env.env
    e._ell = np.array([0.0, 9.0, 1e5, 1e9]) * e.ell_scale
    e.reward_kind = "linearization"
    np.testing.assert_allclose(e._reward(), [1.0, 0.8, 0.0, 0.0])


def test_training_is_deterministic_for_a_seed(tmp_path):
    pytest.importorskip("stable_baselines3", reason="needs the learn extra (SB3, torch)")
    from offboard.learning.train import TrainConfig, train

    config = TrainConfig(uncertainty={"m_q": 0.8}, envs=8, steps=8 * 32, seed=3)
    train(config, tmp_path / "a", checkpoint_every=math.inf)
    train(config, tmp_path / "b", checkpoint_every=math.inf)
    a, b = load_policy(tmp_path / "a" / "policy.npz"), load_policy(tmp_path / "b" / "policy.npz")
    assert all(np.array_equal(wa, wb) for (wa, _), (wb, _) in zip(a.layers, b.layers))


@pytest.mark.slow
def test_learning_improves_the_loss_within_a_minute(tmp_path):
    """PPO (default preset, 256 environments) for at most 60 s of wall time lowers the median
    loss (4.28) of 64 validation episodes at nominal m_q = 0.8 x true by >= 2x."""
    pytest.importorskip("stable_baselines3", reason="needs the learn extra (SB3, torch)")
    from offboard.learning.train import TrainConfig, train, validate

    config = TrainConfig(uncertainty={"m_q": 0.8}, envs=256, steps=256 * 32 * 25, seed=0)
    t0 = time.monotonic()
    train(config, tmp_path, checkpoint_every=math.inf)
    took = time.monotonic() - t0
    nominal = validate(None, {"m_q": 0.8}, episodes=64)
    learned = validate(load_policy(tmp_path / "policy.npz"), {"m_q": 0.8}, episodes=64)
    print(f"trained {took:.0f} s: median loss {nominal['ell_median']:.3g} nominal, "
          f"{learned['ell_median']:.3g} learned")
    assert took < 60.0
    assert learned["ell_median"] * 2.0 <= nominal["ell_median"]


def test_learned_law_on_the_track_case_stays_near_the_dea_law():
    """The thesis' tracking case (3.19) over 3 s, flown with the model's own vehicle: the mass
    estimate finds no mass error, so the correction (for nominal m_q = 0.8 x true) is scaled to
    about none. Yaw error: dea 2.75 mrad, dea-learned 2.75 mrad (4.73 mrad unscaled; the policy
    shipped before, with a_alpha in the environment's units: 7.2 mrad, 0.59 rad without the
    trained-domain guard)."""
    from airframe import load_airframe
    from offboard.reproduce import CASES, simulate

    airframe = load_airframe(None)
    yaw = {kind: np.max(np.abs(simulate(kind, CASES["track"], airframe, 500.0, 3.0)[0][:, 16]))
           for kind in ("dea", "dea-learned")}
    assert yaw["dea"] < 0.0055
    assert yaw["dea-learned"] < 1.05 * yaw["dea"]


def test_the_correction_fades_out_at_the_edge_of_the_trained_domain():
    """Sweep the cable angle alpha of a state on the figure-8 across the shipped policy's
    trained domain: the correction goes from all to none with no jump in the command (a switch
    there would jump the yaw torque by 0.39 N m; the fade's largest step is 0.0115 N m per
    1 mrad of alpha, 3 % of that)."""
    from airframe import load_airframe
    from sim_bridge.physics import SlungLoadPlant

    airframe, traj = load_airframe(None), thesis_tracking()
    # without the mass estimate: the correction as trained, not scaled by a mass error
    ctrl = LearnedController(airframe.body, traj, rate_hz=250.0, estimate_mass=False)
    nominal = DEAController(airframe.body, traj, rate_hz=250.0, compiled_step=False)
    plant = SlungLoadPlant(airframe, ground_z=None)
    x = np.zeros(16)
    x[:3] = traj(0.0)[:3, 0]
    plant.set_thesis_state(x)
    ctrl.reset(0.0, x)
    for k in range(1000):
        plant.step(1 / 250, wrench=ctrl(k / 250, plant.thesis_state()).u)
    t, x, xi = 4.0, plant.thesis_state(), np.array(ctrl.xi)
    u, u_nominal, weight = [], [], []
    for alpha in x[3] + np.linspace(-0.05, 0.4, 451):
        y = x.copy()
        y[3] = alpha
        ctrl.reset(t, y, xi)
        nominal.reset(t, y, xi)
        out = ctrl(t, y)
        u.append(out.u)
        weight.append(ctrl.weight)
        u_nominal.append(nominal(t, y).u)
        if ctrl.weight == 0.0:
            assert out.status == "outside the trained domain: nominal law"
            assert np.array_equal(out.u, u_nominal[-1])
    u, u_nominal, weight = map(np.array, (u, u_nominal, weight))
    assert weight[0] == 1.0 and weight[-1] == 0.0 and np.all(np.diff(weight) <= 0.0)
    assert np.sum((weight > 0.0) & (weight < 1.0)) >= 20
    edge = np.argmax(weight < 1.0) - 1
    switch = np.abs(u[edge] - u_nominal[edge])
    step = np.max(np.abs(np.diff(u, axis=0)), axis=0)
    step_nominal = np.max(np.abs(np.diff(u_nominal, axis=0)), axis=0)
    assert switch[3] > 0.2
    assert step[3] <= 0.02 and step[3] <= 0.06 * switch[3]
    assert np.all(step <= step_nominal + 0.06 * switch + 1e-9)
    # the note comes once while the state stays outside; the action stays in its box
    y = x.copy()
    y[3] = x[3] + 0.4
    ctrl.reset(t, y, xi)
    notes = [ctrl(t + k / 250, y).status for k in range(5)]
    assert notes[0] == "outside the trained domain: nominal law" and not any(notes[1:])
    assert np.all(np.abs(_policy(last_bias=5.0)(np.zeros(24))) <= 1.0)


def test_correction_scales_with_the_estimated_mass_error():
    """The shipped policy is for nominal m_q = 0.8 x true: the correction's scale is the
    estimated mass error over that one, 0 for the model's mass, 1 at 1.25 x, -1 at most."""
    x, traj = _start()
    ctrl = LearnedController(Body(), traj, rate_hz=250.0)
    ctrl.reset(0.0, x)
    ctrl(0.0, x)
    assert ctrl.schedule == 0.0 and ctrl.weight == 0.0 and not np.any(ctrl.correction)
    for ratio, expected in ((1.25, 1.0), (1.125, 0.5), (0.9, -0.4), (0.5, -1.0)):
        ctrl.mass.update = lambda dt, x, u, r=ratio: r * Body().m_q  # an estimate held there
        ctrl.mass.m_hat = ratio * Body().m_q
        ctrl(0.004, x)
        assert ctrl.schedule == pytest.approx(expected)
    unscheduled = LearnedController(Body(), traj, rate_hz=250.0, estimate_mass=False)
    unscheduled.reset(0.0, x)
    unscheduled(0.0, x)
    assert unscheduled.schedule == 1.0 and unscheduled.weight > 0.0


def test_policy_file_without_a_trained_domain_loads(tmp_path):
    from offboard.learning.policy import (
        DEFAULT_OBS_HIGH,
        DEFAULT_OBS_LOW,
        observed_range,
        shipped_policy_path,
    )

    p = _policy(0.01)
    meta = {k: v for k, v in p.meta.items() if k not in ("obs_low", "obs_high")}
    arrays = {"meta": np.array(json.dumps(meta))}
    for i, (w, b) in enumerate(p.layers):
        arrays[f"w{i}"], arrays[f"b{i}"] = w, b
    np.savez(tmp_path / "old.npz", **arrays)
    old = load_policy(tmp_path / "old.npz")
    assert np.array_equal(old.obs_low, DEFAULT_OBS_LOW)
    assert np.array_equal(old.obs_high, DEFAULT_OBS_HIGH)
    # the default is the nominal law's range from the initial distribution (1024 episodes):
    # 16 of them lie within it to 5 % of its span
    low, high = observed_range(None, {"m_q": 0.8}, episodes=16, seed=1)
    span = np.subtract(DEFAULT_OBS_HIGH, DEFAULT_OBS_LOW)
    assert np.all(np.array(low) >= DEFAULT_OBS_LOW - 0.05 * span)
    assert np.all(np.array(high) <= DEFAULT_OBS_HIGH + 0.05 * span)
    # the shipped file keeps its own, and a domain that does not fit is one line
    shipped = load_policy(shipped_policy_path())
    assert not np.array_equal(shipped.obs_low, DEFAULT_OBS_LOW)
    meta["obs_low"], meta["obs_high"] = [0.0] * 24, [0.0] * 24
    arrays["meta"] = np.array(json.dumps(meta))
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(PolicyError, match="trained domain"):
        load_policy(tmp_path / "bad.npz")
