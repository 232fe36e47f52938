"""What it costs to learn the correction: PPO to a stated validation improvement, and the
least-squares baseline, beside the thesis' > 32,000 episodes.

Run:  .venv/bin/python benchmarks/bench_training.py [--target 10] [--metric mean]
      [--budget 12000000] [--chunk 524288] [--envs 1024] [--alpha-scale 0.1]
      [--reward-shape log] [--seed 0] [--episodes 100]

PPO (the ``default`` preset, one torch thread; by default the shipped policy's options) trains
on the thesis' problem at nominal m_q = 0.8 x true in chunks of ``--chunk`` env-steps; after
each chunk the actor's mean is validated on ``--episodes`` episodes from random initial
conditions (seed 12345, not counted in the training time). It stops when the validation's mean
(or median) loss (4.28) is ``--target`` times below the nominal law's, or at ``--budget``
env-steps. Printed: training wall time, env-steps
and episodes (every episode finished in training, the first, randomly shortened one of each
environment included) to the target; the same figures for the least-squares fit of
:mod:`offboard.learning.baseline`; the load average at the start and the end.
"""

from __future__ import annotations

import argparse
import os
import time

THESIS_EPISODES = 32_000  # §4.3.2: "we removed the first 32000 episodes ... no reward/learning"


def main() -> None:
    """Run the benchmark and print its figures."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--target", type=float, default=10.0,
                    help="loss improvement over the nominal law to reach")
    ap.add_argument("--metric", choices=("mean", "median"), default="mean",
                    help="of the validation loss")
    ap.add_argument("--budget", type=int, default=12_000_000, help="most env-steps of PPO")
    ap.add_argument("--chunk", type=int, default=524_288, help="env-steps between validations")
    ap.add_argument("--envs", type=int, default=1024)
    ap.add_argument("--alpha-scale", type=float, default=0.1)
    ap.add_argument("--reward-shape", choices=("inverse", "log"), default="log")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--episodes", type=int, default=100, help="validation episodes")
    args = ap.parse_args()
    key = f"ell_{args.metric}"

    from offboard.learning.baseline import fit_least_squares
    from offboard.learning.evaluate import run_episodes
    from offboard.learning.train import TrainConfig, export_policy, make_env, make_model

    unc = {"m_q": 0.8}
    load0 = os.getloadavg()[0]
    nominal = run_episodes(None, unc, args.episodes).summary()[key]
    goal = nominal / args.target
    print(f"nominal law: validation {args.metric} loss {nominal:.3g}; target {goal:.3g} "
          f"({args.target:g}x lower), {args.episodes} episodes")

    t0 = time.perf_counter()
    lsq, info = fit_least_squares(unc, episodes=64, seed=1)
    lsq_s = time.perf_counter() - t0
    lsq_ell = run_episodes(lsq, unc, args.episodes).summary()[key]
    print(f"least squares: {lsq_s:.1f} s, {64 * 800:,} env-steps, 64 episodes of the nominal "
          f"law; {args.metric} loss {lsq_ell:.3g} ({nominal / lsq_ell:.1f}x lower): target "
          f"{'reached' if lsq_ell <= goal else 'not reached'}")

    config = TrainConfig(uncertainty=unc, envs=args.envs, steps=args.budget, seed=args.seed,
                         alpha_scale=args.alpha_scale, reward_shape=args.reward_shape)
    env = make_env(config)
    model = make_model(config, env)
    trained, reached = 0.0, None
    while model.num_timesteps < args.budget:
        t1 = time.perf_counter()
        model.learn(args.chunk, reset_num_timesteps=False)
        trained += time.perf_counter() - t1
        ell = run_episodes(export_policy(model, config), unc, args.episodes).summary()[key]
        print(f"  PPO {model.num_timesteps:>11,} env-steps  {env.episodes:>6,} episodes  "
              f"{trained:6.1f} s  {args.metric} loss {ell:.3g} ({nominal / ell:.1f}x lower)",
              flush=True)
        if ell <= goal:
            reached = (trained, model.num_timesteps, env.episodes)
            break
    if reached:
        print(f"PPO: target reached after {reached[0]:.0f} s of training, {reached[1]:,} "
              f"env-steps, {reached[2]:,} episodes ({reached[2] / THESIS_EPISODES:.2f} x the "
              f"thesis' > {THESIS_EPISODES:,} episodes before any learning)")
    else:
        print(f"PPO: target not reached in {args.budget:,} env-steps ({trained:.0f} s, "
              f"{env.episodes:,} episodes)")
    print(f"load average: {load0:.2f} at the start, {os.getloadavg()[0]:.2f} at the end")


if __name__ == "__main__":
    main()
