"""Code generation for a DEA result: one compiled call returns every quantity the law needs.

Given the extended state xbar (N,), a desired v_r (m,) and, for a system with symbolic
parameters, their values, :class:`GeneratedLaw` computes in one call: the Lie derivatives
L_f^k h_i (k = 0..r_i - 1, stacked output by output as in z-tilde (3.12)), b = [L_f^{r_i} h_i]
and A (3.13), det A, vbar = A^-1 (v_r - b) (solved inside the generated code by the adjugate),
the original inputs u, and xi_dot (the compensator derivatives). The compiled backend is
symengine's LLVM ``Lambdify`` with common-subexpression elimination; a pure-Python backend
(generated source, ``math`` module) is the fallback. Artefacts are cached on disk keyed by a
hash of the system, so the second start skips derivation and compilation.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any, TypeVar

import symengine as se
import sympy as sp
from sympy.printing.pycode import PythonCodePrinter

from offboard.cache import cache_dir, load_pickle, store_pickle
from offboard.dea.algorithm import DEAResult, dynamic_extension, lie_derivative
from offboard.dea.law import GeneratedLaw, LawOutput, Layout, StepLayout, TrackingStep

FORMAT_VERSION = "2"
BACKENDS = ("auto", "llvm", "python")
T = TypeVar("T")


def _have_llvm() -> bool:
    from symengine.lib import symengine_wrapper

    return bool(getattr(symengine_wrapper, "have_llvm", False))


def _backend(backend: str) -> str:
    """The backend ``backend`` names, ``"auto"`` resolved; ValueError for one this build lacks."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if backend == "auto":
        return "llvm" if _have_llvm() else "python"
    if backend == "llvm" and not _have_llvm():
        raise ValueError("this symengine build has no LLVM backend; use backend='python'")
    return backend


def _cached(path: Path | None, kind: type[T]) -> T | None:
    """The object of ``kind`` stored at ``path``, or None (no path, no file, or another kind)."""
    value = None if path is None else load_pickle(path)
    return value if isinstance(value, kind) else None


def adjugate_expressions(A: Sequence[Sequence[Any]]) -> tuple[Any, list[list[Any]]]:
    """Build det A and the adjugate of a square matrix of expressions.

    Berkowitz' rule on a placeholder matrix with A's structural zeros, the entries put in
    afterwards: A^-1 = adj / det without a symbolic inversion of the entries.

    Parameters
    ----------
    A : sequence of sequence of symengine.Basic, shape (m, m)
        The matrix.

    Returns
    -------
    det : symengine.Basic
        det A.
    adj : list of list of symengine.Basic, shape (m, m)
        adj A.
    """
    m = len(A)
    ph = sp.Matrix(m, m, lambda i, j: 0 if A[i][j] == 0 else sp.Symbol(f"a_{i}_{j}"))
    det_ph = ph.det(method="berkowitz")
    adj_ph = ph.adjugate(method="berkowitz")
    subs = {se.Symbol(f"a_{i}_{j}"): A[i][j] for i in range(m) for j in range(m) if A[i][j] != 0}
    det = se.sympify(det_ph).xreplace(subs)
    adj = [[se.sympify(adj_ph[i, j]).xreplace(subs) for j in range(m)] for i in range(m)]
    return det, adj


