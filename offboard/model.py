"""The slung-load model's former home, kept importable: the model lives in
:mod:`offboard.control.model`, and ``offboard.model.slung_load(params).xdot(x, u, d_q)`` works as
before."""

from offboard.control.model import *  # noqa: F403
