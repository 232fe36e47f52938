#!/usr/bin/env python3
"""A vehicle heavier than the model: the DEA law, the DEA law with a mass estimate, the learned law.

The controllers are built on the packaged airframe with the vehicle's mass times ``--factor``
(0.8: the model is 20 % light), and fly the thesis' tracking figure-8 from the reference's state
against the independent plant (``sim_bridge.physics.SlungLoadPlant``) with the true vehicle: the
nominal DEA law (``DEAController``), the same with the extension's thrust built on an online
estimate of the mass (``estimate_mass=True``), and the DEA law with the shipped learned
correction (``offboard.learning.LearnedController``, which estimates the mass by default). The
flight stops where the load is 1 m off; the script prints how long each ran, its largest load
error and that of the last 5 s.

Run:

    python examples/learned_mass_mismatch.py [--factor 0.8] [--duration 20]
"""

from __future__ import annotations

import sys
from dataclasses import replace

from airframe import load_airframe
from offboard.cli.args import ArgumentParser
from offboard.control import DEAController
from offboard.control.trajectory import thesis_tracking
from offboard.learning.controller import LearnedController
from offboard.learning.evaluate import fly_controller

RATE_HZ = 250.0  # control rate, Hz
BOUND_M = 1.0  # fly_controller stops where the load is this far off, m


def main() -> int:
    """Fly the three controllers and print their errors."""
    ap = ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--factor", type=float, default=0.8,
                    help="the model's vehicle mass over the true one (default 0.8)")
    ap.add_argument("--duration", type=float, default=20.0, help="seconds (default 20)")
    args = ap.parse_args()
    if not (0.5 <= args.factor <= 2.0 and 5.0 < args.duration <= 120.0):
        ap.error("--factor must be in [0.5, 2] and --duration in (5, 120] s")
    vehicle = load_airframe(None)
    true = vehicle.body
    model = replace(true, m_q=args.factor * true.m_q)
    print(f"model: vehicle {model.m_q:.3f} kg; flown: {true.m_q:.3f} kg")
    traj = thesis_tracking()
    controllers = {
        "dea": DEAController(model, traj, rate_hz=RATE_HZ),
        "dea, mass estimate": DEAController(model, traj, rate_hz=RATE_HZ, estimate_mass=True),
        "dea-learned": LearnedController(model, traj, rate_hz=RATE_HZ),
    }
    for name, ctrl in controllers.items():
        flight = fly_controller(ctrl, vehicle, args.duration)
        e, ran = flight.error, float(flight.t[-1])
        mass = f", estimated mass {ctrl.mass.m_hat:.3f} kg" if ctrl.mass is not None else ""
        if e[-1] > BOUND_M:
            print(f"{name:<19}: the load left the {BOUND_M:g} m bound at {ran:.2f} s{mass}")
            continue
        tail = e[-round(5.0 * RATE_HZ):].max()
        print(f"{name:<19}: ran {ran:5.2f} s, largest load error {100 * e.max():6.2f} cm, "
              f"last 5 s {1e3 * tail:7.2f} mm{mass}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
