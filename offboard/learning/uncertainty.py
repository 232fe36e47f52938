"""Model uncertainty as data: how the nominal vehicle (the controller's model) is wrong, and
the constant disturbance force on the vehicle it does not know of.

``{"m_q": 0.8}`` means nominal m_q = 0.8 x true m_q (the thesis' case, §4.3.2); a pair
``{"m_q": (0.7, 0.9)}`` draws the factor uniformly per episode (domain randomization). Names:
m_q, m_p, L, J1, J2, J3, g, and J for all three inertias; a parameter not named has factor 1
(the nominal is exact there). A disturbance ``[1, -1.5, -1]`` is that force d_q on the vehicle
(N, NED, the thesis' Fig. 4.13); a pair of such vectors (low, high) draws it per episode.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from offboard.control.model import PARAM_NAMES

Spec = Mapping[str, float | tuple[float, float]]


@dataclass(frozen=True)
class _Ranges:
    """Per-component ranges [low, high]; a draw takes each component uniformly in its range.

    Attributes
    ----------
    low, high : tuple of float
        Bounds of each component (equal for a fixed value).
    """

    low: tuple[float, ...]
    high: tuple[float, ...]

    @property
    def fixed(self) -> bool:
        """No component is drawn (every one is a number)."""
        return self.low == self.high

    def draw(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """Draw the values of ``n`` episodes, each component uniformly in its range.

        Parameters
        ----------
        rng : numpy.random.Generator
            The generator (not used when :attr:`fixed`).
        n : int
            How many.

        Returns
        -------
        ndarray, shape (n, k)
            One row per episode; k components (:attr:`low`'s length).
        """
        low, high = np.array(self.low), np.array(self.high)
        if self.fixed:
            return np.broadcast_to(low, (n, low.size)).copy()
        return low + (high - low) * rng.random((n, low.size))


@dataclass(frozen=True)
class Uncertainty(_Ranges):
    """Per-parameter ranges of the factor nominal / true; :meth:`draw` gives (n, 7) factors.

    Attributes
    ----------
    low, high : tuple of float, length 7
        Bounds of the factor of each parameter of
        :data:`~offboard.control.model.PARAM_NAMES` (equal for a fixed factor).
    """


def _factor(name: str, value: float) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"uncertainty of {name}: {value!r} is not a number") from None
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError(f"uncertainty of {name}: the factor nominal/true must be > 0, got {v}")
    return v


def parse_uncertainty(spec: Spec | Uncertainty | None) -> Uncertainty:
    """Read an uncertainty specification.

    Parameters
    ----------
    spec : dict or Uncertainty or None
        {name: factor or (low, high)}; None: the exact model.

    Returns
    -------
    Uncertainty
        The ranges.

    Raises
    ------
    ValueError
        For an unknown name, a factor that is not a positive number, or low > high.

    Examples
    --------
    >>> parse_uncertainty({"m_q": 0.8}).low
    (0.8, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0)
    >>> parse_uncertainty({"J": (0.5, 1.5)}).high[3:6]
    (1.5, 1.5, 1.5)
    """
    if isinstance(spec, Uncertainty):
        return spec
    low = dict.fromkeys(PARAM_NAMES, 1.0)
    high = dict(low)
    if spec is None:
        spec = {}
    if not isinstance(spec, Mapping):
        raise ValueError(f"uncertainty must be a dict {{name: factor or (low, high)}}, "
                         f"got {spec!r}")
    for name, value in spec.items():
        names = ("J1", "J2", "J3") if name == "J" else (name,)
        if names[0] not in low:
            raise ValueError(f"uncertainty: unknown parameter {name!r} (known: "
                             f"{', '.join(PARAM_NAMES)}, J)")
        if isinstance(value, tuple | list):
            if len(value) != 2:
                raise ValueError(f"uncertainty of {name}: a range is (low, high), got {value!r}")
            lo, hi = _factor(name, value[0]), _factor(name, value[1])
            if lo > hi:
                raise ValueError(f"uncertainty of {name}: low {lo} > high {hi}")
        else:
            lo = hi = _factor(name, value)
        for n in names:
            low[n], high[n] = lo, hi
    return Uncertainty(tuple(low[n] for n in PARAM_NAMES), tuple(high[n] for n in PARAM_NAMES))


@dataclass(frozen=True)
class Disturbance(_Ranges):
    """The constant disturbance force d_q on the vehicle (N, NED), fixed or drawn per episode;
    :meth:`draw` gives (n, 3) forces, N.

    Attributes
    ----------
    low, high : tuple of float, length 3
        Bounds of each component, N (equal for a fixed force).
    """


def parse_disturbance(spec: object) -> Disturbance:
    """Read a disturbance specification.

    Parameters
    ----------
    spec : None, sequence of 3 floats, pair of them, or Disturbance
        None: no force; ``[1, -1.5, -1]``: that force (N, NED; the thesis' Fig. 4.13);
        ``([-1, -1, -1], [1, 1, 1])``: each component drawn uniformly per episode.

    Returns
    -------
    Disturbance
        The ranges.

    Raises
    ------
    ValueError
        For anything else, a component that is not finite, or low > high.

    Examples
    --------
    >>> parse_disturbance([1, -1.5, -1]).high
    (1.0, -1.5, -1.0)
    """
    if isinstance(spec, Disturbance):
        return spec
    if spec is None:
        return Disturbance((0.0,) * 3, (0.0,) * 3)
    try:
        d = np.array(spec, dtype=float)
    except (TypeError, ValueError):
        d = np.empty(0)
    if d.shape == (3,):
        d = np.stack([d, d])
    if d.shape != (2, 3) or not np.all(np.isfinite(d)):
        raise ValueError(f"disturbance must be 3 finite numbers (N, NED) or a pair (low, high) "
                         f"of them, got {spec!r}")
    if np.any(d[0] > d[1]):
        raise ValueError(f"disturbance: low {d[0].tolist()} > high {d[1].tolist()}")
    return Disturbance(tuple(d[0].tolist()), tuple(d[1].tolist()))


__all__ = ["Disturbance", "Uncertainty", "parse_disturbance", "parse_uncertainty"]
