"""Reference trajectories for the outputs y = [p1, p2, p3, psi] with analytic derivatives.

A trajectory is a callable ``traj(t) -> (4, 7)`` array: row i is output i (load position, m, NED;
yaw, rad), column k its k-th time derivative (k = 0..6; the DEA law needs y_d^(6)). It has an
attribute ``duration`` (s; ``math.inf`` for an endless one): when a run may stop, or the next
segment of a :func:`chain` starts. Outside [0, duration] the formula goes on: blends stay at
their end values, sinusoids keep running.

Everything here is closed-form: constants, sinusoids (d^k/dt^k sin(wt) = w^k sin(wt + k pi/2)),
a degree-13 polynomial blend whose derivatives 1..6 vanish at both ends, and products of the two
(Leibniz' rule) for a figure-8 that fades in from rest. :func:`chain` and :func:`shifted` compose
trajectories in time.

:func:`sample` evaluates a trajectory at many times in one pass (``traj.sample(ts) -> (N, 4,
7)``, which every trajectory here has; others are called time by time): what a control loop
that knows its sample times ahead uses, one numpy evaluation per block instead of one Python
evaluation per step.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from math import comb
from typing import Protocol

import numpy as np
from numpy.polynomial import polynomial as poly

ORDER = 6  # highest derivative provided
N_OUT = 4  # outputs: p1, p2, p3, psi


class Trajectory(Protocol):
    """What controllers take: ``traj(t)`` (4, 7) and ``traj.duration`` (s).

    Attributes
    ----------
    duration : float
        When a run may stop, or the next segment of a :func:`chain` starts, s (``math.inf``
        for an endless trajectory).
    """

    duration: float

    def __call__(self, t: float) -> np.ndarray:
        """Evaluate the reference at a time.

        Parameters
        ----------
        t : float
            Time, s (finite).

        Returns
        -------
        ndarray, shape (4, 7)
            Row i: output i (load position p1..p3, m, NED; yaw, rad); column k: its k-th
            time derivative.
        """
        ...


def _vector(name: str, value: Sequence[float] | np.ndarray, n: int) -> np.ndarray:
    a = np.asarray(value, dtype=float).ravel()
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be {n} finite numbers, got {value!r}")
    return a


def _scalar(name: str, value: float, *, positive: bool = False, nonneg: bool = False) -> float:
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if positive and v <= 0.0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    if nonneg and v < 0.0:
        raise ValueError(f"{name} must be >= 0, got {value!r}")
    return v


def _duration(value: float) -> float:
    return value if value == math.inf else _scalar("duration", value, positive=True)


def _time(t: float) -> float:
    t = float(t)
    if not math.isfinite(t):
        raise ValueError(f"trajectory time must be finite, got {t!r}")
    return t


def _times(ts: Sequence[float] | np.ndarray) -> np.ndarray:
    a = np.asarray(ts, dtype=float)
    if a.ndim != 1 or not np.all(np.isfinite(a)):
        raise ValueError("trajectory times must be a 1-D sequence of finite numbers")
    return a


def sample(traj: Trajectory, ts: Sequence[float] | np.ndarray) -> np.ndarray:
    """Evaluate a trajectory at many times.

    In one vectorized pass where ``traj`` has a ``sample`` method (every trajectory of this
    module), else time by time.

    Parameters
    ----------
    traj : Trajectory
        The trajectory.
    ts : sequence of float, shape (N,)
        Times, s (finite).

    Returns
    -------
    ndarray, shape (N, 4, 7)
        Entry n is ``traj(ts[n])``.

    Raises
    ------
    ValueError
        When ``ts`` is not a 1-D sequence of finite numbers.
    """
    ts = _times(ts)
    fn = getattr(traj, "sample", None)
    if fn is not None:
        return fn(ts)
    out = np.empty((ts.size, N_OUT, ORDER + 1))
    for n, t in enumerate(ts.tolist()):
        out[n] = traj(t)
    return out


# --------------------------------------------------------------------------- building blocks
def _blend_coefficients() -> list[np.ndarray]:
    """Power-series coefficients of sigma^(k)(s), k = 0..6, on s in [0, 1].

    sigma(s) = s^7 sum_{j=0}^{6} C(6 + j, j) (1 - s)^j: sigma(0) = 0, sigma(1) = 1 and
    sigma^(k)(0) = sigma^(k)(1) = 0 for k = 1..6 (the order-6 "smoothstep", degree 13).
    """
    c = np.zeros(1)
    for j in range(ORDER + 1):
        c = poly.polyadd(c, comb(ORDER + j, j) * poly.polypow([1.0, -1.0], j))
    sigma = poly.polymul(poly.polypow([0.0, 1.0], ORDER + 1), c)
    out = [sigma]
    for _ in range(ORDER):
        out.append(poly.polyder(out[-1]))
    return out


# row k: the power-series coefficients of sigma^(k), lowest power first (zero-padded)
_BLEND = np.array([np.pad(c, (0, 2 * ORDER + 2 - len(c))) for c in _blend_coefficients()])
_POWERS = np.arange(_BLEND.shape[1])
_ORDERS = np.arange(ORDER + 1)
_REST = (0.0,) * ORDER


def _blend_values(t: float, duration: float) -> list[float]:
    """sigma(t / T) and its time derivatives (7 floats): 0 before 0, 1 after T."""
    s = t / duration
    if s >= 1.0:
        return [1.0, *_REST]
    if not s > 0.0:
        return [0.0, *_REST]
    return (_scaled_blend(duration) @ s**_POWERS).tolist()


@lru_cache(maxsize=64)
def _scaled_blend(duration: float) -> np.ndarray:
    """Row k: the coefficients of d^k/dt^k sigma(t / T) in powers of t / T (T = ``duration``)."""
    return _BLEND * (duration ** -_ORDERS.astype(float))[:, None]


def _blend_block(ts: np.ndarray, duration: float) -> np.ndarray:
    """:func:`_blend_values` at each time of ``ts`` (N,): (N, 7)."""
    s = ts / duration
    out = (_scaled_blend(duration) @ (np.clip(s, 0.0, 1.0)[None, :] ** _POWERS[:, None])).T
    out[s >= 1.0] = (1.0, *_REST)
    out[~(s > 0.0)] = 0.0
    return out


def blend(t: float, duration: float) -> np.ndarray:
    """Evaluate the degree-13 blend sigma(t / T) and its time derivatives.

    Parameters
    ----------
    t : float
        Time, s.
    duration : float
        The blend's duration T, s (> 0).

    Returns
    -------
    ndarray, shape (7,)
        d^k/dt^k sigma(t / T), k = 0..6: 0 before 0, 1 after T, C^6 everywhere.
    """
    return np.array(_blend_values(t, duration))


def _sine(t: float, omega: float) -> list[float]:
    """sin(omega t) and its time derivatives (7 floats): omega^k sin(omega t + k pi/2)."""
    s, c = math.sin(omega * t), math.cos(omega * t)
    w2 = omega * omega
    w3, w4 = w2 * omega, w2 * w2
    return [s, omega * c, -w2 * s, -w3 * c, w4 * s, w4 * omega * c, -w4 * w2 * s]


def _sine_block(ts: np.ndarray, omega: float) -> np.ndarray:
    """:func:`_sine` at each time of ``ts`` (N,): (N, 7)."""
    s, c = np.sin(omega * ts), np.cos(omega * ts)
    w = omega ** np.arange(ORDER + 1, dtype=float)
    return np.stack([s, c, -s, -c, s, c, -s], axis=1) * w


# Leibniz' rule (a b)^(k) = sum_m C(k, m) a^(k-m) b^(m): the binomials, and which derivative of
# a each (k, m) takes (index ORDER + 1: a zero, for m > k)
_BINOMIAL = np.array([[comb(k, m) for m in range(ORDER + 1)] for k in range(ORDER + 1)], float)
_SHIFT = np.array([[k - m if m <= k else ORDER + 1 for m in range(ORDER + 1)]
                   for k in range(ORDER + 1)])


def _leibniz_matrix(a: list[float]) -> np.ndarray:
    """Return P (7, 7) with (a b)^(k) = sum_m P[k, m] b^(m).

    Multiplying by ``a`` (7 derivatives) as a linear map on the derivatives of b.
    """
    return _BINOMIAL * np.array([*a, 0.0])[_SHIFT]


def _leibniz_block(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Return the derivatives (N, 7) of the products of ``a`` and ``b`` (N, 7 derivatives each)."""
    padded = np.concatenate([a, np.zeros((a.shape[0], 1))], axis=1)[:, _SHIFT]  # (N, 7, 7)
    return np.einsum("km,nkm,nm->nk", _BINOMIAL, padded, b)