def reference_input_expressions(lie: Sequence[Any], relative_degree: Sequence[int],
                                integral: Sequence[bool], ref: Sequence[Sequence[Any]],
                                z: Sequence[Any], gains: Sequence[Sequence[Any]], dt: Any
                                ) -> tuple[list[Any], list[Any]]:
    """Build v_r = y_d^(r) + K z-tilde (3.12-3.14) with the error integrals after one step.

    Parameters
    ----------
    lie : sequence of symengine.Basic, length sum(r)
        L_f^k h_i, k = 0..r_i - 1, output by output (the law's ``lie``).
    relative_degree : sequence of int, length m
        r_i.
    integral : sequence of bool, length m
        Which outputs have an error integral.
    ref : sequence of sequence
        y_d^(k) of output i, k = 0..r_i.
    z : sequence
        The error integrals of the outputs with ``integral``, before the step.
    gains : sequence of sequence
        Per output, the integral gain first where there is one, then the gains of
        e_0..e_{r_i - 1}.
    dt : symengine.Basic
        The step of the error integrals, s.

    Returns
    -------
    v_r : list of symengine.Basic, length m
        The reference input.
    z_new : list of symengine.Basic
        The error integrals after the step, z + dt e_0 (v_r uses them).
    """
    v_r, z_new, start = [], [], 0
    zs = iter(z)
    for i, r_i in enumerate(relative_degree):
        e = [lie[start + k] - ref[i][k] for k in range(r_i)]
        start += r_i
        terms = e
        if integral[i]:
            zi = next(zs) + dt * e[0]
            z_new.append(zi)
            terms = [zi, *e]
        v_r.append(ref[i][r_i] + sum((kk * t for kk, t in zip(gains[i], terms, strict=True)),
                                     se.Integer(0)))
    return v_r, z_new


def law_expressions(result: DEAResult) -> tuple[list[Any], list[Any], Layout]:
    """Build the symbolic inputs and flat outputs of the law of a DEA result.

    Parameters
    ----------
    result : DEAResult
        A converged result of :func:`~offboard.dea.algorithm.dynamic_extension`.

    Returns
    -------
    inputs : list of symengine.Symbol
        [xbar (N), v_r (m), parameters (``result.params``)].
    outputs : list of symengine.Basic
        The flat output, laid out as ``layout`` says.
    layout : Layout
        Where each quantity sits in ``outputs``.

    Raises
    ------
    ValueError
        When the DEA did not converge.
    """
    if not result.converged:
        raise ValueError("the DEA did not converge: there is no linearizing law to generate")
    m = result.m
    X = [se.sympify(s) for s in result.x]
    v_r = [se.Symbol(f"v_r{i + 1}") for i in range(m)]
    r = result.relative_degree
    lie = [result.lie_se[i][k] for i in range(m) for k in range(r[i])]
    b = [result.lie_se[i][r[i]] for i in range(m)]
    A = [[result.A_se[i][j] for j in range(m)] for i in range(m)]
    # Solve A vbar = v_r - b by the adjugate (structural zeros kept).
    det, adj = adjugate_expressions(A)
    rhs = [v_r[i] - b[i] for i in range(m)]
    vbar = [sum((adj[i][j] * rhs[j] for j in range(m)), se.Integer(0)) / det for i in range(m)]
    # Original inputs: undo the extensions from the last step back to the first (3.5).
    v = list(vbar)
    for j0, coef, a, a_row, _xi in reversed(result.input_map):
        others = sum((a_row[j] * v[j] for j in range(m) if j != j0), se.Integer(0))
        v[j0] = coef - others / a
    n = result.n
    xbar_dot = [result.f_se[q] + sum((result.g_se[q][j] * vbar[j] for j in range(m)),
                                     se.Integer(0)) for q in range(n, len(X))]
    outputs = lie + b + [e for row in A for e in row] + [det] + vbar + v + xbar_dot
    P = [se.sympify(p) for p in result.params]
    layout = Layout(relative_degree=tuple(r), n_state=len(X), m=m, n_xi=len(X) - n,
                    n_param=len(P))
    return X + v_r + P, outputs, layout


def system_key(result: DEAResult, backend: str) -> str:
    """Hash the extended system (fields, outputs, x0, parameters), the backend and the format
    version.

    Parameters
    ----------
    result : DEAResult
        The DEA result.
    backend : str
        ``"llvm"`` or ``"python"``.

    Returns
    -------
    str
        20 hex digits, the cache key of the generated law.
    """
    h = hashlib.sha256()
    for part in (FORMAT_VERSION, backend, se.__version__, [str(s) for s in result.x],
                 [str(e) for e in result.f_se], [[str(e) for e in row] for row in result.g_se],
                 [str(e) for e in result.h_se], result.x0.tolist(),
                 [str(p) for p in result.params], list(result.param_values)):
        h.update(repr(part).encode())
    return h.hexdigest()[:20]


