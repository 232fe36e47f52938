"""MAVSDK-Python's gRPC API (the 3.x API, with its bundled ``mavsdk_server``), by whichever name it
is installed: ``mavsdk_grpc`` (its name from 4.0 on, the test extra's ``mavsdk-grpc``; the native
``mavsdk`` 4.x is installed beside it) or ``mavsdk`` below 4. :func:`require` skips the calling
test module, with one line, when neither is there."""

from __future__ import annotations

import importlib
import warnings
from types import ModuleType

import pytest

# mavsdk 3.x prints a notice on import that its name moves to mavsdk-grpc from version 4 on
warnings.filterwarnings("ignore", message=".*renamed to 'mavsdk-grpc'", category=FutureWarning)

PLUGINS = ("action", "failure", "geofence", "log_files", "mission", "offboard", "param",
           "telemetry")


class Api:
    """The package and its plugin modules.

    Parameters
    ----------
    package : module
        ``mavsdk_grpc`` or ``mavsdk`` (< 4).
    """

    def __init__(self, package: ModuleType) -> None:
        self.package = package
        self.System = package.System
        for name in PLUGINS:
            setattr(self, name, importlib.import_module(f"{package.__name__}.{name}"))


def find() -> Api | None:
    """The gRPC API installed, or None (the native ``mavsdk`` 4.x is not it)."""
    for name in ("mavsdk_grpc", "mavsdk"):
        try:
            importlib.import_module(f"{name}.action")  # 4.x's mavsdk refuses this import
            return Api(importlib.import_module(name))
        except ImportError:
            continue
    return None


def require() -> Api:
    """The gRPC API; the calling test module is skipped when it is not installed."""
    api = find()
    if api is None:
        pytest.skip("MAVSDK-Python's gRPC API is not installed (mavsdk-grpc or mavsdk<4)",
                    allow_module_level=True)
    return api
