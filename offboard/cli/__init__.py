"""The ``sls`` command: one entry point, one subcommand per job.

Each subcommand lives in its own module with a ``main(argv) -> int``; they are imported only
when used, so ``sls --help`` stays fast and the simulator (a separate package that never imports
``offboard``) is reached only through its own entry point.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys

from offboard.cli.args import ArgumentParser

# name -> (module, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "derive": ("offboard.cli.derive", "run the Dynamic Extension Algorithm and generate the law"),
    "reproduce": ("offboard.reproduce", "reproduce a thesis Chapter 3 case in-process"),
    "fly": ("offboard.cli.fly", "fly a trajectory over MAVLink (embedded simulator by default)"),
    "train": ("offboard.cli.train", "learn a correction of the nominal law with PPO (Ch. 4)"),
    "evaluate": ("offboard.cli.evaluate", "measure a learned correction (thesis Figs 4.8-4.14)"),
    "sweep": ("offboard.cli.sweep", "sweep PPO's hyperparameters with Ray Tune (Table 4.1)"),
    "sim": ("sim_bridge.cli", "run the simulated vehicle with its emulated PX4 autopilot"),
    "calibrate": ("mixer.calibrate_cli", "fit rotor constants from thrust-stand CSV files"),
}


def _available() -> dict[str, tuple[str, str]]:
    return {
        name: spec
        for name, spec in SUBCOMMANDS.items()
        if importlib.util.find_spec(spec[0]) is not None
    }


def run_subcommand(module: str, argv: list[str], prog: str) -> int:
    """Run ``module.main(argv)``; bad input becomes one line on stderr and exit status 2.

    Parameters
    ----------
    module : str
        Dotted name of the subcommand's module, which has ``main(argv) -> int``.
    argv : list of str
        Arguments after the subcommand's name.
    prog : str
        Program name to prefix error lines with (e.g. ``"sls fly"``).

    Returns
    -------
    int
        The subcommand's exit status (None counts as 0), 2 on ValueError or OSError, 130 on
        an interrupt, 141 (as a process killed by SIGPIPE) when its output's reader went away.
    """
    try:
        mod = importlib.import_module(module)
        return int(mod.main(argv) or 0)
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away (`sls calibrate FILE | head`): end quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no error at exit's flush
        return 128 + signal.SIGPIPE
    except (ValueError, OSError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2


def main(argv: list[str] | None = None) -> int:
    """Dispatch ``sls SUBCOMMAND ...`` to its module.

    Parameters
    ----------
    argv : list of str or None
        Command-line arguments after ``sls``; None takes ``sys.argv[1:]``.

    Returns
    -------
    int
        The subcommand's exit status; 0 after ``--help``, 2 when no command is given.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    available = _available()
    parser = ArgumentParser(
        prog="sls",
        description="Quadrotor with a cable-suspended load: derive, simulate, calibrate, fly.",
    )
    parser.add_argument("command", choices=sorted(available), metavar="COMMAND",
                        help="; ".join(f"{k}: {v[1]}" for k, v in available.items()))
    parser.add_argument("args", nargs=argparse.REMAINDER, help="arguments of the command")
    if not argv or argv[0] in ("-h", "--help"):
        parser.print_help()
        return 0 if argv else 2
    ns = parser.parse_args(argv[:1])
    return run_subcommand(available[ns.command][0], argv[1:], f"sls {ns.command}")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