def _python_source(inputs: list[Any], outputs: list[Any]) -> str:
    replacements, reduced = se.cse(outputs)
    names = {s: f"_x{i}" for i, s in enumerate(inputs)}
    printer = PythonCodePrinter({"fully_qualified_modules": True, "standard": "python3"})
    lines = ["def law(" + ", ".join(names.values()) + "):"]
    rename = {sp.sympify(k): sp.Symbol(v) for k, v in names.items()}
    for sym, expr in replacements:
        lines.append(f"    {sym} = {printer.doprint(sp.sympify(expr).xreplace(rename))}")
    body = ", ".join(printer.doprint(sp.sympify(e).xreplace(rename)) for e in reduced)
    lines.append(f"    return [{body}]")
    return "\n".join(lines) + "\n"


def generate_law(result: DEAResult, backend: str = "auto", cache: bool = True) -> GeneratedLaw:
    """Compile the linearizing law of a converged DEA result.

    Parameters
    ----------
    result : DEAResult
        A converged result of :func:`~offboard.dea.algorithm.dynamic_extension`.
    backend : {"auto", "llvm", "python"}
        ``"auto"``: symengine's LLVM ``Lambdify`` where this build has it, else generated
        Python source.
    cache : bool
        Load and store the law on disk (keyed by :func:`system_key`).

    Returns
    -------
    GeneratedLaw
        The compiled law.

    Raises
    ------
    ValueError
        For an unknown backend, ``"llvm"`` without LLVM, or a result that did not converge.

    Examples
    --------
    >>> from offboard.dea import dynamic_extension
    >>> from offboard.dea.systems import isidori_5_4_1
    >>> s = isidori_5_4_1()
    >>> law = generate_law(dynamic_extension(s.f, s.g, s.h, s.x, s.x0), cache=False)
    >>> law.state_names, law.layout.relative_degree
    (('x1', 'x2', 'x3', 'x4', 'xi1'), (2, 2))
    >>> out = law.evaluate([0.0] * 5, v_r=[1.0, 2.0])
    >>> out.det, out.u
    (1.0, array([0., 2.]))
    """
    backend = _backend(backend)
    key = system_key(result, backend)
    path = cache_dir() / f"law-{key}.pkl"
    law = _cached(path if cache else None, GeneratedLaw)
    if law is not None:
        return law
    inputs, outputs, layout = law_expressions(result)
    source = None
    if backend == "llvm":
        fn = se.Lambdify(inputs, outputs, backend="llvm", cse=True, opt_level=2)
    else:
        source = _python_source(inputs, outputs)
        fn = None
    law = GeneratedLaw(layout=layout, state_names=tuple(str(s) for s in result.x),
                       backend=backend, key=key, pivots=tuple(result.pivots),
                       relative_degrees=tuple(tuple(r) for r in result.relative_degrees),
                       _fn=fn, _source=source, param_names=tuple(str(p) for p in result.params),
                       params=result.param_values)
    if cache:
        law.path = str(path)
        store_pickle(path, law)
    return law


