"""``sls train``: learn a correction of the nominal law with PPO (thesis Chapter 4).

Writes to ``--out``: ``checkpoint.zip`` (Stable-Baselines3), ``config.json``, ``policy.npz`` (the
actor, for ``sls fly --controller dea-learned --policy``), ``progress.csv`` and, where the
``tensorboard`` package is installed, TensorBoard events. ``--resume DIR`` goes on from a
checkpoint; Ctrl-C saves and prints the command that resumes.
"""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

from offboard.cli.args import ArgumentParser

PRESET_NAMES = ("default", "thesis")


def parse_uncertainty_text(text: str) -> dict[str, float | tuple[float, float]]:
    """Read ``m_q=0.8`` or ``m_q=0.7:0.9,J=1.2`` (a range is drawn per episode).

    Parameters
    ----------
    text : str
        Comma-separated ``name=factor`` or ``name=low:high`` (nominal / true).

    Returns
    -------
    dict
        {name: factor or (low, high)}.

    Raises
    ------
    ValueError
        For text not of that form.
    """
    spec: dict[str, float | tuple[float, float]] = {}
    for item in filter(None, (s.strip() for s in text.split(","))):
        name, eq, value = item.partition("=")
        if not eq or not name:
            raise ValueError(f"--uncertainty: expected name=factor, got {item!r}")
        try:
            parts = [float(v) for v in value.split(":")]
        except ValueError:
            raise ValueError(f"--uncertainty: {value!r} is not a number") from None
        if len(parts) not in (1, 2):
            raise ValueError(f"--uncertainty: expected factor or low:high, got {value!r}")
        spec[name.strip()] = parts[0] if len(parts) == 1 else (parts[0], parts[1])
    return spec


def parse_output_scale(text: str) -> list[float]:
    """Read ``10,10,5000,1``: the output scale of the correction.

    Parameters
    ----------
    text : str
        Four comma-separated numbers > 0 (m/s^6 on p, rad/s^2 on psi).

    Returns
    -------
    list of float
        The four scales.

    Raises
    ------
    ValueError
        For text not of that form.
    """
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 4 or not all(math.isfinite(v) and v > 0 for v in values):
        raise ValueError(f"--output-scale: expected 4 numbers > 0, got {text!r}")
    return values


def parse_initial_action(text: str) -> list[float]:
    """Read ``2=-0.5,6=0.1``: entries of the 20-number action, the others zero.

    Parameters
    ----------
    text : str
        Comma-separated ``index=value``, index in 0..19 (a_beta 0..3, a_alpha 4..19 row by
        row), value finite.

    Returns
    -------
    list of float
        The action (20).

    Raises
    ------
    ValueError
        For text not of that form.
    """
    action = [0.0] * 20
    for item in filter(None, (t.strip() for t in text.split(","))):
        index, eq, value = item.partition("=")
        try:
            i, v = int(index), float(value)
        except ValueError:
            i, v = -1, math.nan
        if not (eq and 0 <= i < 20 and math.isfinite(v)):
            raise ValueError(f"--initial-action: expected index=value, index 0..19, got {item!r}")
        action[i] = v
    return action


def main(argv: list[str]) -> int:
    """Run ``sls train``.

    Parameters
    ----------
    argv : list of str
        The arguments after ``train``.

    Returns
    -------
    int
        0 when trained, 130 when interrupted (saved).
    """
    parser = ArgumentParser(prog="sls train", description=__doc__.split("\n\n")[0])
    parser.add_argument("--uncertainty", default="m_q=0.8",
                        help="nominal/true factors, e.g. m_q=0.8 or m_q=0.7:0.9,J=1.2")
    parser.add_argument("--reward", choices=("linearization", "tracking"),
                        default="linearization")
    parser.add_argument("--action", choices=("structured", "inputs"), default="structured",
                        help="the correction of the law, or the inputs themselves (thesis 4.32, "
                             "with --reward tracking)")
    parser.add_argument("--extension", choices=("true", "nominal"), default="true",
                        help="the plant's dynamic extension: with the true parameters (the "
                             "thesis' plant) or the nominal ones (as flown; --reward tracking)")
    parser.add_argument("--output-scale", metavar="SX,SY,SZ,SPSI", default=None,
                        help="y^(r) per unit of the correction a_beta (m/s^6 on p, rad/s^2 on "
                             "psi; default 10,10,10,1)")
    parser.add_argument("--initial-action", metavar="I=V,...", default=None,
                        help="the correction PPO starts from: entries I (0..19) of the action "
                             "and their values, the others zero (default all zero)")
    parser.add_argument("--alpha-scale", type=float, default=1.0, metavar="A",
                        help="the correction a_alpha per unit of PPO's action (default 1, the "
                             "environment's unit; the shipped policy: 0.1)")
    parser.add_argument("--reward-shape", choices=("inverse", "log"), default="inverse",
                        help="1/(1 + cost) or 1 - log10(1 + cost)/5 per step (default inverse; "
                             "the shipped policy: log)")
    parser.add_argument("--preset", choices=PRESET_NAMES, default="default")
    parser.add_argument("--envs", type=int, default=None,
                        help="environments stepped together (default the preset's)")
    parser.add_argument("--steps", type=int, default=3_000_000, help="environment steps")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, help="folder of the run")
    parser.add_argument("--resume", type=Path, metavar="DIR",
                        help="go on training the run in DIR (its config.json)")
    args = parser.parse_args(argv)
    if (args.out is None) == (args.resume is None):
        parser.error("give --out DIR for a new run or --resume DIR")
    if not (math.isfinite(args.alpha_scale) and args.alpha_scale > 0):
        parser.error(f"--alpha-scale must be > 0, got {args.alpha_scale}")
    if args.action != "structured":
        args.alpha_scale = 1.0  # no a_alpha to scale
    if importlib.util.find_spec("stable_baselines3") is None:
        raise ValueError("sls train needs the learn extra: pip install -e '.[learn]'")
    from offboard.learning.train import TrainConfig, train

    config = TrainConfig(uncertainty=parse_uncertainty_text(args.uncertainty),
                         reward=args.reward, action=args.action, extension=args.extension,
                         preset=args.preset, envs=args.envs, steps=args.steps, seed=args.seed,
                         output_scale=(None if args.output_scale is None
                                       else parse_output_scale(args.output_scale)),
                         initial_action=(None if args.initial_action is None
                                         else parse_initial_action(args.initial_action)),
                         alpha_scale=args.alpha_scale, reward_shape=args.reward_shape)
    out = args.resume or args.out
    try:
        train(config, out, resume=args.resume is not None, stream=sys.stderr)
    except KeyboardInterrupt:
        return 130
    print(f"trained; policy: {out / 'policy.npz'}")
    return 0
