"""What every controller shares: its output type, its interface, and a closed-loop simulation.

A controller is built with the vehicle's :class:`~airframe.Body`, a trajectory (see
:mod:`offboard.control.trajectory`) and a rate; ``reset(t, x)`` starts it at a thesis state ``x``
(16,), and ``ctrl(t, x)`` returns a :class:`ControlOutput`. :func:`simulate` closes the loop around
any plant with the thesis-state interface (``set_thesis_state``, ``thesis_state``, ``step(dt,
wrench=u)``), e.g. :class:`ModelPlant` here or the independent simulator's plant.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from airframe import Body

_FLOAT64 = np.dtype(np.float64)  # numpy's one native float64 dtype (identity is the cheap test)


@dataclass(slots=True)
class ControlOutput:
    """One control decision.

    Parameters
    ----------
    u : array_like, shape (4,)
        [ubar (N, thrust along -body z), tau1, tau2, tau3 (N m, FRD)], always finite (given as
        any sequence of 4 numbers, kept as a float64 array).
    degraded : bool
        The law had to fall back (near a singular point, saturation, invalid input).
    status : str
        "" or a short reason.

    Raises
    ------
    ValueError
        When ``u`` is not finite.
    """

    u: np.ndarray
    degraded: bool = False
    status: str = ""

    def __post_init__(self) -> None:
        u = self.u
        if type(u) is list and len(u) == 4:  # a controller's own floats: one conversion
            values = u
            u = np.array(u, dtype=float)
        else:
            if type(u) is not np.ndarray or u.dtype is not _FLOAT64 or u.shape != (4,):
                u = np.array(u, dtype=float).reshape(4)
            values = u.tolist()
        if not all(map(math.isfinite, values)):
            raise ValueError(f"control output must be finite, got {u}")
        self.u = u


def hover_output(body: Body, status: str) -> ControlOutput:
    """Return the trim input (ubar = (m_q + m_p) g, tau = 0), flagged degraded.

    Parameters
    ----------
    body : airframe.Body
        Parameters.
    status : str
        The reason for the fallback.

    Returns
    -------
    ControlOutput
        The trim input with ``degraded`` True.
    """
    return ControlOutput(np.array([(body.m_q + body.m_p) * body.g, 0.0, 0.0, 0.0]), True, status)


class Controller(Protocol):
    """The interface shared by the DEA and the geometric controllers.

    Attributes
    ----------
    rate_hz : float
        The rate the controller is called at, Hz.
    """

    rate_hz: float

    def reset(self, t: float, x: np.ndarray) -> None:
        """Start at a time and state.

        Parameters
        ----------
        t : float
            Time, s.
        x : ndarray, shape (16,)
            Thesis state.
        """
        ...

    def __call__(self, t: float, x: np.ndarray) -> ControlOutput:
        """Compute the command for a measured state.

        Parameters
        ----------
        t : float
            Time, s.
        x : ndarray, shape (16,)
            Thesis state.

        Returns
        -------
        ControlOutput
            [ubar (N), tau (N m)], always finite.
        """
        ...


class Plant(Protocol):
    """A simulated vehicle in thesis coordinates."""

    def set_thesis_state(self, x: np.ndarray) -> None:
        """Set the state.

        Parameters
        ----------
        x : ndarray, shape (16,)
            Thesis state.
        """
        ...

    def thesis_state(self) -> np.ndarray:
        """Return the state.

        Returns
        -------
        ndarray, shape (16,)
            Thesis state.
        """
        ...

    def step(self, dt: float, *, wrench: np.ndarray) -> None:
        """Advance the state with the input held.

        Parameters
        ----------
        dt : float
            Time to advance, s.
        wrench : ndarray, shape (4,)
            Input [ubar (N), tau (N m)].
        """
        ...


class ModelPlant:
    """``offboard.control.model``'s SLS (2.17) integrated with fixed-step RK4.

    The controller's own model as a plant: for fast gain studies; the independent simulator
    (``sim_bridge``) is the plant to trust for results.

    Parameters
    ----------
    body : airframe.Body, optional
        Parameters; default thesis Table 3.1.
    substep : float
        The largest RK4 step, s.
    """

    def __init__(self, body: Body | None = None, substep: float = 0.002) -> None:
        from offboard.control.model import slung_load

        self._model = slung_load(body)
        self._h = float(substep)
        self._x = np.zeros(16)

    def set_thesis_state(self, x: np.ndarray) -> None:
        """Set the state.

        Parameters
        ----------
        x : ndarray, shape (16,)
            Thesis state.
        """
        self._x = np.array(x, dtype=float).reshape(16)

    def thesis_state(self) -> np.ndarray:
        """Return a copy of the state.

        Returns
        -------
        ndarray, shape (16,)
            Thesis state.
        """
        return self._x.copy()

    def step(self, dt: float, *, wrench: np.ndarray) -> None:
        """Advance the state with the input held.

        Parameters
        ----------
        dt : float
            Time to advance, s (split into equal RK4 steps of at most ``substep``).
        wrench : ndarray, shape (4,)
            Input [ubar (N), tau (N m)].
        """
        f = self._model.xdot
        n = max(1, int(np.ceil(dt / self._h - 1e-9)))
        h = dt / n
        x = self._x
        for _ in range(n):
            k1 = f(x, wrench)
            k2 = f(x + h / 2 * k1, wrench)
            k3 = f(x + h / 2 * k2, wrench)
            k4 = f(x + h * k3, wrench)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        self._x = x


@dataclass(frozen=True)
class Run:
    """A closed-loop run sampled at the control rate.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Times, s.
    x : ndarray, shape (N, 16)
        Thesis states.
    u : ndarray, shape (N, 4)
        Inputs applied from t[i] on, [ubar (N), tau (N m)].
    degraded : ndarray, shape (N,)
        The controller's degraded flags.
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    degraded: np.ndarray