# --------------------------------------------------------------------------- trajectories
class _Evaluated:
    """What every trajectory here shares: ``traj(t)`` and ``traj.sample(ts)``, the times checked.

    A subclass gives ``_at(t)`` (4, 7) and ``_block(ts)`` (N, 4, 7) for times already checked
    finite.
    """

    def __call__(self, t: float) -> np.ndarray:
        """Evaluate at a time.

        Parameters
        ----------
        t : float
            Time, s (finite).

        Returns
        -------
        ndarray, shape (4, 7)
            Outputs x derivative orders 0..6 (see :meth:`Trajectory.__call__`).
        """
        return self._at(_time(t))

    def sample(self, ts: np.ndarray) -> np.ndarray:
        """Evaluate at many times in one vectorized pass.

        Parameters
        ----------
        ts : ndarray, shape (N,)
            Times, s (finite).

        Returns
        -------
        ndarray, shape (N, 4, 7)
            Entry n is ``self(ts[n])``.
        """
        return self._block(_times(ts))


@dataclass(frozen=True)
class Hold(_Evaluated):
    """A constant output; all derivatives 0 (see :func:`hold`).

    Attributes
    ----------
    position : tuple of float, shape (3,)
        Load position, m, NED.
    yaw : float
        Heading, rad.
    duration : float
        s.
    """

    position: tuple[float, float, float]
    yaw: float = 0.0
    duration: float = math.inf

    def _at(self, t: float) -> np.ndarray:
        """The value (4, 7) at a time ``t`` already checked finite."""
        out = np.zeros((N_OUT, ORDER + 1))
        out[:3, 0] = self.position
        out[3, 0] = self.yaw
        return out

    def _block(self, ts: np.ndarray) -> np.ndarray:
        """The values (N, 4, 7) at times ``ts`` (N,) already checked finite."""
        out = np.zeros((ts.size, N_OUT, ORDER + 1))
        out[:, :3, 0] = self.position
        out[:, 3, 0] = self.yaw
        return out


