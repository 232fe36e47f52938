"""Evaluation of a learned correction (sls evaluate), the least-squares baseline, sls sweep."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

pytest.importorskip("gymnasium", reason="needs the learn extra (Gymnasium)")

from offboard.cli import main  # noqa: E402
from offboard.learning.policy import Policy, PolicyError, load_policy  # noqa: E402
from offboard.learning.policy import shipped_policy_path as shipped  # noqa: E402

FIGURES = ("fig4_8_training_reward.png", "fig4_9_steps_per_episode.png", "fig4_10_validation.png",
           "fig4_11_figure8_3d.png", "fig4_12_figure8_errors.png",
           "fig4_13_disturbance_errors.png", "fig4_14_conventional.png",
           "fig4_14_conventional_reward.png",
           "figure8_as_flown_errors.png")


def _fake_run(folder, rows=5):
    """A progress.csv as ``sls train`` writes it (the columns sls evaluate reads)."""
    folder.mkdir(parents=True)
    with (folder / "progress.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time/total_timesteps", "rollout/episodes", "rollout/ep_rew_mean",
                    "rollout/ep_len_mean", "rollout/ell_mean", "rollout/full_length",
                    "time/time_elapsed", "train/loss"])
        for k in range(rows):
            w.writerow([8192 * (k + 1), 10 * k, 100 + 50 * k, 200 + 100 * k, 2.0 / (k + 1),
                        0.1 * k, 2 * (k + 1), ""])
    return folder


def _rc(argv):
    """``sls ...``'s exit status (argparse's errors exit through SystemExit)."""
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


def _finite(value):
    return isinstance(value, (int, float)) and math.isfinite(value)


def test_evaluate_writes_figures_and_json(tmp_path, capsys):
    runs = [_fake_run(tmp_path / f"seed{k}") for k in range(3)]
    conv = _fake_run(tmp_path / "conventional")
    out = tmp_path / "eval"
    rc = main(["evaluate", "--policy", str(shipped()), "--out", str(out), "--episodes", "4",
               "--seconds", "1", "--disturbance-seconds", "1", "--lsq-episodes", "4",
               "--runs", *map(str, runs), "--conventional", str(conv)])
    text = capsys.readouterr().out
    assert rc == 0 and "goals:" in text
    for name in FIGURES:
        assert (out / name).stat().st_size > 10_000, name
    report = json.loads((out / "evaluation.json").read_text())
    for name in ("nominal", "least squares", "learned", "ideal"):
        v = report["validation"][name]
        assert all(_finite(v[k]) for k in ("ell_mean", "ell_median", "return_mean",
                                           "full_length", "position_error_mean")), name
        assert _finite(report["figure8"][name]["tail_error"])
    assert report["validation"]["ideal"]["ell_mean"] < 1e-8
    for name in ("nominal", "learned", "exact, nominal law",
                 "exact, nominal law, independent plant"):
        assert _finite(report["disturbance"][name]["max_error"]), name
        assert all(map(_finite, report["disturbance"][name]["max_per_10s"]))
    assert _finite(report["as_flown"]["learned"]["ran"])
    assert report["training"][str(runs[0])]["reward_ma200"] == 300.0
    assert report["conventional"]["steps_per_episode"] == 600.0
    assert _finite(report["goals"]["mean_ell_ratio"])


@pytest.mark.parametrize("argv, words", [
    (["--policy", "missing.npz"], "not found"),
    (["--episodes", "0"], "must be >= 1"),
    (["--disturbance", "1,2"], "three"),
    (["--uncertainty", "mass=0.8"], "unknown parameter"),
    (["--seconds", "-1"], "--seconds"),
    (["--runs", "no-such-folder"], "no progress.csv"),
])
def test_evaluate_bad_arguments_are_one_line(tmp_path, capsys, argv, words):
    args = ["--policy", str(shipped()), "--out", str(tmp_path / "e"), *argv]
    rc = _rc(["evaluate", *args])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err and words in err, err


def test_least_squares_lowers_the_loss():
    """The least-squares correction (4.30) fitted in about a second: validation loss at nominal
    m_q = 0.8 x true, median >= 100x and mean >= 2.5x below the nominal law's (docs: 1,180x and
    5.1x on 100 episodes)."""
    from offboard.learning.baseline import fit_least_squares
    from offboard.learning.evaluate import run_episodes

    model, info = fit_least_squares({"m_q": 0.8}, episodes=32, seed=1)
    assert info["features"] == 325 and info["ell_train"] * 2.5 <= info["ell_train_nominal"]
    nominal = run_episodes(None, {"m_q": 0.8}, episodes=32).summary()
    fitted = run_episodes(model, {"m_q": 0.8}, episodes=32).summary()
    assert fitted["ell_median"] * 100 <= nominal["ell_median"]
    assert fitted["ell_mean"] * 2.5 <= nominal["ell_mean"]
    assert fitted["full_length"] == 1.0


def test_shipped_policy_beats_the_nominal_law_on_a_short_figure8():
    """The shipped policy on 4 s of the figure-8 under nominal m_q = 0.8 x true (thesis' plant,
    from the reference's state): the loss (4.28) >= 5x below the nominal law's, as a mean
    (measured 33x) and as a median (272x); the path within 1 mm of the nominal law's (both 24
    mm at worst, the start), and every step's command finite."""
    from offboard.learning.evaluate import fly_figure8
    from offboard.learning.policy import load_policy

    learned = fly_figure8(load_policy(shipped()), {"m_q": 0.8}, 4.0)
    nominal = fly_figure8(None, {"m_q": 0.8}, 4.0)
    assert learned.t[-1] == pytest.approx(4.0) and nominal.t[-1] == pytest.approx(4.0)
    assert np.all(np.isfinite(learned.ell)) and np.all(np.isfinite(learned.p))
    assert learned.ell.mean() * 5.0 <= nominal.ell.mean()
    assert np.median(learned.ell) * 5.0 <= np.median(nominal.ell)
    assert abs(learned.error.max() - nominal.error.max()) < 1e-3