def tracking_step_expressions(result: DEAResult, integral: Sequence[bool],
                               monitors: Sequence[Any] = ()
                               ) -> tuple[list[Any], list[Any], StepLayout]:
    """Build the symbolic inputs and outputs of the tracking step of a DEA result's law.

    Parameters
    ----------
    result : DEAResult
        A converged DEA result.
    integral : sequence of bool, length m
        Which outputs get an error integral.
    monitors : sequence of expressions
        Expressions (sympy or symengine) of the original system's state, evaluated with the
        step.

    Returns
    -------
    inputs : list of symengine.Symbol
        The step's inputs, in the order of ``layout``.
    outputs : list of symengine.Basic
        The step's outputs, in the order of ``layout``.
    layout : StepLayout
        Where each quantity sits.

    Raises
    ------
    ValueError
        When ``integral`` has not one flag per output, or a monitor depends on more than the
        system's state.
    """
    inputs, law_out, layout = law_expressions(result)
    P = inputs[layout.n_state + layout.m:]
    monitors = [se.sympify(e) for e in monitors]
    state = set(inputs[:result.n])
    for e in monitors:
        if not e.free_symbols <= state:
            raise ValueError(f"monitor {e} depends on {e.free_symbols - state}, not only on the "
                             "system's state")
    m, r = layout.m, layout.relative_degree
    integral = tuple(bool(v) for v in integral)
    if len(integral) != m:
        raise ValueError(f"integral needs one flag per output ({m}), got {len(integral)}")
    X, v_r = inputs[:layout.n_state], inputs[layout.n_state:layout.n_state + m]
    sl = layout.slices
    lie, u, xi_dot = law_out[sl["lie"]], law_out[sl["u"]], law_out[sl["xi_dot"]]
    det = law_out[sl["det"]][0]
    ref = [[se.Symbol(f"yd{i + 1}_{k}") for k in range(r[i] + 1)] for i in range(m)]
    z = [se.Symbol(f"z{i + 1}") for i in range(m) if integral[i]]
    gains = [[se.Symbol(f"k{i + 1}_{j}") for j in range(r[i] + int(integral[i]))]
             for i in range(m)]
    dt, h = se.Symbol("dt"), se.Symbol("h")
    values, z_new = reference_input_expressions(lie, r, integral, ref, z, gains, dt)
    rate = dict(zip(v_r, values, strict=True))
    # Heun with v_r held: the law's slope at the Euler guess, v_r still a symbol, then v_r
    # replaced by its value at the start of the step
    xi = X[result.n:]
    guess = {s: s + h * d for s, d in zip(xi, xi_dot, strict=True)}
    slope = [se.sympify(e).xreplace(guess).xreplace(rate) for e in xi_dot]
    u = [se.sympify(e).xreplace(rate) for e in u]
    xi_dot = [se.sympify(e).xreplace(rate) for e in xi_dot]
    xi_new = [s + h / 2 * (a + b) for s, a, b in zip(xi, xi_dot, slope, strict=True)]
    step_in = [*X, *(s for row in ref for s in row), *z, *(s for row in gains for s in row),
               dt, h, *P]
    step = StepLayout(relative_degree=tuple(r), integral=integral, n_state=layout.n_state,
                      m=m, n_xi=layout.n_xi, n_monitor=len(monitors), n_param=len(P))
    return step_in, [*u, *xi_new, *z_new, det, *monitors], step


def generate_tracking_step(result: DEAResult, integral: Sequence[bool],
                           monitors: Sequence[Any] = (), cache: bool = True
                           ) -> TrackingStep | None:
    """Compile the tracking step of a DEA result's law (LLVM).

    Parameters
    ----------
    result : DEAResult
        A converged DEA result.
    integral : sequence of bool, length m
        Which outputs get an error integral.
    monitors : sequence of expressions
        Expressions of the system's state evaluated with the step (see
        :func:`tracking_step_expressions`).
    cache : bool
        Load and store the step on disk.

    Returns
    -------
    TrackingStep or None
        The compiled step, or None where symengine has no LLVM backend.
    """
    if not _have_llvm():
        return None
    flags = tuple(bool(v) for v in integral)
    watched = [str(se.sympify(e)) for e in monitors]
    key = hashlib.sha256((system_key(result, "llvm") + repr(flags) + repr(watched)).encode()
                         ).hexdigest()[:20]
    path = cache_dir() / f"step-{key}.pkl"
    step = _cached(path if cache else None, TrackingStep)
    if step is not None:
        return step
    inputs, outputs, layout = tracking_step_expressions(result, flags, monitors)
    fn = se.Lambdify(inputs, outputs, backend="llvm", cse=True, opt_level=2)
    step = TrackingStep(layout=layout, key=key, _fn=fn)
    if cache:
        store_pickle(path, step)
    return step


