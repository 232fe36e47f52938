"""The differential conformance suite's targets: every flow runs unchanged against the emulator
(``sls sim --instance N``, real time: MAVSDK clients are wall-clock) and against a real PX4 SITL
with its built-in simulator (``run.sh sih N``), the latter skipped with one line when no PX4 SITL
build is at ``../shared/px4-sitl`` or ``$SLS_PX4_SITL``. ``SLS_CONFORMANCE_TARGETS`` (comma
separated) picks the targets; instances are taken from 90..99 (``SLS_CONFORMANCE_INSTANCE`` moves
the start). Each flow records its outcomes; the session ends with a table of them per target.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from .targets import TARGETS, Vehicle, px4_missing, start, stop

#: flow -> target -> outcome, as the flows recorded them
OUTCOMES: dict[str, dict[str, str]] = {}
_CHOSEN = tuple(t for t in os.environ.get("SLS_CONFORMANCE_TARGETS", ",".join(TARGETS)).split(",")
                if t)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Every conformance flow is bounded in time by its own waits; pytest's limit is the last
    resort. Each flow starts a vehicle process (the emulator or PX4), so all are ``slow``."""
    for item in items:
        if "conformance" in item.nodeid:
            item.add_marker(pytest.mark.timeout(240))
            item.add_marker(pytest.mark.slow)


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "emulator_options(*opts): extra ``sls sim`` options of a "
                            "flow's emulator ({tmp} is the flow's temporary folder)")


@pytest.fixture(params=TARGETS)
def vehicle(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Vehicle]:
    """A freshly started vehicle of the target (landed, disarmed), stopped after the flow. A
    flow's ``emulator_options`` marker adds ``sls sim`` options."""
    target = request.param
    if target not in _CHOSEN:
        pytest.skip(f"target {target} not in SLS_CONFORMANCE_TARGETS")
    if target == "px4" and (why := px4_missing()) is not None:
        pytest.skip(why)
    marker = request.node.get_closest_marker("emulator_options")
    options = [] if marker is None or target != "emulator" else \
        [o.format(tmp=tmp_path) for o in marker.args]
    v = start(target, tmp_path, *options)
    try:
        yield v
    finally:
        stop(v)


@pytest.fixture
def record(vehicle: Vehicle) -> Callable[[str, str], None]:
    """``record(flow, outcome)``: note what a flow did on this target, for the session's
    table."""
    def rec(flow: str, outcome: str) -> None:
        OUTCOMES.setdefault(flow, {})[vehicle.target] = outcome
    return rec


def pytest_terminal_summary(terminalreporter) -> None:
    """The outcomes of the flows, one line per flow and target."""
    if not OUTCOMES:
        return
    terminalreporter.section("conformance outcomes")
    for flow, by_target in OUTCOMES.items():
        for target in TARGETS:
            if target in by_target:
                terminalreporter.write_line(f"{flow} [{target}]: {by_target[target]}")