@pytest.mark.parametrize("factor", [0.9, 1.25])
def test_shipped_correction_scaled_by_the_mass_error_serves_other_masses(factor):
    """The shipped correction (for nominal m_q = 0.8 x true) times the mass error over that one,
    as ``LearnedController`` scales it: at nominal m_q = 0.9 and 1.25 x true the validation mean
    loss is >= 5x below the nominal law's (docs: 15x at both, on 100 episodes); unscaled it is
    above the nominal law's."""
    from offboard.learning.evaluate import run_episodes
    from offboard.learning.policy import load_policy

    policy = load_policy(shipped())
    k = (1.0 / factor - 1.0) / (1.0 / 0.8 - 1.0)
    scaled = run_episodes(lambda o: k * policy(o), {"m_q": factor}, episodes=16).summary()
    unscaled = run_episodes(policy, {"m_q": factor}, episodes=16).summary()
    nominal = run_episodes(None, {"m_q": factor}, episodes=16).summary()
    assert scaled["ell_mean"] * 5.0 <= nominal["ell_mean"]
    assert unscaled["ell_mean"] > nominal["ell_mean"]
    assert scaled["full_length"] == 1.0


def test_loss_is_the_quadratic_of_the_output_correction():
    """ell(a) = |G (c(a) - c*)|^2 (what the least-squares fit minimizes), against the env."""
    from offboard.learning import make_vec_env
    from offboard.learning.baseline import output_correction
    from offboard.learning.problem import INPUTS

    env = make_vec_env(16, uncertainty={"m_q": 0.8}, seed=4)
    env.reset()
    for _ in range(20):
        env.step(np.zeros((16, 20)))
    a = 0.05 * np.random.default_rng(0).normal(size=(16, 20))
    c_star, G = output_correction(env)
    v_r = env.input_rows[:, INPUTS["v_r"]]
    c = env.output_scale * a[:, :4] + np.einsum("nij,nj->ni", a[:, 4:].reshape(16, 4, 4), v_r)
    predicted = np.sum(np.einsum("nij,nj->ni", G, c - c_star) ** 2, axis=1)
    _, _, _, _, info = env.step(a)
    assert np.allclose(predicted, info["ell"], rtol=1e-9, atol=1e-12)