def input_key(f: sp.Matrix, g: sp.Matrix, h: sp.Matrix, x: Sequence[sp.Symbol], x0: Any,
              k: Any, s: Any, max_steps: int, backend: str, params: Any = None) -> str | None:
    """Hash a system as given to the DEA (the arguments of :func:`compile_system`).

    Parameters
    ----------
    f, g, h, x, x0, k, s, max_steps, params
        As for :func:`~offboard.dea.algorithm.dynamic_extension`.
    backend : str
        ``"llvm"`` or ``"python"``.

    Returns
    -------
    str or None
        20 hex digits, or None when k/s hold callables (not hashable).
    """
    def plain(spec: Any) -> Any:
        if spec is None:
            return None
        items = spec.items() if isinstance(spec, dict) else enumerate(spec)
        if any(callable(v) for _, v in items):
            raise TypeError
        return sorted((str(i), sp.srepr(sp.sympify(v))) for i, v in items)

    try:
        ks = (plain(k), plain(s))
    except TypeError:
        return None
    point = x0.items() if isinstance(x0, dict) else enumerate(x0)
    h_ = hashlib.sha256()
    for part in (FORMAT_VERSION, "input", backend, se.__version__, sp.srepr(sp.Matrix(f)),
                 sp.srepr(sp.Matrix(g)), sp.srepr(sp.Matrix(h)), [str(v) for v in x],
                 sorted((str(a), float(b)) for a, b in point), ks, max_steps,
                 [(str(a), float(b)) for a, b in (params or {}).items()]):
        h_.update(repr(part).encode())
    return h_.hexdigest()[:20]


def compile_system(f: sp.Matrix, g: sp.Matrix, h: sp.Matrix, x: Sequence[sp.Symbol], x0: Any,
                   k: Any = None, s: Any = None, max_steps: int = 10, backend: str = "auto",
                   cache: bool = True, params: Any = None) -> GeneratedLaw:
    """Run the DEA and generate its law in one call; a cache hit skips both (the fast start).

    Parameters
    ----------
    f, g, h, x, x0, k, s, max_steps, params
        As for :func:`~offboard.dea.algorithm.dynamic_extension` (a law with ``params`` takes
        their values as inputs; see :class:`~offboard.dea.law.GeneratedLaw`).
    backend : {"auto", "llvm", "python"}
        As for :func:`generate_law`.
    cache : bool
        Load and store the law on disk (keyed by :func:`input_key`).

    Returns
    -------
    GeneratedLaw
        The compiled law.

    Raises
    ------
    ValueError, DEAError
        As :func:`~offboard.dea.algorithm.dynamic_extension` and :func:`generate_law` raise.
    """
    backend = _backend(backend)
    key = input_key(f, g, h, x, x0, k, s, max_steps, backend, params) if cache else None
    path = cache_dir() / f"sys-{key}.pkl" if key else None
    law = _cached(path, GeneratedLaw)
    if law is not None:
        return law
    result = dynamic_extension(f, g, h, x, x0, k=k, s=s, max_steps=max_steps, params=params)
    law = generate_law(result, backend=backend, cache=cache)
    if path is not None:
        store_pickle(path, law)
    return law


__all__ = ["GeneratedLaw", "LawOutput", "Layout", "StepLayout", "TrackingStep",
           "adjugate_expressions", "compile_system", "generate_law", "generate_tracking_step",
           "law_expressions", "lie_derivative", "reference_input_expressions", "system_key",
           "tracking_step_expressions"]