def hold(position: Sequence[float] | np.ndarray, yaw: float = 0.0,
         duration: float = math.inf) -> Hold:  # fmt: skip
    """Hold the load at a position with a heading.

    Parameters
    ----------
    position : sequence of float, shape (3,)
        Load position, m, NED.
    yaw : float
        Heading, rad.
    duration : float
        s; default endless.

    Returns
    -------
    Hold
        The trajectory.

    Raises
    ------
    ValueError
        For a non-finite value or a duration that is not > 0.
    """
    p = _vector("position", position, 3)
    return Hold((float(p[0]), float(p[1]), float(p[2])), _scalar("yaw", yaw), _duration(duration))


def setpoint(position: Sequence[float] | np.ndarray, yaw: float = 0.0,
             duration: float = math.inf) -> Hold:  # fmt: skip
    """Command a step to a position and heading.

    The same value as :func:`hold`; the name says that the target is meant to differ from where
    the load is, so the controller sees a step (the thesis' stabilization cases, y_d = 0 from an
    offset). Use :func:`point_to_point` for a smooth transfer instead.

    Parameters
    ----------
    position, yaw, duration
        As for :func:`hold`: the target load position (3,), m, NED; the target heading, rad;
        how long, s.

    Returns
    -------
    Hold
        The trajectory (errors as :func:`hold` raises them).
    """
    return hold(position, yaw, duration)