def test_policy_of_another_action_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    layers = [(rng.normal(size=(8, 24)), np.zeros(8)), (rng.normal(size=(4, 8)), np.zeros(4))]
    Policy(layers, {"action": "inputs"}).save(tmp_path / "p.npz")
    assert load_policy(tmp_path / "p.npz", action="inputs")(np.zeros(24)).shape == (4,)
    with pytest.raises(PolicyError, match="structured action"):
        load_policy(tmp_path / "p.npz")
    with pytest.raises(PolicyError, match="inputs correction has 4"):
        Policy(layers[:1], {"action": "inputs"})


def test_sweep_points_and_hyperparameters():
    pytest.importorskip("stable_baselines3", reason="needs the learn extra (SB3, torch)")
    from offboard.learning.sweep import TABLE_4_1, hyper, points
    from offboard.learning.train import PRESETS, TrainConfig

    base = PRESETS["default"]
    assert hyper("actor_layers", 2, base) == {"net": (100, 100)}
    assert hyper("critic_nodes", 64, base) == {"critic_net": (64, 64, 64)}
    assert hyper("advantage", "none", base) == {"normalize_advantage": False}
    assert hyper("n_steps", 200, base) == {"n_steps": 200}
    assert len(points(["gamma", "clip_range"])) == len(TABLE_4_1["gamma"]) + 5
    with pytest.raises(ValueError, match="unknown parameter"):
        points(["learning_rate"])
    p = TrainConfig({"m_p": 0.8}, hyper=hyper("critic_layers", 4, base)).preset_values()
    assert p.critic_net == (100,) * 4 and p.net == base.net
    with pytest.raises(ValueError, match="unknown hyperparameter"):
        TrainConfig({"m_p": 0.8}, hyper={"lr": 1.0}).preset_values()


def test_sweep_without_ray_is_one_line(tmp_path, capsys, monkeypatch):
    import offboard.cli.sweep as cli_sweep

    monkeypatch.setattr(cli_sweep, "have_ray", lambda: False)
    rc = main(["sweep", "--out", str(tmp_path / "s"), "--params", "gamma"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err and "sweep" in err and "pip install" in err


@pytest.mark.parametrize("argv, words", [
    (["--params", "learning_rate"], "unknown parameter"),
    (["--params", "batch_size", "--values", "0.5"], "positive integer"),
    (["--params", "gamma", "--values", "abc"], "must be a number"),
    (["--params", "gamma", "--steps", "0"], "--steps must be >= 1"),
])
def test_sweep_bad_arguments_are_one_line(tmp_path, capsys, argv, words):
    pytest.importorskip("ray", reason="needs the sweep extra (Ray Tune)")
    pytest.importorskip("stable_baselines3", reason="needs the learn extra (SB3, torch)")
    rc = _rc(["sweep", "--out", str(tmp_path / "s"), *argv])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err and words in err, err


@pytest.mark.slow
def test_small_sweep_on_ray(tmp_path, capsys):
    """Two trials of a few seconds each on a local Ray: the table and the figure."""
    pytest.importorskip("ray", reason="needs the sweep extra (Ray Tune)")
    pytest.importorskip("stable_baselines3", reason="needs the learn extra (SB3, torch)")
    out = tmp_path / "sweep"
    rc = main(["sweep", "--out", str(out), "--params", "gamma", "--values", "0.9,0.99",
               "--envs", "8", "--steps", "512", "--episodes", "2", "--num-cpus", "2"])
    captured = capsys.readouterr()
    text = captured.out
    assert rc == 0, text
    done = [line for line in captured.err.splitlines() if line.startswith("sls sweep: [")]
    assert [line.split("]")[0] for line in done] == ["sls sweep: [1/2", "sls sweep: [2/2"], done
    assert sorted(line.split(" = ")[1].split(":")[0] for line in done) == ["0.9", "0.99"], done
    assert all("ell mean" in line for line in done), done
    with (out / "sweep.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [(r["param"], float(r["value"])) for r in rows] == [("gamma", 0.9), ("gamma", 0.99)]
    assert all(r["status"] == "ok" and math.isfinite(float(r["ell_median"])) for r in rows)
    assert (out / "fig4_5_set1.png").stat().st_size > 10_000
    assert "best by ell_median" in text
