"""Lockstep polling: wait for a datagram by polling, not sleeping, for a short while.

A lockstep peer on another core answers within tens of microseconds, sooner than the scheduler
wakes a sleeping process, so each side polls for up to :data:`LOCKSTEP_SPIN_S` before it sleeps.
Every :data:`SPIN_YIELD_EVERY` polls it looks at the clock and calls ``sched_yield``, so that two
processes the scheduler put on one core still take turns.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from typing import Any

LOCKSTEP_SPIN_S = 0.002  # wall s of polling before sleeping (lockstep, two or more cores)
SPIN_YIELD_EVERY = 16  # polls between looks at the clock and sched_yield (about 25 us)


def lockstep_spin(lockstep: bool) -> float:
    """Return how long to poll before sleeping.

    Parameters
    ----------
    lockstep : bool
        Whether the peer runs in lockstep with this process.

    Returns
    -------
    float
        :data:`LOCKSTEP_SPIN_S` (s) in lockstep on a machine with two or more cores for this
        process, else 0 (polling would only take the peer's core).
    """
    return LOCKSTEP_SPIN_S if lockstep and len(os.sched_getaffinity(0)) >= 2 else 0.0


def spin(poll: Callable[[int], list[Any]], spin_s: float) -> list[Any]:
    """Poll without sleeping for up to ``spin_s`` wall seconds.

    Parameters
    ----------
    poll : callable
        Called as ``poll(0)``: a :class:`select.poll` object's ``poll`` method.
    spin_s : float
        Wall time to keep polling, s.

    Returns
    -------
    list
        The first non-empty answer of ``poll(0)``, or ``[]`` when none came in time.
    """
    clock = time.perf_counter
    end = clock() + spin_s
    n = 0
    while True:
        events = poll(0)
        if events:
            return events
        n += 1
        if n == SPIN_YIELD_EVERY:
            if clock() >= end:
                return []
            os.sched_yield()  # returns at once unless a peer waits for this core
            n = 0


def wait_events(poll: Callable[[float], list[Any]], spin_s: float,
                timeout: float) -> list[Any]:
    """Wait for events: poll without sleeping for up to ``spin_s`` (:func:`spin`), then sleep in
    ``poll`` for the rest of ``timeout``.

    Parameters
    ----------
    poll : callable
        A :class:`select.poll` object's ``poll`` method (its argument in ms).
    spin_s : float
        Wall time to poll without sleeping first, s (0: sleep at once).
    timeout : float
        Wall time to wait in all, s.

    Returns
    -------
    list
        The ``(fd, event)`` pairs ``poll`` answered; ``[]`` when none came in time.
    """
    if spin_s > 0.0 and timeout > 0.0:
        events = spin(poll, min(spin_s, timeout))
        if events:
            return events
        timeout -= spin_s
    return poll(max(0.0, timeout) * 1e3)
