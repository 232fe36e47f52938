"""Link impairment: seeded loss, delay, jitter, duplication and reordering of datagrams.

``sls sim --impair SPEC`` impairs both directions of every link, ``--impair-up SPEC`` only what
the vehicle receives, ``--impair-down SPEC`` only what it sends (each replaces ``--impair`` for its
direction). SPEC is comma-separated ``key=value`` pairs (:func:`parse_spec`):

- ``loss=P``: a datagram is dropped with probability P;
- ``dup=P``: it arrives twice, the copy right after it;
- ``delay=S`` and ``jitter=S``: it is held for S + U(0, jitter) seconds of the simulator's clock
  (at most 10 s each); the order is kept (a datagram never overtakes an earlier one);
- ``reorder=P``: it is held back and delivered right after the next datagram of its kind (the
  same first message from the same component) in its direction, or :data:`REORDER_HOLD_S`
  later when none comes;
- ``seed=N``: the seed of the fates (default: ``--seed``).

**Fates are reproducible.** A datagram's fate is a hash of the seed, the link, the direction,
its first message (id and source component) and how many datagrams of that message went before
it in that direction. The same run gives the same fates, and a message sent at a wall-clock
moment (a client's 1 Hz heartbeat) shifts the fate of no other message.

**The clock.** In real time delays are wall-clock seconds. In lockstep they are simulated
seconds, counted on the ticks, which keeps a lockstep flight deterministic: what travels with the
clock — the tick messages in, the telemetry out — is delayed and reordered in simulated time;
what a client sends and awaits while the clock may stand still (commands and their answers,
parameters, heartbeats) takes no simulated time, so it sees loss and duplication but neither
delay nor reordering (a simulated-time hold on it would never end while the clock waits, and a
wall-clock one would land on a tick that depends on the machine's speed). A lockstep tick's
telemetry on a link travels as one unit (:meth:`ImpairedLink.begin_tick`). :class:`Impairment`
holds items; :class:`ImpairedLink` puts the two directions of one
:class:`~sim_bridge.link.Endpoint` around its socket.
"""

from __future__ import annotations

import heapq
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any

REORDER_HOLD_S = 0.1  # longest a reordered datagram waits for the next one (its clock)
MAX_DELAY_S = 10.0  # delay and jitter bound
_M64 = (1 << 64) - 1
_UNIT = 1.0 / (1 << 64)
_PROBABILITIES = ("loss", "dup", "reorder")
_MARKER_V2 = 0xFD
#: (message id << 8) | component of the lockstep sample: the payload tracker's ODOMETRY (a
#: lockstep tick's telemetry takes its kind)
SAMPLE_KEY = (331 << 8) | 197


def _mix(x: int) -> int:
    """SplitMix64's finalizer: a well-spread 64-bit hash of ``x``."""
    x = (x + 0x9E3779B97F4A7C15) & _M64
    x = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & _M64
    x = ((x ^ (x >> 27)) * 0x94D049BB133111EB) & _M64
    return x ^ (x >> 31)


@dataclass(frozen=True)
class ImpairSpec:
    """What one direction of a link does to datagrams (see the module docstring).

    Parameters
    ----------
    loss, dup, reorder : float
        Probabilities in [0, 1].
    delay, jitter : float
        Seconds of the simulator's clock, in [0, :data:`MAX_DELAY_S`].
    """

    loss: float = 0.0
    dup: float = 0.0
    reorder: float = 0.0
    delay: float = 0.0
    jitter: float = 0.0

    @property
    def active(self) -> bool:
        """It changes anything."""
        return any(getattr(self, f.name) > 0.0 for f in fields(self))