@dataclass(frozen=True)
class PointToPoint(_Evaluated):
    """Smooth transfer along the degree-13 blend: derivatives 1..6 vanish at both ends.

    See :func:`point_to_point`.

    Attributes
    ----------
    start, end : ndarray, shape (4,)
        Load position (m, NED) and yaw (rad) at the start and at the end.
    duration : float
        s.
    """

    start: np.ndarray
    end: np.ndarray
    duration: float
    _ends: tuple[tuple[float, float], ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        """Precompute each output's (start, end - start)."""
        ends = tuple((float(a), float(b) - float(a)) for a, b in zip(self.start, self.end,
                                                                      strict=True))
        object.__setattr__(self, "_ends", ends)

    def _at(self, t: float) -> np.ndarray:
        """The value (4, 7) at a time ``t`` already checked finite."""
        s0, *ds = _blend_values(t, self.duration)
        flat = []
        for a, d in self._ends:
            flat.append(a + d * s0)
            flat += [d * v for v in ds]
        return np.array(flat).reshape(N_OUT, ORDER + 1)

    def _block(self, ts: np.ndarray) -> np.ndarray:
        """The values (N, 4, 7) at times ``ts`` (N,) already checked finite."""
        sigma = _blend_block(ts, self.duration)  # (N, 7)
        a, d = np.array(self._ends).T  # (4,) starts and differences
        out = d[None, :, None] * sigma[:, None, :]
        out[:, :, 0] += a
        return out


def point_to_point(start: Sequence[float] | np.ndarray, end: Sequence[float] | np.ndarray,
                   duration: float, yaw0: float = 0.0, yaw1: float = 0.0) -> PointToPoint:
    """Transfer the load from rest to rest between two positions.

    Parameters
    ----------
    start, end : sequence of float, shape (3,)
        Load positions, m, NED.
    duration : float
        s (> 0).
    yaw0, yaw1 : float
        Heading at the start and at the end, rad.

    Returns
    -------
    PointToPoint
        The trajectory; before 0 it stays at ``start``, after ``duration`` at ``end``.

    Raises
    ------
    ValueError
        For a non-finite value or a duration that is not > 0.
    """
    a = np.append(_vector("start", start, 3), _scalar("yaw0", yaw0))
    b = np.append(_vector("end", end, 3), _scalar("yaw1", yaw1))
    return PointToPoint(a, b, _scalar("duration", duration, positive=True))


@dataclass(frozen=True)
class Figure8(_Evaluated):
    """Load on p_i = c_i + a_i r(t) sin(k_i 2 pi t / T), k = (1, 2, 1); yaw = psi0 + rate t.

    See :func:`figure8`.

    Attributes
    ----------
    center : ndarray, shape (3,)
        c, m, NED.
    amplitude : ndarray, shape (3,)
        a, m.
    period : float
        T, s.
    yaw : float
        psi0, rad.
    yaw_rate : float
        rad/s.
    ramp : float
        s: when > 0 the amplitude fades in along the blend r(t) over that time, so the curve
        starts at rest at the centre with all derivatives zero (chainable after a rest-to-rest
        transfer); r = 1 otherwise.
    duration : float
        s.
    """

    center: np.ndarray
    amplitude: np.ndarray
    period: float
    yaw: float
    yaw_rate: float
    ramp: float
    duration: float

    _axes: tuple[tuple[float, float, float], ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        """Precompute each axis' (centre, amplitude, angular frequency)."""
        w = 2.0 * math.pi / self.period
        axes = tuple((float(c), float(a), k * w) for c, a, k in zip(self.center, self.amplitude,
                                                                    (1, 2, 1), strict=True))
        object.__setattr__(self, "_axes", axes)

    def _at(self, t: float) -> np.ndarray:
        """The value (4, 7) at a time ``t`` already checked finite."""
        faded = self.ramp > 0.0 and t < self.ramp  # fading in (or not yet started)
        r = _leibniz_matrix(_blend_values(t, self.ramp)) if faded else None
        waves: dict[float, list[float]] = {}  # n1 and n3 share their frequency
        flat = []
        for c, a, omega in self._axes:
            wave = waves.get(omega)
            if wave is None:
                wave = _sine(t, omega)
                waves[omega] = wave = (r @ wave).tolist() if faded else wave
            row = [a * v for v in wave]
            row[0] += c
            flat += row
        flat += (self.yaw + self.yaw_rate * t, self.yaw_rate, *_REST[1:])
        return np.array(flat).reshape(N_OUT, ORDER + 1)

    def _block(self, ts: np.ndarray) -> np.ndarray:
        """The values (N, 4, 7) at times ``ts`` (N,) already checked finite."""
        out = np.zeros((ts.size, N_OUT, ORDER + 1))
        faded = (ts < self.ramp) if self.ramp > 0.0 else np.zeros(ts.size, bool)
        r = _blend_block(ts[faded], self.ramp) if faded.any() else None
        waves: dict[float, np.ndarray] = {}
        for i, (c, a, omega) in enumerate(self._axes):
            wave = waves.get(omega)
            if wave is None:
                wave = _sine_block(ts, omega)
                if r is not None:
                    wave[faded] = _leibniz_block(r, wave[faded])
                waves[omega] = wave
            out[:, i] = a * wave
            out[:, i, 0] += c
        out[:, 3, 0] = self.yaw + self.yaw_rate * ts
        out[:, 3, 1] = self.yaw_rate
        return out


THESIS_CENTER = (1.0, 0.0, -3.0)
THESIS_AMPLITUDE = (-1.5, 0.75, 2.0)
THESIS_PERIOD = 8.0


def figure8(center: Sequence[float] | np.ndarray = THESIS_CENTER,
            amplitude: Sequence[float] | np.ndarray = THESIS_AMPLITUDE,
            period: float = THESIS_PERIOD, yaw: float = 0.0, *, yaw_rate: float = 0.0,
            ramp: float = 0.0, duration: float = math.inf) -> Figure8:  # fmt: skip
    """Fly the thesis' (3.19) curve shape around a centre.

    The defaults are the curve of (3.19) with constant yaw.

    Parameters
    ----------
    center : sequence of float, shape (3,)
        m, NED.
    amplitude : sequence of float, shape (3,)
        Half-widths along n1, n2 (which runs at twice the frequency, making the figure 8) and
        n3, m.
    period : float
        Period of the slow axes, s (> 0).
    yaw : float
        Heading, rad, constant unless ``yaw_rate``.
    yaw_rate : float
        rad/s.
    ramp : float
        Fades the motion in from rest over this time, s (>= 0; see :class:`Figure8`).
    duration : float
        s; default endless.

    Returns
    -------
    Figure8
        The trajectory.

    Raises
    ------
    ValueError
        For a non-finite value, a period or duration that is not > 0, or a negative ramp.

    Examples
    --------
    >>> traj = figure8()
    >>> traj(0.0).shape  # outputs x derivative orders 0..6
    (4, 7)
    >>> traj(2.0)[:, 0].round(3)  # a quarter period in: p (m, NED) and yaw (rad)
    array([-0.5,  0. , -1. ,  0. ])
    """
    return Figure8(
        _vector("center", center, 3), _vector("amplitude", amplitude, 3),
        _scalar("period", period, positive=True), _scalar("yaw", yaw),
        _scalar("yaw_rate", yaw_rate), _scalar("ramp", ramp, nonneg=True),
        _duration(duration),
    )  # fmt: skip


def thesis_tracking() -> Figure8:
    """Return the thesis' tracking reference (3.19).

    [-1.5 sin(pi t/4) + 1, 0.75 sin(pi t/2), 2 sin(pi t/4) - 3, 0.01 t].

    Returns
    -------
    Figure8
        The trajectory, endless.
    """
    return figure8(yaw_rate=0.01)


# --------------------------------------------------------------------------- composition
@dataclass(frozen=True)
class Shifted(_Evaluated):
    """``traj`` started at time ``t0``: value traj(t - t0); duration t0 + traj.duration.

    Attributes
    ----------
    traj : Trajectory
        The trajectory delayed.
    t0 : float
        Delay, s.
    duration : float
        t0 + traj.duration, s.
    """

    traj: Trajectory
    t0: float
    duration: float = field(init=False)

    def __post_init__(self) -> None:
        """Set ``duration`` = t0 + traj.duration."""
        object.__setattr__(self, "duration", self.t0 + self.traj.duration)

    def _at(self, t: float) -> np.ndarray:
        """The value (4, 7) at a time ``t`` already checked finite."""
        return self.traj(t - self.t0)

    def _block(self, ts: np.ndarray) -> np.ndarray:
        """The values (N, 4, 7) at times ``ts`` (N,) already checked finite."""
        return sample(self.traj, ts - self.t0)


def shifted(traj: Trajectory, t0: float) -> Shifted:
    """Delay a trajectory.

    Parameters
    ----------
    traj : Trajectory
        The trajectory.
    t0 : float
        Delay, s (negative to advance it).

    Returns
    -------
    Shifted
        The delayed trajectory.
    """
    return Shifted(traj, _scalar("t0", t0))


@dataclass(frozen=True)
class Chain(_Evaluated):
    """Segments run one after the other, each in its own time from 0 (see :func:`chain`).

    Attributes
    ----------
    segments : tuple of Trajectory
        The segments.
    starts : tuple of float
        Start time of each segment, s.
    duration : float
        Sum of the segments' durations, s.
    """

    segments: tuple[Trajectory, ...]
    starts: tuple[float, ...]
    duration: float

    def _at(self, t: float) -> np.ndarray:
        """The value (4, 7) at a time ``t`` already checked finite."""
        i = max(0, bisect_right(self.starts, t) - 1)
        return self.segments[i](t - self.starts[i])

    def _block(self, ts: np.ndarray) -> np.ndarray:
        """The values (N, 4, 7) at times ``ts`` (N,) already checked finite."""
        out = np.empty((ts.size, N_OUT, ORDER + 1))
        which = np.maximum(np.searchsorted(self.starts, ts, side="right") - 1, 0)
        for i in np.unique(which).tolist():
            at = which == i
            out[at] = sample(self.segments[i], ts[at] - self.starts[i])
        return out


JOINT_TOLERANCE = 1e-6


def chain(segments: Sequence[Trajectory], *, continuous: bool = True) -> Chain:
    """Run trajectories in sequence.

    Parameters
    ----------
    segments : sequence of Trajectory
        Every one but the last needs a finite duration > 0.
    continuous : bool
        Each joint must match in all 7 columns (to 1e-6 relative to the larger magnitude, at
        least 1e-6 absolute); pass False to allow deliberate steps.

    Returns
    -------
    Chain
        The sequence; its duration is the sum of the segments'.

    Raises
    ------
    ValueError
        For no segments, a segment without a finite duration > 0 before the last, or (with
        ``continuous``) a joint that does not match, named in the message.

    Examples
    --------
    >>> go = point_to_point((0.0, 0.0, 0.0), (1.0, 0.0, -2.0), duration=4.0)
    >>> loop = figure8(center=(1.0, 0.0, -2.0), ramp=4.0, duration=16.0)
    >>> traj = chain([go, loop])
    >>> traj(2.0)[:3, 0]  # halfway through the transfer, m
    array([ 0.5,  0. , -1. ])
    >>> traj.duration, traj(4.0)[:3, 0]
    (20.0, array([ 1.,  0., -2.]))
    >>> sample(traj, [0.0, 2.0, 4.0]).shape
    (3, 4, 7)
    """
    segs = tuple(segments)
    if not segs:
        raise ValueError("chain needs at least one segment")
    starts = [0.0]
    for i, s in enumerate(segs[:-1]):
        d = float(s.duration)
        if not (math.isfinite(d) and d > 0.0):
            raise ValueError(f"segment {i} must have a finite duration > 0 to be followed, got {d}")
        if continuous:
            a, b = s(d), segs[i + 1](0.0)
            tol = JOINT_TOLERANCE * np.maximum(1.0, np.maximum(abs(a), abs(b)))
            if np.any(abs(a - b) > tol):
                r, k = np.unravel_index(int(np.argmax(abs(a - b) - tol)), a.shape)
                raise ValueError(f"segments {i} and {i + 1} do not join: output {r}, derivative "
                                 f"{k}: {a[r, k]:.6g} vs {b[r, k]:.6g}")  # fmt: skip
        starts.append(starts[-1] + d)
    return Chain(segs, tuple(starts), starts[-1] + float(segs[-1].duration))
