"""The Dynamic Extension Algorithm (DEA, thesis section 3.2) for square control-affine systems.

Given  x_dot = f(x) + g(x) u,  y = h(x)  with m inputs and m outputs, the DEA adds one
integrator (controller state xi_i) in front of one input per step until the decoupling matrix
A(x) (3.2) has rank m at [x0, 0]; the extended system then has a well-defined vector relative
degree and can be linearized by static feedback.

Every zero/non-zero and rank decision is made numerically at x0 and at random points near it,
never by simplifying large symbolic trees. Symbolic work runs on symengine (fast
differentiation of expression DAGs); results are exposed as sympy matrices.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
import symengine as se
import sympy as sp

ZERO = se.Integer(0)
# Entries of the extended drift are put through sympy.cancel when no larger than this (characters
# of their printed form); cancel removes the common factors that extension divides in (e.g. the
# thrust direction in the slung-load system) and keeps later Lie derivatives small.
_CANCEL_LIMIT = 4000


class DEAError(ValueError):
    """The DEA cannot finish: singular x0, no admissible pivot, or the step limit was reached.

    Parameters
    ----------
    message : str
        What went wrong, in one line.
    result : DEAResult, optional
        The partial result (the steps done so far) where there is one; kept as ``result``.
    """

    def __init__(self, message: str, result: DEAResult | None = None) -> None:
        super().__init__(message)
        self.result = result


@dataclass
class StepContext:
    """What a user-supplied k or s function sees at a DEA step.

    Attributes
    ----------
    step : int
        The step, 1-based.
    x : list of sympy.Symbol
        The current extended state (N entries).
    f : sympy.Matrix, shape (N, 1)
        The current drift.
    g : sympy.Matrix, shape (N, m)
        The current input fields.
    h : sympy.Matrix, shape (m, 1)
        The outputs.
    relative_degree : list of int
        The relative degrees before this step.
    pivot : tuple of int
        The 1-based (i0, j0) chosen for this step.
    """

    step: int
    x: list[sp.Symbol]
    f: sp.Matrix
    g: sp.Matrix
    h: sp.Matrix
    relative_degree: list[int]
    pivot: tuple[int, int]

    def lie_f(self, expr: sp.Expr, times: int = 1) -> sp.Expr:
        """Compute the Lie derivative L_f^times expr along the current drift.

        Parameters
        ----------
        expr : sympy.Expr
            An expression in :attr:`x`.
        times : int
            How often to differentiate.

        Returns
        -------
        sympy.Expr
            L_f^times expr.
        """
        e = se.sympify(expr)
        fs = [se.sympify(v) for v in self.f]
        xs = [se.sympify(v) for v in self.x]
        for _ in range(times):
            e = lie_derivative(e, fs, xs)
        return sp.sympify(e)


KSpec = sp.Expr | float | Callable[[StepContext], Any] | None


@dataclass
class DEAStep:
    """One line of the DEA report (thesis Fig. 3.7); step 0 is the original system.

    Attributes
    ----------
    step : int
        The step (0: the original system).
    added_state : sympy.Symbol or None
        The compensator state xi this step added (None at step 0).
    decoupling : symengine.DenseMatrix, shape (m, m)
        The decoupling matrix A(x) (3.2) of the system at this step.
    decoupling_x0 : ndarray, shape (m, m)
        A at [x0, 0].
    rank : int
        The rank of A at [x0, 0].
    relative_degree : list of int
        The relative degrees r_i at this step.
    pivot : tuple of int or None
        The 1-based (i0, j0) chosen for the next step, None when done.
    """

    step: int
    added_state: sp.Symbol | None
    decoupling: se.DenseMatrix
    decoupling_x0: np.ndarray
    rank: int
    relative_degree: list[int]
    pivot: tuple[int, int] | None  # 1-based (i0, j0) chosen for the next step, None when done


@dataclass
class DEAResult:
    """Outcome of :func:`dynamic_extension`.

    The sympy forms of the extended fields are the properties :attr:`f` (N x 1), :attr:`g`
    (N x m), :attr:`h` and :attr:`A` (the final decoupling matrix); the ``*_se`` fields hold the
    symengine forms code generation uses.

    Attributes
    ----------
    steps : int
        Number of extension steps.
    relative_degrees : list of list of int
        The original system's indices first, then one entry per step.
    pivots : list of tuple of int
        The 1-based (i0, j0) of each step.
    x : list of sympy.Symbol
        The extended state [x, xi_1..xi_steps] (N entries).
    xi : list of sympy.Symbol
        The compensator states xi_1..xi_steps.
    x0 : ndarray, shape (N,)
        The point of the decisions, [x0, 0].
    history : list of DEAStep
        The report, one entry per step from step 0.
    n, m : int
        Original state dimension and number of inputs (= outputs).
    converged : bool
        Whether the final decoupling matrix has rank m at x0.
    f_se, g_se, h_se : list
        Extended drift, input fields (rows) and outputs, symengine.
    lie_se : list of list
        ``lie_se[i][k]`` = L_f^k h_i, k = 0..r_i, symengine.
    A_se : list of list
        Final decoupling matrix, symengine.
    input_map : list of tuple
        Per step, (j0, coefficient, pivot entry, pivot row, xi) to undo the extension (3.5).
    params : list of sympy.Symbol
        The parameters left symbolic (``params=`` of :func:`dynamic_extension`), in order.
    param_values : tuple of float
        Their values at which the decisions were made.
    """

    steps: int
    relative_degrees: list[list[int]]
    pivots: list[tuple[int, int]]
    x: list[sp.Symbol]
    xi: list[sp.Symbol]
    x0: np.ndarray
    history: list[DEAStep]
    n: int
    m: int
    converged: bool
    # symengine forms, used by code generation
    f_se: list[Any] = field(repr=False)
    g_se: list[list[Any]] = field(repr=False)
    h_se: list[Any] = field(repr=False)
    lie_se: list[list[Any]] = field(repr=False)  # lie_se[i][k] = L_f^k h_i, k = 0..r_i
    A_se: list[list[Any]] = field(repr=False)
    input_map: list[tuple[int, Any, Any, list[Any], Any]] = field(repr=False)
    params: list[sp.Symbol] = field(default_factory=list)
    param_values: tuple[float, ...] = ()

    def to_sympy(self, expr: Any) -> sp.Expr:
        """Convert a symengine expression to sympy, in this result's own state symbols.

        Parameters
        ----------
        expr : symengine.Basic
            An expression in the extended state.

        Returns
        -------
        sympy.Expr
            The same expression in the symbols of :attr:`x`.
        """
        names = {sp.Symbol(str(s)): s for s in [*self.x, *self.params]}
        return sp.sympify(expr).xreplace(names)

    @cached_property
    def f(self) -> sp.Matrix:
        """Extended drift as a sympy column."""
        return sp.Matrix([self.to_sympy(e) for e in self.f_se])

    @cached_property
    def g(self) -> sp.Matrix:
        """Extended input fields as a sympy matrix, one column per input."""
        return sp.Matrix([[self.to_sympy(e) for e in row] for row in self.g_se])

    @cached_property
    def h(self) -> sp.Matrix:
        """Outputs as a sympy column."""
        return sp.Matrix([self.to_sympy(e) for e in self.h_se])

    @cached_property
    def A(self) -> sp.Matrix:
        """Final decoupling matrix (3.2) of the extended system."""
        return sp.Matrix([[self.to_sympy(e) for e in row] for row in self.A_se])

    @property
    def relative_degree(self) -> list[int]:
        """Vector relative degree of the final system."""
        return self.relative_degrees[-1]

    @property
    def full_state_linearizable(self) -> bool:
        """True when sum(r) equals the extended state dimension (no zero dynamics)."""
        return self.converged and sum(self.relative_degree) == len(self.x)


def lie_derivative(expr: Any, field_: Sequence[Any], x: Sequence[Any]) -> Any:
    """Compute the Lie derivative L_field expr = d expr/dx . field.

    Parameters
    ----------
    expr : symengine.Basic
        The expression.
    field_ : sequence of symengine.Basic, length n
        The vector field.
    x : sequence of symengine.Symbol, length n
        The state.

    Returns
    -------
    symengine.Basic
        L_field expr.
    """
    total = ZERO
    for xi, fi in zip(x, field_):
        if fi != 0:
            d = se.diff(expr, xi)
            if d != 0:
                total = total + d * fi
    return total


def _as_point(x: list[sp.Symbol], x0: Mapping[Any, float] | Sequence[float]) -> np.ndarray:
    if isinstance(x0, Mapping):
        by_name = {str(k): v for k, v in x0.items()}
        missing = [str(s) for s in x if str(s) not in by_name]
        if missing:
            raise ValueError(f"x0 is missing a value for {', '.join(missing)}")
        extra = sorted(set(by_name) - {str(s) for s in x})
        if extra:
            raise ValueError(f"x0 names symbols that are not states: {', '.join(extra)}")
        values = [by_name[str(s)] for s in x]
    else:
        values = list(x0)
        if len(values) != len(x):
            raise ValueError(f"x0 has {len(values)} entries, the state has {len(x)}")
    try:
        point = np.array([float(v) for v in values])
    except (TypeError, ValueError) as exc:
        raise ValueError(f"x0 must be numeric ({exc})") from None
    bad = [str(s) for s, v in zip(x, point) if not math.isfinite(v)]
    if bad:
        raise ValueError(f"x0 is not finite for {', '.join(bad)}")
    return point


def _validate(f: Any, g: Any, h: Any, x: Sequence[Any], params: Sequence[sp.Symbol] = ()
              ) -> tuple[sp.Matrix, sp.Matrix, sp.Matrix, list[sp.Symbol]]:
    try:
        f, g, h = sp.Matrix(f), sp.Matrix(g), sp.Matrix(h)
    except (TypeError, ValueError, sp.SympifyError) as exc:
        raise ValueError(f"f, g and h must be sympy matrices ({exc})") from None
    xs = [sp.sympify(s) for s in x]
    if not all(isinstance(s, sp.Symbol) for s in xs):
        raise ValueError("x must be a list of sympy symbols")
    if len(set(xs)) != len(xs):
        raise ValueError("x has repeated symbols")
    n = len(xs)
    if f.shape != (n, 1):
        raise ValueError(f"f must be {n}x1 (one entry per state), got {f.shape[0]}x{f.shape[1]}")
    if g.shape[0] != n:
        raise ValueError(f"g must have {n} rows (one per state), got {g.shape[0]}")
    m = g.shape[1]
    if h.shape[1] != 1:
        raise ValueError(f"h must be a column, got {h.shape[0]}x{h.shape[1]}")
    if h.shape[0] != m:
        raise ValueError(f"non-square system: {m} inputs (columns of g) but {h.shape[0]} outputs")
    if m == 0:
        raise ValueError("the system has no inputs")
    free = (f.free_symbols | g.free_symbols | h.free_symbols) - set(xs) - set(params)
    if free:
        names = ", ".join(sorted(str(s) for s in free))
        raise ValueError(f"f, g, h contain symbols that are not states: {names} "
                         "(substitute parameter values first, or name them in params)")
    return f, g, h, xs


class _Evaluator:
    """Numeric evaluation of symengine expressions at x0 and at fixed random points near it."""

    def __init__(self, x: list[Any], x0: np.ndarray, rng: np.random.Generator,
                 n_near: int = 8, radius: float = 0.1,
                 fixed: Sequence[tuple[Any, float]] = ()) -> None:
        self.x = list(x)
        self._fixed = [se.sympify(p) for p, _ in fixed]  # parameters, at their values
        self._fixed_values = np.array([v for _, v in fixed], dtype=float)
        self.points = [x0] + [x0 + rng.uniform(-radius, radius, x0.size) for _ in range(n_near)]

    def extend(self, symbol: Any, rng: np.random.Generator, radius: float = 0.1) -> None:
        """Add a state (a new xi, 0 at x0, random near it)."""
        self.x.append(symbol)
        self.points = [np.append(self.points[0], 0.0)] + [
            np.append(p, rng.uniform(-radius, radius)) for p in self.points[1:]]

    def values(self, exprs: list[Any]) -> np.ndarray:
        """Array (points, len(exprs)); entries that are exactly zero symbolically stay 0."""
        out = np.zeros((len(self.points), len(exprs)))
        live = [i for i, e in enumerate(exprs) if e != 0]
        if not live:
            return out
        fn = se.Lambdify(self.x + self._fixed, [exprs[i] for i in live], backend="lambda",
                         cse=True)
        for k, p in enumerate(self.points):
            with np.errstate(all="ignore"):
                out[k, live] = np.asarray(fn(np.append(p, self._fixed_values)),
                                          dtype=float).ravel()
        return out


def _tol(values: np.ndarray) -> float:
    finite = values[np.isfinite(values)]
    scale = float(np.max(np.abs(finite))) if finite.size else 1.0
    return 1e-9 * max(1.0, scale)


def _relative_degrees(evaluator: _Evaluator, f: list[Any], g: list[list[Any]], h: list[Any],
                      x: list[Any]) -> tuple[list[int], list[list[Any]], list[list[Any]]]:
    """r_i, the Lie derivatives L_f^k h_i (k = 0..r_i) and the decoupling matrix rows."""
    m = len(h)
    n = len(x)
    cols = [[g[q][j] for q in range(n)] for j in range(m)]
    degrees, lies, rows = [], [], []
    for i, hi in enumerate(h):
        chain = [hi]
        for k in range(n + 1):
            row = [lie_derivative(chain[-1], cols[j], x) for j in range(m)]
            vals = evaluator.values(row)
            if np.any(np.abs(vals[np.isfinite(vals)]) > _tol(vals)):
                degrees.append(k + 1)
                chain.append(lie_derivative(chain[-1], f, x))
                lies.append(chain)
                rows.append(row)
                break
            chain.append(lie_derivative(chain[-1], f, x))
        else:
            raise ValueError(f"output {i + 1} is not affected by any input near x0 "
                             f"(no input appears in its first {n + 1} derivatives)")
    return degrees, lies, rows


def _choose_pivot(A_vals: np.ndarray, m: int) -> tuple[int, int] | str:
    """(i0, j0) 0-based by the rule of section 3.2, or the reason why none exists."""
    A0 = A_vals[0].reshape(m, m)
    near = A_vals[1:].reshape(-1, m, m)
    tol0 = _tol(A0)
    rank0 = np.linalg.matrix_rank(A0, tol=tol0)
    generic = max(np.linalg.matrix_rank(a, tol=_tol(a)) for a in near)
    if generic > rank0:
        return (f"the decoupling matrix has rank {rank0} at x0 but rank {generic} near it: "
                "x0 is a singular point, choose another x0")
    independent: list[int] = []
    for i in range(m):
        if np.linalg.matrix_rank(A0[independent + [i]], tol=tol0) > len(independent):
            independent.append(i)
    dependent = [i for i in range(m) if i not in independent]
    involved: set[int] = set()
    for j in dependent:
        for a in near:
            c, *_ = np.linalg.lstsq(a[independent].T, a[j], rcond=None)
            involved |= {independent[k] for k, ck in enumerate(c) if abs(ck) > 1e-9}
    for i0 in independent:
        if i0 not in involved:
            continue
        for j0 in range(m):
            if abs(A0[i0, j0]) > tol0:
                return i0, j0
    return ("no admissible pivot: every row that a dependent row needs has a zero at x0 "
            "in every input (singular at x0)")


def _as_params(params: Mapping[Any, float] | None, f: Any, g: Any, h: Any
               ) -> list[tuple[sp.Symbol, float]]:
    """The parameters as (symbol of f, g, h, value) pairs, in the given order."""
    if not params:
        return []
    free = set()
    for m in (f, g, h):
        with contextlib.suppress(TypeError, ValueError, sp.SympifyError):  # _validate says why
            free |= sp.Matrix(m).free_symbols
    by_name = {str(s): s for s in free}
    pairs = []
    for key, value in params.items():
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"parameter {key} must be a number, got {value!r}") from None
        if not math.isfinite(v):
            raise ValueError(f"parameter {key} is not finite")
        pairs.append((by_name.get(str(key), sp.Symbol(str(key), real=True)), v))
    return pairs


def _spec(spec: Sequence[KSpec] | Mapping[int, KSpec] | None, step: int) -> KSpec:
    if spec is None:
        return None
    if isinstance(spec, Mapping):
        return spec.get(step)
    return spec[step - 1] if step - 1 < len(spec) else None


def _resolve(spec: KSpec, ctx: StepContext) -> Any | None:
    if spec is None:
        return None
    value = spec(ctx) if callable(spec) else spec
    try:
        return se.sympify(sp.sympify(value))
    except (sp.SympifyError, TypeError) as exc:
        raise ValueError(f"step {ctx.step}: k/s must be an expression ({exc})") from None


def _cancel(e: Any) -> Any:
    if e == 0 or len(str(e)) > _CANCEL_LIMIT:
        return e
    return se.sympify(sp.cancel(sp.sympify(e)))


def dynamic_extension(
    f: sp.Matrix,
    g: sp.Matrix,
    h: sp.Matrix,
    x: Sequence[sp.Symbol],
    x0: Mapping[Any, float] | Sequence[float],
    k: Sequence[KSpec] | Mapping[int, KSpec] | None = None,
    s: Sequence[KSpec] | Mapping[int, KSpec] | None = None,
    max_steps: int = 10,
    *,
    seed: int = 0,
    params: Mapping[Any, float] | None = None,
) -> DEAResult:
    """Run the DEA on x_dot = f + g u, y = h about x0.

    Parameters
    ----------
    f : sympy.Matrix, shape (n, 1)
        Drift, in the states ``x`` only (substitute parameter values first).
    g : sympy.Matrix, shape (n, m)
        Input fields, one column per input.
    h : sympy.Matrix, shape (m, 1)
        Outputs (as many as inputs).
    x : sequence of sympy.Symbol, length n
        The states.
    x0 : dict or sequence of float
        The point of the decisions: {symbol or name: value} or n values.
    k, s : sequence or dict, optional
        The functions k^(i), s^(i) of (3.5) per step: a sequence indexed from step 1, or a dict
        {step: spec}. A spec is an expression in the current extended state, a number, a
        callable taking a :class:`StepContext`, or None for the thesis rule (3.7):
        k = -L_f^{r_i0} h_i0, s = 1.
    max_steps : int
        The most extension steps.
    seed : int
        Seed of the random points near x0 at which zero/rank decisions are also checked.
    params : dict, optional
        Symbols of f, g, h that are parameters, not states ({symbol or name: value}): they stay
        symbols in the result (a generated law takes them as inputs), and every numeric
        decision is made at these values.

    Returns
    -------
    DEAResult
        The extended system and its report.

    Raises
    ------
    ValueError
        For malformed input (shapes, symbols that are neither states nor parameters, x0 or a
        parameter not finite, x0 outside the model's domain).
    DEAError
        When x0 is singular, no pivot exists, or ``max_steps`` is reached.

    Examples
    --------
    >>> from offboard.dea.systems import isidori_5_4_1
    >>> s = isidori_5_4_1()
    >>> result = dynamic_extension(s.f, s.g, s.h, s.x, s.x0)
    >>> result.steps, result.pivots, result.relative_degrees
    (1, [(1, 1)], [[1, 1], [2, 2]])
    >>> result.x
    [x1, x2, x3, x4, xi1]
    """
    fixed = _as_params(params, f, g, h)
    f, g, h, xs = _validate(f, g, h, x, [p for p, _ in fixed])
    both = sorted(str(p) for p, _ in fixed if p in set(xs))
    if both:
        raise ValueError(f"{', '.join(both)}: named both as a state and as a parameter")
    point = _as_point(xs, x0)
    if not isinstance(max_steps, int) or max_steps < 0:
        raise ValueError(f"max_steps must be a non-negative integer, got {max_steps!r}")
    n, m = len(xs), g.shape[1]
    X = [se.sympify(v) for v in xs]
    F = [se.sympify(e) for e in f]
    G = [[se.sympify(g[i, j]) for j in range(m)] for i in range(n)]
    H = [se.sympify(e) for e in h]
    rng = np.random.default_rng(seed)
    ev = _Evaluator(X, point, rng, fixed=fixed)
    at_x0 = ev.values(F + [e for row in G for e in row] + H)[0]
    if not np.all(np.isfinite(at_x0)):
        raise ValueError("f, g or h is not finite at x0: x0 is outside the model's domain")

    history: list[DEAStep] = []
    degrees: list[list[int]] = []
    pivots: list[tuple[int, int]] = []
    xi_syms: list[sp.Symbol] = []
    input_map: list[tuple[int, Any, Any, list[Any], Any]] = []
    step = 0
    while True:
        r, lies, rows = _relative_degrees(ev, F, G, H, X)
        degrees.append(r)
        A_vals = ev.values([e for row in rows for e in row])
        A0 = A_vals[0].reshape(m, m)
        rank = int(np.linalg.matrix_rank(A0, tol=_tol(A0)))
        entry = DEAStep(step=step, added_state=xi_syms[-1] if xi_syms else None,
                        decoupling=se.DenseMatrix(rows), decoupling_x0=A0, rank=rank,
                        relative_degree=r, pivot=None)
        history.append(entry)

        def result(converged: bool, step: int = step, F: list = F, G: list = G,
                   lies: list = lies, rows: list = rows) -> DEAResult:
            return DEAResult(
                steps=step, relative_degrees=degrees, pivots=pivots, x=list(xs) + xi_syms,
                xi=list(xi_syms), x0=ev.points[0].copy(), history=history, n=n, m=m,
                converged=converged, f_se=F, g_se=G, h_se=H, lie_se=lies, A_se=rows,
                input_map=input_map, params=[p for p, _ in fixed],
                param_values=tuple(v for _, v in fixed))

        if rank == m:
            return result(True)
        if step >= max_steps:
            raise DEAError(f"step limit reached: the decoupling matrix still has rank {rank} < {m} "
                           f"after {step} steps", result(False))
        choice = _choose_pivot(A_vals, m)
        if isinstance(choice, str):
            where = "original system" if step == 0 else f"after step {step}"
            raise DEAError(f"{where}: {choice}", result(False))
        i0, j0 = choice
        entry.pivot = (i0 + 1, j0 + 1)
        pivots.append((i0 + 1, j0 + 1))
        step += 1
        own = {sp.Symbol(str(v)): v for v in list(xs) + xi_syms}

        def to_sp(e: Any, own: dict = own) -> sp.Expr:
            return sp.sympify(e).xreplace(own)

        ctx = StepContext(step=step, x=list(xs) + xi_syms, f=sp.Matrix([to_sp(e) for e in F]),
                          g=sp.Matrix([[to_sp(e) for e in row] for row in G]),
                          h=sp.Matrix([to_sp(e) for e in H]), relative_degree=r,
                          pivot=(i0 + 1, j0 + 1)) if (_spec(k, step) or _spec(s, step)) else None
        k_i = _resolve(_spec(k, step), ctx) if ctx else None
        s_i = _resolve(_spec(s, step), ctx) if ctx else None
        if k_i is None:
            k_i = -lies[i0][r[i0]]
        if s_i is None:
            s_i = se.Integer(1)
        s_val = ev.values([s_i])[0, 0]
        if not abs(s_val) > 1e-12:
            raise DEAError(f"step {step}: s must be non-zero at x0, got {s_val}", result(False))
        xi = sp.Symbol(f"xi{step}", real=True)
        xi_se = se.sympify(xi)
        a_row = rows[i0]
        a = a_row[j0]
        coef = (k_i + s_i * xi_se) / a
        gj0 = [G[q][j0] for q in range(len(X))]
        F = [_cancel(F[q] + coef * gj0[q]) if gj0[q] != 0 else F[q] for q in range(len(X))]
        F.append(ZERO)
        newG = []
        for q in range(len(X)):
            newG.append([ZERO if j == j0 else
                         (_cancel(G[q][j] - gj0[q] * a_row[j] / a) if gj0[q] != 0 and a_row[j] != 0
                          else G[q][j]) for j in range(m)])
        newG.append([se.Integer(1) if j == j0 else ZERO for j in range(m)])
        G = newG
        input_map.append((j0, coef, a, list(a_row), xi_se))
        X = X + [xi_se]
        xi_syms.append(xi)
        ev.extend(xi_se, rng)