def parse_spec(text: str) -> tuple[ImpairSpec, int | None]:
    """An impairment SPEC of the command line.

    Parameters
    ----------
    text : str
        ``key=value`` pairs, comma-separated: loss, dup, reorder, delay, jitter, seed.

    Returns
    -------
    tuple of (ImpairSpec, int or None)
        The impairment, and its seed when SPEC names one.

    Raises
    ------
    ValueError
        An unknown key, a key given twice, a value that is not a number or out of range.
    """
    values: dict[str, float] = {}
    seed: int | None = None
    names = {f.name for f in fields(ImpairSpec)}
    for part in text.split(","):
        key, sep, raw = part.strip().partition("=")
        if not sep or not key:
            raise ValueError(f"expected key=value pairs, got {part.strip()!r}")
        if key in values or (key == "seed" and seed is not None):
            raise ValueError(f"{key} given twice")
        if key == "seed":
            try:
                seed = int(raw)
            except ValueError:
                raise ValueError(f"seed must be an integer, got {raw!r}") from None
            if not 0 <= seed < 1 << 64:
                raise ValueError(f"seed must be in 0..2**64-1, got {seed}")
            continue
        if key not in names:
            raise ValueError(f"unknown key {key!r} (loss, dup, reorder, delay, jitter, seed)")
        try:
            value = float(raw)
        except ValueError:
            raise ValueError(f"{key} must be a number, got {raw!r}") from None
        hi = 1.0 if key in _PROBABILITIES else MAX_DELAY_S
        if not (math.isfinite(value) and 0.0 <= value <= hi):
            raise ValueError(f"{key} must be in [0, {hi:g}], got {raw}")
        values[key] = value
    return ImpairSpec(**values), seed


class Impairment:
    """One direction of one link: draws each item's fate and holds it until it is due.

    Parameters
    ----------
    spec : ImpairSpec
        What happens to items.
    seed : int
        The fates' seed.
    stream : int
        Which link and direction (distinct streams get independent fates).

    Attributes
    ----------
    passed, dropped, duplicated, reordered : int
        Items let through (copies included), dropped, doubled and held back.
    """

    def __init__(self, spec: ImpairSpec, seed: int, stream: int) -> None:
        self.spec = spec
        self._base = _mix(_mix(seed & _M64) ^ stream)
        self._seen: dict[int, int] = {}
        # (due, order, item): timed items by due time; untimed ones (due -inf) leave first
        self._heap: list[tuple[float, int, Any]] = []
        self._order = 0
        self._last_due = -math.inf
        # reordered (timed) items waiting for the next one of their kind, by kind:
        # (item, copies, due, deadline)
        self._held: dict[int, tuple[Any, int, float, float]] = {}
        self.passed = self.dropped = self.duplicated = self.reordered = 0

    def _draws(self, key: int) -> tuple[float, float, float, float]:
        """The four uniform draws (loss, dup, reorder, jitter) of the next item of ``key``."""
        n = self._seen.get(key, 0)
        self._seen[key] = n + 1
        h = _mix(_mix(self._base ^ key) ^ n)
        a = _mix(h)
        b = _mix(a)
        c = _mix(b)
        return h * _UNIT, a * _UNIT, b * _UNIT, c * _UNIT

    def push(self, item: Any, key: int, now: float, timed: bool = True) -> None:
        """An item enters the link.

        Parameters
        ----------
        item : object
            What is carried (a datagram's bytes, or its decoded messages).
        key : int
            Its kind: ``(message id << 8) | source component`` of its first message. A
            reordered item waits for the next item of its kind.
        now : float
            The clock of timed items, s.
        timed : bool
            Delay, jitter and reordering apply (else it leaves at the next :meth:`pop_due`:
            only loss and duplication apply to what takes no time).
        """
        s = self.spec
        u_loss, u_dup, u_reorder, u_jitter = self._draws(key)
        if u_loss < s.loss:
            self.dropped += 1
            return
        copies = 1
        if u_dup < s.dup:
            copies = 2
            self.duplicated += 1
        due = None
        if timed:
            due = max(now + s.delay + s.jitter * u_jitter, self._last_due)
            self._last_due = due
        held = self._held.pop(key, None)
        if held is None and due is not None and u_reorder < s.reorder:
            self.reordered += 1
            self._held[key] = (item, copies, due, due + REORDER_HOLD_S)
            return
        self._enqueue(item, copies, due)
        if held is not None:  # the held one goes right after this one
            self._enqueue(*held[:3])

    def _enqueue(self, item: Any, copies: int, due: float | None) -> None:
        key = -math.inf if due is None else max(due, self._last_due)
        if due is not None:
            self._last_due = key
        for _ in range(copies):
            heapq.heappush(self._heap, (key, self._order, item))
            self._order += 1

    def pop_due(self, now: float, timed: bool = True,
                stop: Callable[[Any], bool] | None = None) -> list[Any]:
        """The items due at ``now``, in order.

        Parameters
        ----------
        now : float
            The clock of timed items, s.
        timed : bool
            Timed items too (else only the untimed ones).
        stop : callable, optional
            Called on each item taken; when it returns True no further item is taken (the
            rest stays, due, for the next call).

        Returns
        -------
        list
            Untimed items, then timed ones whose due time has come.
        """
        for kind, (_, _, _, deadline) in list(self._held.items()):
            if now >= deadline:  # no next item of its kind came in time
                self._enqueue(*self._held.pop(kind)[:3])
        heap = self._heap
        limit = now if timed else -math.inf
        out = []
        while heap and heap[0][0] <= limit:
            item = heapq.heappop(heap)[2]
            out.append(item)
            if stop is not None and stop(item):
                break
        self.passed += len(out)
        return out

    def next_due(self) -> float | None:
        """When something is next due.

        Returns
        -------
        float or None
            The earliest time a timed item is due or a held item's hold ends, s (-inf: an
            untimed item waits); None when nothing waits.
        """
        times = [self._heap[0][0]] if self._heap else []
        times += [h[3] for h in self._held.values()]
        return min(times) if times else None


