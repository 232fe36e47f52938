"""The slung-load controllers: the SLS model, the DEA tracking law and its gains, the online mass
estimate of its thrust, the geometric baseline, the interface every controller shares, and the
reference trajectories.

The light names (the controller interface) are imported at once; :class:`DEAController` and
:class:`GeometricController` on first use, since they bring in the model and its compiled law.
"""

from typing import Any

from offboard.control.interface import (
    Controller,
    ControlOutput,
    ModelPlant,
    Plant,
    Run,
    hover_output,
    simulate,
    step_metrics,
)

_LAZY = {
    "DEAController": "offboard.control.tracking",
    "DEAGains": "offboard.control.tracking",
    "GeometricController": "offboard.control.geometric",
    "GeometricGains": "offboard.control.geometric",
    "MassEstimator": "offboard.control.mass_estimate",
    "slung_load": "offboard.control.model",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:  # (PEP 562)
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "ControlOutput",
    "Controller",
    "DEAController",
    "DEAGains",
    "GeometricController",
    "GeometricGains",
    "MassEstimator",
    "ModelPlant",
    "Plant",
    "Run",
    "hover_output",
    "simulate",
    "slung_load",
    "step_metrics",
]
