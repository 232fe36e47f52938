"""``sls train --extension nominal``: PPO on the plant as the controller flies it."""

from __future__ import annotations

import csv
import json

import pytest

pytest.importorskip("gymnasium", reason="needs the learn extra (Gymnasium)")


def test_train_as_flown_writes_a_policy(tmp_path, capsys):
    """A few thousand env-steps with the tracking reward: a policy file marked as flown, with
    the output scale the controller reads, started from the initial action."""
    pytest.importorskip("stable_baselines3", reason="needs the learn extra (SB3, torch)")
    from offboard.cli import main
    from offboard.learning.policy import load_policy

    out = tmp_path / "run"
    rc = main(["train", "--extension", "nominal", "--reward", "tracking", "--envs", "16",
               "--output-scale", "100,100,10000,1", "--initial-action", "2=-0.5",
               "--steps", str(16 * 32 * 4), "--seed", "0", "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    policy = load_policy(out / "policy.npz")
    assert policy.meta["extension"] == "nominal" and policy.meta["reward"] == "tracking"
    assert policy.meta["steps"] == 2048
    assert ("--extension nominal --output-scale 100,100,10000,1 --initial-action 2=-0.5"
            in policy.meta["command"])
    assert policy.output_scale.tolist() == [100.0, 100.0, 10000.0, 1.0]
    bias = policy.layers[-1][1]  # PPO starts from the initial action and moves off it
    assert abs(bias[2] + 0.5) < 0.1 and abs(bias[2] + 0.5) > 0.0 and abs(bias[3]) < 0.1
    assert json.loads((out / "config.json").read_text())["extension"] == "nominal"
    with (out / "progress.csv").open() as f:
        rows = list(csv.DictReader(f))
    rewards = [float(r["rollout/ep_rew_mean"]) for r in rows if r.get("rollout/ep_rew_mean")]
    assert rewards and all(0.0 <= r <= 800.0 for r in rewards)


def test_as_flown_with_the_exact_loss_is_refused(tmp_path, capsys):
    """The linearization reward needs (4.21), which the plant as flown does not satisfy."""
    pytest.importorskip("stable_baselines3", reason="needs the learn extra (SB3, torch)")
    from offboard.cli import main

    out = tmp_path / "run"
    rc = main(["train", "--extension", "nominal", "--reward", "linearization", "--envs", "4",
               "--steps", "128", "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err and "extension='nominal'" in err
    assert not (out / "policy.npz").exists()


@pytest.mark.parametrize("option, bad", [
    ("--output-scale", "1,2"), ("--output-scale", "10,10,x,1"), ("--output-scale", "10,10,0,1"),
    ("--output-scale", "10,10,inf,1"), ("--initial-action", "20=1"),
    ("--initial-action", "2"), ("--initial-action", "2=nan")])
def test_bad_scale_or_initial_action_is_one_line(tmp_path, capsys, option, bad):
    pytest.importorskip("stable_baselines3", reason="needs the learn extra (SB3, torch)")
    from offboard.cli import main

    rc = main(["train", option, bad, "--steps", "128", "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err and option in err
    assert not (tmp_path / "r").exists()