def datagram_key(data: bytes) -> int:
    """The kind of a datagram for :meth:`Impairment.push`.

    Parameters
    ----------
    data : bytes
        The datagram.

    Returns
    -------
    int
        Its first MAVLink 2 frame's ``(message id << 8) | source component``, or -1 when it
        does not start with a MAVLink 2 frame.
    """
    if len(data) < 10 or data[0] != _MARKER_V2:
        return -1
    return ((data[7] | data[8] << 8 | data[9] << 16) << 8) | data[6]


def messages_key(msgs: list[Any]) -> int:
    """The kind of a datagram's decoded messages for :meth:`Impairment.push`.

    Parameters
    ----------
    msgs : list
        The decoded messages (not empty); the first one counts.

    Returns
    -------
    int
        ``(message id << 8) | source component``, as :func:`datagram_key`.
    """
    m = msgs[0]
    return (m.get_msgId() << 8) | m.get_srcComponent()


class ImpairedLink:
    """The impairments of both directions of one link, around its socket.

    Parameters
    ----------
    endpoint : Endpoint
        The link; every datagram it sends goes through the downlink impairment first.
    up, down : ImpairSpec
        What the vehicle receives, what it sends.
    seed : int
        The fates' seed.
    index : int
        The link's number (its fates are its own).

    Attributes
    ----------
    timed : bool
        Delay, jitter and reordering apply to what is sent now (the caller clears it while
        answering messages between lockstep ticks).
    ticks_out : int
        Lockstep: tick batches (:meth:`begin_tick`) newer than any before put on the socket.
    """

    def __init__(self, endpoint: Any, up: ImpairSpec, down: ImpairSpec, seed: int,
                 index: int) -> None:
        self.up = Impairment(up, seed, 2 * index)
        self.down = Impairment(down, seed, 2 * index + 1)
        self.timed = True
        self.ticks_out = 0
        self._newest_tick = -1
        self._batch: list[bytes] | None = None
        self._tick = 0
        self._clock: Callable[[], float] = time.monotonic
        self._send: Callable[[bytes], None] = endpoint.interpose(self._outgoing)

    def use_clock(self, clock: Callable[[], float]) -> None:
        """The clock of timed items (default: wall clock).

        Parameters
        ----------
        clock : callable
            Returns the time, s (lockstep: simulated time).
        """
        self._clock = clock

    def begin_tick(self, tick: int) -> None:
        """Lockstep: what is sent until :meth:`end_tick` is the telemetry of tick ``tick`` and
        travels as one unit, its datagrams sharing one fate (a client answering the vehicle's
        sample and one answering the load's see the same).

        Parameters
        ----------
        tick : int
            The tick's number (growing).
        """
        self._batch = []
        self._tick = tick

    def end_tick(self) -> bool:
        """Lockstep: the tick's telemetry enters the downlink impairment.

        Returns
        -------
        bool
            The tick sent any (so a client has something to wait for).
        """
        batch, self._batch = self._batch, None
        if not batch:
            return False
        key = SAMPLE_KEY if any(datagram_key(d) == SAMPLE_KEY for d in batch) else \
            datagram_key(batch[0])
        self.down.push((self._tick, tuple(batch)), key, self._clock(), True)
        return True

    def _outgoing(self, data: bytes) -> None:
        if self._batch is not None:
            self._batch.append(data)
        else:
            self.down.push(data, datagram_key(data), self._clock(), self.timed)

    def flush(self, timed: bool = True, one_tick: bool = False) -> None:
        """Put the datagrams due now on the socket.

        Parameters
        ----------
        timed : bool
            The timed ones due too (else only the untimed ones: lockstep between ticks).
        one_tick : bool
            Stop after the first tick batch newer than any sent before (lockstep: one per tick
            message, so that a client answers each tick message once).
        """
        send = self._send
        for item in self.down.pop_due(self._clock(), timed,
                                      self._fresh_tick if one_tick else None):
            if type(item) is bytes:
                send(item)
                continue
            for data in item[1]:
                send(data)
            if not one_tick:
                self._fresh_tick(item)

    def _fresh_tick(self, item: Any) -> bool:
        """``item`` is a tick batch newer than any sent before (counted)."""
        if type(item) is bytes or item[0] <= self._newest_tick:
            return False
        self._newest_tick = item[0]
        self.ticks_out += 1
        return True

    def arrive(self, msgs: list[Any], timed: bool) -> None:
        """A received datagram's messages enter the uplink impairment.

        Parameters
        ----------
        msgs : list
            Its decoded messages (not empty).
        timed : bool
            Delay and jitter apply.
        """
        self.up.push(msgs, messages_key(msgs), self._clock(), timed)

    def delivered(self) -> list[list[Any]]:
        """The received datagrams' messages due now, in order.

        Returns
        -------
        list of list
            Each datagram's decoded messages.
        """
        return self.up.pop_due(self._clock())

    def wake_at(self) -> float | None:
        """When the run loop must look again.

        Returns
        -------
        float or None
            The time, s of the wall clock (``time.monotonic``), or -inf: at once; None: no
            deadline of its own (with a simulated clock only untimed items, due at once, count).
        """
        times = []
        wall_clock = self._clock is time.monotonic
        for imp in (self.up, self.down):
            due = imp.next_due()
            if due is not None and (wall_clock or due == -math.inf):  # -inf: at once
                times.append(due)
        return min(times) if times else None

    def summary(self) -> str:
        """The counts of both directions, one line.

        Returns
        -------
        str
            Datagrams dropped, doubled and reordered per active direction ('' when neither is).
        """
        parts = []
        for name, imp in (("up", self.up), ("down", self.down)):
            if imp.spec.active:
                parts.append(f"{name} {imp.dropped} dropped, {imp.duplicated} doubled, "
                             f"{imp.reordered} reordered")
        return "; ".join(parts)