def simulate(controller: Controller, plant: Plant, x0: np.ndarray, duration: float) -> Run:
    """Run a controller on a plant in closed loop.

    The controller is called every 1 / rate_hz s and its input held in between (zero-order
    hold).

    Parameters
    ----------
    controller : Controller
        The controller; reset at t = 0.
    plant : Plant
        The plant.
    x0 : ndarray, shape (16,)
        Initial thesis state.
    duration : float
        Simulated time, s.

    Returns
    -------
    Run
        The run, sampled at the control rate.

    Raises
    ------
    ValueError
        If the plant state stops being finite.
    """
    dt = 1.0 / controller.rate_hz
    n = int(round(duration / dt))
    plant.set_thesis_state(np.asarray(x0, dtype=float))
    ts, xs, us, flags = [], [], [], []
    controller.reset(0.0, plant.thesis_state())
    for i in range(n + 1):
        t = i * dt
        x = plant.thesis_state()
        if not np.all(np.isfinite(x)):
            raise ValueError(f"plant state is not finite at t = {t:.3f} s")
        out = controller(t, x)
        ts.append(t)
        xs.append(x)
        us.append(out.u)
        flags.append(out.degraded)
        if i < n:
            plant.step(dt, wrench=out.u)
    return Run(np.array(ts), np.array(xs), np.array(us), np.array(flags))


def step_metrics(t: np.ndarray, e: np.ndarray, band: float = 0.1) -> tuple[float, float]:
    """Measure the settling time and overshoot of an error signal decaying to 0.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Times, s.
    e : ndarray, shape (N,)
        The error signal.
    band : float
        Settling band, a fraction of |e(0)|.

    Returns
    -------
    settling : float
        The last time |e| is outside ``band`` |e(0)|, s.
    overshoot : float
        The largest excursion to the other side of 0, relative to |e(0)|.
    """
    e0 = float(e[0])
    if e0 == 0.0:
        return 0.0, 0.0
    outside = np.nonzero(np.abs(e) > band * abs(e0))[0]
    settle = float(t[outside[-1] + 1]) if outside.size and outside[-1] + 1 < t.size else (
        float(t[-1]) if outside.size else 0.0)
    overshoot = max(0.0, float(np.max(-e * np.sign(e0)))) / abs(e0)
    return settle, overshoot
