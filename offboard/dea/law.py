"""A generated DEA law at run time: the compiled function and the layout of its output.

Kept free of sympy so that loading a cached law (the fast start) imports only numpy and
symengine; :mod:`offboard.dea.codegen` builds these objects.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np


def named_slices(sizes: Sequence[tuple[str, int]]) -> dict[str, slice]:
    """Lay quantities out one after the other in a flat array.

    Parameters
    ----------
    sizes : sequence of (str, int)
        Each quantity's name and size, in order.

    Returns
    -------
    dict of str to slice
        Each quantity's consecutive slice of the flat array, by name.
    """
    out, start = {}, 0
    for name, size in sizes:
        out[name] = slice(start, start + size)
        start += size
    return out


@dataclass(frozen=True)
class Layout:
    """Where each quantity sits in the flat output of a generated law.

    Attributes
    ----------
    relative_degree : tuple of int, length m
        The relative degrees r_i of the extended system.
    n_state : int
        Extended state dimension N (the original state and the compensator states).
    m : int
        Number of inputs and outputs.
    n_xi : int
        Number of compensator states xi.
    n_param : int
        Number of parameter inputs (after xbar and v_r).
    """

    relative_degree: tuple[int, ...]
    n_state: int
    m: int
    n_xi: int
    n_param: int = 0

    @property
    def n_inputs(self) -> int:
        """Length of the input [xbar, v_r, parameters]."""
        return self.n_state + self.m + self.n_param

    @property
    def n_lie(self) -> int:
        """Number of Lie derivatives (the z-tilde entries without integral states)."""
        return sum(self.relative_degree)

    @property
    def slices(self) -> dict[str, slice]:
        """Name -> slice of the flat output: lie, b, A, det, vbar, u, xi_dot."""
        return named_slices([("lie", self.n_lie), ("b", self.m), ("A", self.m * self.m), ("det", 1),
                             ("vbar", self.m), ("u", self.m), ("xi_dot", self.n_xi)])

    @property
    def size(self) -> int:
        """Length of the flat output."""
        return self.n_lie + 3 * self.m + self.m * self.m + 1 + self.n_xi


@dataclass
class LawOutput:
    """One evaluation of the generated law, split by quantity.

    Attributes
    ----------
    lie : ndarray, shape (sum r,)
        L_f^k h_i, k = 0..r_i - 1, output by output (z-tilde (3.12) without integral states).
    b : ndarray, shape (m,)
        L_f^{r_i} h_i (3.13).
    A : ndarray, shape (m, m)
        The decoupling matrix (3.13).
    det : float
        det A.
    vbar : ndarray, shape (m,)
        A^-1 (v_r - b), the inputs of the extended system.
    u : ndarray, shape (m,)
        The original inputs.
    xi_dot : ndarray, shape (n_xi,)
        The compensator derivatives.
    """

    lie: np.ndarray  # (sum r,)
    b: np.ndarray  # (m,)
    A: np.ndarray  # (m, m)
    det: float
    vbar: np.ndarray  # (m,)
    u: np.ndarray  # (m,)
    xi_dot: np.ndarray  # (n_xi,)

    @property
    def beta(self) -> np.ndarray:
        """-A^-1 b, shape (m,): the law is vbar = beta + alpha v_r (thesis 4.23a)."""
        return -np.linalg.solve(self.A, self.b)

    @property
    def alpha(self) -> np.ndarray:
        """A^-1, shape (m, m) (thesis 4.23b)."""
        return np.linalg.inv(self.A)


@dataclass
class GeneratedLaw:
    """A compiled DEA law; call :meth:`evaluate` (split output) or :meth:`into` (fast path).

    Built by :func:`offboard.dea.codegen.generate_law`; picklable (the Python backend is
    recompiled from its source on loading). A law of a system with symbolic parameters takes
    their values as inputs after [xbar, v_r]; :attr:`params` are the values used when none
    are given, and :meth:`bind` returns the same compiled law with other values.

    Attributes
    ----------
    layout : Layout
        Where each quantity sits in the flat output.
    state_names : tuple of str
        Names of the extended state's entries, in order.
    backend : str
        ``"llvm"`` or ``"python"``.
    key : str
        The cache key of the law.
    pivots : tuple of tuple of int
        The 1-based (i0, j0) of each DEA step.
    relative_degrees : tuple of tuple of int
        The relative degrees of the original system and after each step.
    path : str or None
        Where the law is cached on disk, if it is.
    param_names : tuple of str
        Names of the parameter inputs, in order (empty for a law without parameters).
    params : tuple of float
        Their values used by :meth:`into` and :meth:`evaluate` (see :meth:`bind`).
    """

    layout: Layout
    state_names: tuple[str, ...]
    backend: str
    key: str
    pivots: tuple[tuple[int, int], ...]
    relative_degrees: tuple[tuple[int, ...], ...]
    _fn: Any = field(repr=False)
    _source: str | None = field(default=None, repr=False)
    path: str | None = None
    param_names: tuple[str, ...] = ()
    params: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        """Allocate the input buffer and compile a Python-backend law from its source."""
        if len(self.params) != self.layout.n_param:
            raise ValueError(f"the law takes {self.layout.n_param} parameters "
                             f"({', '.join(self.param_names)}), got {len(self.params)}")
        self.params = tuple(float(v) for v in self.params)
        self._in = np.zeros(self.layout.n_inputs)
        self._in[self.layout.n_state + self.layout.m:] = self.params
        if self.backend == "python" and self._source is not None:
            scope: dict[str, Any] = {"math": math}
            exec(compile(self._source, f"<generated law {self.key}>", "exec"), scope)
            self._fn = scope["law"]

    def __getstate__(self) -> dict[str, Any]:
        """Return the picklable state (without the input buffer or a Python-backend function)."""
        state = self.__dict__.copy()
        state.pop("_in", None)
        if self.backend == "python":
            state["_fn"] = None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Restore from :meth:`__getstate__`, recompiling a Python-backend law."""
        self.__dict__.update(state)
        self.__post_init__()

    def bind(self, params: Sequence[float]) -> GeneratedLaw:
        """Return the same compiled law with other parameter values.

        Parameters
        ----------
        params : sequence of float, shape (n_param,)
            Values in the order of :attr:`param_names`.

        Returns
        -------
        GeneratedLaw
            A law sharing this one's compiled function, :attr:`params` replaced.

        Raises
        ------
        ValueError
            When the number of values is not the number of parameters.
        """
        return dataclasses.replace(self, params=tuple(params))

    def into(self, xbar: np.ndarray, v_r: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Evaluate the law into a preallocated flat array, at :attr:`params`.

        Parameters
        ----------
        xbar : ndarray, shape (N,)
            Extended state.
        v_r : ndarray, shape (m,)
            Desired v_r.
        out : ndarray, shape (layout.size,)
            Float64 buffer written in place.

        Returns
        -------
        ndarray, shape (layout.size,)
            ``out``.
        """
        n = self.layout.n_state
        self._in[:n] = xbar
        self._in[n:n + self.layout.m] = v_r
        return self.raw(self._in, out)

    def raw(self, inputs: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Evaluate the law by the fastest call; nothing is checked.

        Parameters
        ----------
        inputs : ndarray, shape (layout.n_inputs,)
            [xbar, v_r, parameters] as one contiguous float64 array.
        out : ndarray, shape (layout.size,)
            Float64 buffer written in place.

        Returns
        -------
        ndarray, shape (layout.size,)
            ``out``.
        """
        if self.backend == "llvm":
            self._fn.unsafe_real(inputs, out)
        else:
            out[:] = self._fn(*inputs.tolist())
        return out

    def batch(self, inputs: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Evaluate the law at many inputs in one call (the LLVM backend loops in compiled code).

        Parameters
        ----------
        inputs : ndarray, shape (N, layout.n_inputs)
            One row [xbar, v_r, parameters] per evaluation, float64, C-contiguous.
        out : ndarray, shape (N, layout.size), optional
            Float64 buffer written in place.

        Returns
        -------
        ndarray, shape (N, layout.size)
            The flat output of each row.
        """
        inputs = np.ascontiguousarray(inputs, dtype=float)
        if out is None:
            out = np.empty((inputs.shape[0], self.layout.size))
        if self.backend == "llvm":
            self._fn(inputs, out=out)
        else:
            for row, dest in zip(inputs, out, strict=True):
                dest[:] = self._fn(*row.tolist())
        return out

    def evaluate(self, xbar: Sequence[float], v_r: Sequence[float] | None = None,
                 params: Sequence[float] | None = None) -> LawOutput:
        """Evaluate every quantity of the law.

        Parameters
        ----------
        xbar : sequence of float, shape (N,)
            Extended state.
        v_r : sequence of float, shape (m,), optional
            Desired v_r; default 0.
        params : sequence of float, shape (n_param,), optional
            Parameter values; default :attr:`params`.

        Returns
        -------
        LawOutput
            The law's output, split by quantity.

        Raises
        ------
        ValueError
            When ``xbar``, ``v_r`` or ``params`` has the wrong shape.
        """
        xbar = np.asarray(xbar, dtype=float)
        if xbar.shape != (self.layout.n_state,):
            raise ValueError(f"xbar must have shape ({self.layout.n_state},), got {xbar.shape}")
        v = np.zeros(self.layout.m) if v_r is None else np.asarray(v_r, dtype=float)
        if v.shape != (self.layout.m,):
            raise ValueError(f"v_r must have shape ({self.layout.m},), got {v.shape}")
        p = np.asarray(self.params if params is None else params, dtype=float)
        if p.shape != (self.layout.n_param,):
            raise ValueError(f"params must have shape ({self.layout.n_param},), got {p.shape}")
        flat = self.raw(np.concatenate([xbar, v, p]), np.empty(self.layout.size))
        s = self.layout.slices
        m = self.layout.m
        return LawOutput(lie=flat[s["lie"]], b=flat[s["b"]], A=flat[s["A"]].reshape(m, m),
                         det=float(flat[s["det"]][0]), vbar=flat[s["vbar"]], u=flat[s["u"]],
                         xi_dot=flat[s["xi_dot"]])


@dataclass(frozen=True)
class StepLayout:
    """Inputs and outputs of a generated tracking step (see :class:`TrackingStep`).

    Inputs, in order: xbar (n_state), the reference y_d^(k) of each output for k = 0..r_i
    (output by output), the error integrals of the channels with ``integral`` (n_int), the gains
    (per channel: the integral gain first where there is one, then the gains of e_0..e_{r_i-1}),
    ``dt`` (the integration step of the error integrals, s), ``h`` (the step of the
    compensator states, s) and the parameter values (n_param). Outputs: u (m), xi after the
    step (n_xi), the integrals after the step (n_int), det A, and the ``n_monitor``
    expressions of the state asked to be evaluated with it (e.g. distances to the law's
    singular points).

    Attributes
    ----------
    relative_degree : tuple of int, length m
        The relative degrees r_i.
    integral : tuple of bool, length m
        Which outputs have an error integral.
    n_state : int
        Extended state dimension.
    m : int
        Number of inputs and outputs.
    n_xi : int
        Number of compensator states.
    n_monitor : int
        Number of monitor expressions.
    n_param : int
        Number of parameter inputs.
    """

    relative_degree: tuple[int, ...]
    integral: tuple[bool, ...]
    n_state: int
    m: int
    n_xi: int
    n_monitor: int = 0
    n_param: int = 0

    @property
    def n_int(self) -> int:
        """Number of error integrals."""
        return sum(self.integral)

    @property
    def n_ref(self) -> int:
        """Number of reference entries, sum(r_i + 1)."""
        return sum(r + 1 for r in self.relative_degree)

    @property
    def n_gains(self) -> int:
        """Number of gains, sum(r_i + integral_i)."""
        return sum(r + int(i) for r, i in zip(self.relative_degree, self.integral, strict=True))

    @property
    def inputs(self) -> dict[str, slice]:
        """Name -> slice of the input: xbar, ref, integral, gains, dt, h, params."""
        return named_slices([("xbar", self.n_state), ("ref", self.n_ref),
                             ("integral", self.n_int), ("gains", self.n_gains), ("dt", 1),
                             ("h", 1), ("params", self.n_param)])

    @property
    def n_out(self) -> int:
        """Number of outputs (the size of the buffer :meth:`TrackingStep.raw` writes)."""
        return self.outputs["monitor"].stop

    @property
    def outputs(self) -> dict[str, slice]:
        """Name -> slice of the output: u, xi, integral, det, monitor."""
        return named_slices([("u", self.m), ("xi", self.n_xi), ("integral", self.n_int), ("det", 1),
                             ("monitor", self.n_monitor)])


@dataclass
class TrackingStep:
    """One compiled step of the tracking loop around a DEA law (thesis 3.12-3.14).

    Errors z-tilde = Lie derivatives - reference, error integrals, v_r = y_d^(r) + K z-tilde,
    the law's u and xi_dot, and the compensator states after one step of Heun's rule with v_r
    held. Built by :func:`offboard.dea.codegen.generate_tracking_step`.

    Attributes
    ----------
    layout : StepLayout
        The step's inputs and outputs.
    key : str
        The cache key of the step.
    """

    layout: StepLayout
    key: str
    _fn: Any = field(repr=False)

    def raw(self, inputs: Any, out: Any) -> Any:
        """Evaluate the step; nothing is checked.

        Parameters
        ----------
        inputs : array.array or ndarray, shape (layout.inputs["params"].stop,)
            Contiguous float64 buffer laid out as :attr:`StepLayout.inputs`
            (``array.array("d")`` is the cheapest to call with).
        out : array.array or ndarray, shape (layout.n_out,)
            Contiguous float64 buffer written in place, laid out as
            :attr:`StepLayout.outputs`.

        Returns
        -------
        array.array or ndarray
            ``out``.
        """
        self._fn.unsafe_real(inputs, out)
        return out
