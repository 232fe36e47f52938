#!/usr/bin/env python3
"""Swap the controller in a closed loop: the DEA tracking law vs the geometric baseline.

Every controller has the same interface (``offboard.control.Controller``: built from the
vehicle's body, a trajectory and a rate; ``reset(t, x)``, ``ctrl(t, x)`` -> (ū, τ)), so one
closed-loop simulation (``offboard.control.simulate``) runs either against the independent
Newton-Euler plant (``sim_bridge.physics.SlungLoadPlant``, no ground, no MAVLink). The load
starts at rest 1 m north of and 0.5 m below the figure-8's centre, follows a smooth transfer
to it and then the thesis' figure-8; the script prints each controller's load-position error.

Run:

    python examples/swap_controller.py [--duration 16] [--controller dea geometric]
"""

from __future__ import annotations

import sys

import numpy as np

from airframe import load_airframe
from offboard.cli.args import ArgumentParser
from offboard.control import DEAController, GeometricController, Run, simulate
from offboard.control import trajectory as tr
from sim_bridge.physics import SlungLoadPlant

CONTROLLERS = {"dea": DEAController, "geometric": GeometricController}
RATE_HZ = 250.0  # control rate, Hz
TRANSFER_S = 4.0  # transfer from the start to the figure-8's centre, s


def reference(start: np.ndarray, duration: float) -> tr.Trajectory:
    """The load reference: a smooth transfer from ``start`` to the figure-8, then the figure-8.

    Parameters
    ----------
    start : numpy.ndarray (3,)
        Load position at t = 0, m, NED.
    duration : float
        Seconds of figure-8 after the transfer.

    Returns
    -------
    Trajectory
        y_d(t) = (p1, p2, p3, psi) and their derivatives.
    """
    centre = np.asarray(tr.THESIS_CENTER, dtype=float)
    return tr.chain([tr.point_to_point(start, centre, TRANSFER_S),
                     tr.figure8(centre, ramp=min(4.0, duration), duration=duration)])


def fly(name: str, duration: float) -> tuple[Run, np.ndarray]:
    """Run controller ``name`` in closed loop with the plant.

    Parameters
    ----------
    name : str
        ``dea`` or ``geometric``.
    duration : float
        Seconds of figure-8 after the transfer.

    Returns
    -------
    tuple of (Run, numpy.ndarray)
        The run (states and inputs at the control rate) and the load-position error (N,), m.
    """
    airframe = load_airframe()  # thesis Table 3.1
    start = np.asarray(tr.THESIS_CENTER) + [1.0, 0.0, 0.5]
    traj = reference(start, duration)
    controller = CONTROLLERS[name](airframe.body, traj, rate_hz=RATE_HZ)
    plant = SlungLoadPlant(airframe, ground_z=None, tick=1.0 / RATE_HZ)
    x0 = np.zeros(16)
    x0[:3] = start
    run = simulate(controller, plant, x0, TRANSFER_S + duration)
    ref = tr.sample(traj, run.t)[:, :3, 0]
    return run, np.linalg.norm(run.x[:, :3] - ref, axis=1)


def main(argv: list[str] | None = None) -> int:
    """Fly each controller named on the command line and print its errors; exit status."""
    p = ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=16.0,
                   help="seconds of figure-8 after the transfer (default 16, two periods)")
    p.add_argument("--controller", nargs="+", choices=sorted(CONTROLLERS),
                   default=["dea", "geometric"], help="controllers to compare")
    args = p.parse_args(argv)
    if not 0 < args.duration <= 600:
        p.error(f"--duration must be in (0, 600] s, got {args.duration}")
    worst = 0.0
    for name in args.controller:
        run, err = fly(name, args.duration)
        after = run.t >= TRANSFER_S
        rms = float(np.sqrt(np.mean(err[after] ** 2)))
        print(f"{name:9s}: load error on the figure-8: RMS {100 * rms:.2f} cm, max "
              f"{100 * err[after].max():.2f} cm; over the whole run max {100 * err.max():.2f} cm; "
              f"degraded steps {int(run.degraded.sum())}")
        worst = max(worst, float(err.max()))
    return 0 if np.isfinite(worst) else 1


if __name__ == "__main__":
    sys.exit(main())
