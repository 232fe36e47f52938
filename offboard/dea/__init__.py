"""The general DEA toolbox: algorithm, code generation, the law at run time, example systems.

The Dynamic Extension Algorithm, the code generation of its linearizing law, the generated law
at run time and textbook example systems; nothing in it is specific to the slung load.

Names are imported on first use, so that loading a cached law (:mod:`offboard.dea.law`) stays
free of sympy.

>>> from offboard.dea import dynamic_extension, generate_law
"""

from typing import Any

_HOMES = {
    "offboard.dea.algorithm": ("DEAError", "DEAResult", "DEAStep", "StepContext",
                               "dynamic_extension", "lie_derivative"),
    "offboard.dea.codegen": ("generate_law", "generate_tracking_step"),
    "offboard.dea.law": ("GeneratedLaw", "LawOutput", "Layout", "StepLayout", "TrackingStep"),
    "offboard.dea.systems": ("System", "system_from_file"),
}
_HOME_OF = {name: module for module, names in _HOMES.items() for name in names}


def __getattr__(name: str) -> Any:
    if name in _HOME_OF:
        import importlib

        return getattr(importlib.import_module(_HOME_OF[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = sorted(_HOME_OF)
