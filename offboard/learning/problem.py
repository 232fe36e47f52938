"""The thesis' learning problem (4.21-4.29) for the slung-load system, as compiled batch code.

From the DEA law of the slung-load system generated once with its parameters as inputs
(:func:`offboard.control.systems.slung_load_parametric_system`), nine LLVM functions are built
and cached on disk. Each is evaluated for many environments in one call, one row each, and all
read the same input row (:data:`INPUTS`: the plant state, the time on the trajectory, the
trajectory, the error integrals, their step, the gains, the nominal and the true parameters,
the plant's input and its substep, the disturbance force on the vehicle, the last
observation's law quantities, the action and its scale); what a function does not use it
ignores:

- ``kinematics``: the thesis state (2.17) with the compensator states, the output errors and
  the distances to the law's singular points;
- ``nominal``: v_r = y_d^(r) + K z-tilde (4.23c) from the nominal model's Lie derivatives,
  beta = -A^-1 b and alpha = A^-1 (4.23a, b) at the nominal parameters, the error integrals
  after the step and det A; ``nominal_measured`` the same with z-tilde from the true
  vehicle's output derivatives (as measured rather than computed from the model);
- ``decoupling``: b and A of y^(r) = b + A vbar (4.21) at the true parameters;
- ``act_structured`` and ``act_unstructured``: the learned law (4.26) of an action, vbar, and
  its loss (4.28) with b and A of the true vehicle;
- ``substep_extended``, ``substep_flown`` and ``substep_direct``: one RK4 substep of the plant
  of the true vehicle (:mod:`offboard.learning.plant`) with the true extension, with the
  nominal one (as flown), or with the inputs u, under the disturbance force d_q on the
  vehicle, and the cable tension at its start.

The law's expressions are in the thesis' coordinates; here they are rewritten in the plant's
(sin and cos of the angles from the cable direction and the rotation matrix), so that these
functions evaluate no trigonometric function but the reference's and the angles' own.
"""

from __future__ import annotations

import hashlib
import importlib.util
from dataclasses import dataclass
from functools import lru_cache
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import symengine as se

from offboard.cache import cache_dir, load_pickle, store_pickle
from offboard.control.tracking import INTEGRAL
from offboard.learning import plant

FORMAT_VERSION = "1"
#: Trajectory inputs: figure-8 (3.19) p_i = c_i + a_i sin(k_i w t), k = (1, 2, 1); yaw
#: psi0 + rate t.
TRAJECTORY_NAMES = ("c1", "c2", "c3", "a1", "a2", "a3", "w", "psi0", "psi_rate")
RELATIVE_DEGREE = (6, 6, 6, 2)
#: Gains per output channel: the integral gain first on the position channels (3.12).
GAIN_LAYOUT = tuple(r + int(i) for r, i in zip(RELATIVE_DEGREE, INTEGRAL, strict=True))
_SOURCES = ("offboard.control.model", "offboard.control.systems", "offboard.control.tracking",
            "offboard.dea.algorithm", "offboard.dea.codegen", "offboard.learning.plant",
            "offboard.learning.problem")


def _slices(sizes: list[tuple[str, int]]) -> dict[str, slice]:
    out, start = {}, 0
    for name, size in sizes:
        out[name] = slice(start, start + size)
        start += size
    return out


#: Columns of the input row every function reads: plant state, time on the trajectory (s),
#: trajectory, error integrals (m s), their step dt (s), gains, nominal and true parameters
#: (m_q, m_p, L, J1, J2, J3, g), the plant's input (vbar or u), its RK4 substep h (s) and the
#: disturbance force d_q on the vehicle (N, NED); v_r, beta_n, alpha_n (row by row), b_p, A_p
#: at the current state; the action (20; the first 4 for an unstructured one) and its output
#: scale (4).
INPUTS = _slices([("state", plant.STATE_SIZE), ("t", 1), ("trajectory", len(TRAJECTORY_NAMES)),
                  ("integral", 3), ("dt", 1), ("gains", sum(GAIN_LAYOUT)), ("nominal", 7),
                  ("true", 7), ("input", 4), ("h", 1), ("disturbance", 3), ("v_r", 4),
                  ("beta", 4), ("alpha", 16),
                  ("b", 4), ("A", 16), ("action", 20), ("action_scale", 4)])
N_INPUTS = INPUTS["action_scale"].stop


@dataclass(frozen=True)
class Symbols:
    """The symbols of the input row, by quantity.

    Attributes
    ----------
    state, t, trajectory, integral, dt, gains, nominal, true, input, h, disturbance, v_r, beta,
    alpha, b, A, action, action_scale : symengine.Symbol or list of them
        The quantities of :data:`INPUTS`, in its order (gains per output channel, alpha and A
        as 4 x 4 lists).
    """

    state: list[Any]
    t: Any
    trajectory: list[Any]
    integral: list[Any]
    dt: Any
    gains: list[list[Any]]
    nominal: list[Any]
    true: list[Any]
    input: list[Any]
    h: Any
    disturbance: list[Any]
    v_r: list[Any]
    beta: list[Any]
    alpha: list[list[Any]]
    b: list[Any]
    A: list[list[Any]]
    action: list[Any]
    action_scale: list[Any]

    def flat(self) -> list[Any]:
        """Return all of them in one list.

        Returns
        -------
        list of symengine.Symbol, length N_INPUTS
            In the order of :data:`INPUTS`.
        """
        return [*self.state, self.t, *self.trajectory, *self.integral, self.dt,
                *(k for row in self.gains for k in row), *self.nominal, *self.true,
                *self.input, self.h, *self.disturbance, *self.v_r, *self.beta,
                *(e for r in self.alpha for e in r),
                *self.b, *(e for r in self.A for e in r), *self.action, *self.action_scale]


def symbols() -> Symbols:
    """Return the symbols of the input row.

    Returns
    -------
    Symbols
        The nominal parameters have the law's names (m_q, ...), the true ones ``true_m_q``, ...
    """
    return Symbols(state=plant.state_symbols(), t=se.Symbol("t"),
                   trajectory=[se.Symbol(n) for n in TRAJECTORY_NAMES],
                   integral=[se.Symbol(f"z{i + 1}") for i in range(3)], dt=se.Symbol("dt"),
                   gains=[[se.Symbol(f"k{i + 1}_{j}") for j in range(n)]
                          for i, n in enumerate(GAIN_LAYOUT)],
                   nominal=plant.parameter_symbols(), true=plant.parameter_symbols("true_"),
                   input=[se.Symbol(f"w{i + 1}") for i in range(4)], h=se.Symbol("h"),
                   disturbance=[se.Symbol(f"d_q{i + 1}") for i in range(3)],
                   v_r=_vector("v_r"), beta=_vector("beta"), alpha=_matrix("alpha"),
                   b=_vector("b"), A=_matrix("A"),
                   action=[se.Symbol(f"action{i}") for i in range(20)],
                   action_scale=_vector("action_scale"))


def _vector(name: str) -> list[Any]:
    return [se.Symbol(f"{name}{i}") for i in range(4)]


def _matrix(name: str) -> list[list[Any]]:
    return [[se.Symbol(f"{name}{i}{j}") for j in range(4)] for i in range(4)]


@dataclass(frozen=True)
class Function:
    """A compiled batch function of the input row and where its outputs sit.

    Attributes
    ----------
    name : str
        What it computes (see the module's description).
    outputs : dict of str to slice
        Columns of the output matrix (N, n_out), by name.
    """

    name: str
    outputs: dict[str, slice]
    _fn: Any

    @property
    def n_out(self) -> int:
        """Number of output columns."""
        return max(s.stop for s in self.outputs.values())

    def __call__(self, inputs: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Evaluate row by row in compiled code.

        Parameters
        ----------
        inputs : ndarray, shape (N, N_INPUTS)
            Float64, C-contiguous, laid out as :data:`INPUTS`.
        out : ndarray, shape (N, n_out)
            Float64, C-contiguous, written in place.

        Returns
        -------
        ndarray, shape (N, n_out)
            ``out``.
        """
        self._fn(inputs, out=out)
        return out


@dataclass(frozen=True)
class Problem:
    """The compiled functions of the learning problem (see the module's description).

    Attributes
    ----------
    kinematics, nominal, nominal_measured, decoupling : Function
        The batch functions of the observation.
    act_structured, act_unstructured : Function
        The learned law and its loss.
    substep_extended, substep_flown, substep_direct : Function
        The plant's.
    """

    kinematics: Function
    nominal: Function
    nominal_measured: Function
    decoupling: Function
    act_structured: Function
    act_unstructured: Function
    substep_extended: Function
    substep_flown: Function
    substep_direct: Function


@lru_cache(maxsize=1)
def _dea_result() -> Any:
    """The DEA of the slung-load system with symbolic parameters (decisions at Table 3.1)."""
    from offboard.control.systems import slung_load_parametric_system
    from offboard.dea.algorithm import dynamic_extension

    system, params = slung_load_parametric_system()
    result = dynamic_extension(system.f, system.g, system.h, system.x, system.x0, params=params)
    if tuple(result.relative_degree) != RELATIVE_DEGREE:
        raise RuntimeError(f"unexpected relative degree {result.relative_degree}")
    return result


def reference_expressions(t: Any, traj: list[Any]) -> list[list[Any]]:
    """Build y_d^(k) of the figure-8 (3.19), k = 0..6, with one sine and one cosine.

    Parameters
    ----------
    t : symengine.Symbol
        Time, s.
    traj : list of symengine.Symbol
        :data:`TRAJECTORY_NAMES`.

    Returns
    -------
    list of list, shape (4, 7)
        Output i (p1, p2, p3, psi), derivative k.
    """
    c, a, w, psi0, rate = traj[0:3], traj[3:6], traj[6], traj[7], traj[8]
    S, C = se.sin(w * t), se.cos(w * t)
    waves = {1: (S, C), 2: (2 * S * C, C * C - S * S)}
    out = []
    for i, k in enumerate((1, 2, 1)):
        s_k, c_k = waves[k]
        cycle = (s_k, c_k, -s_k, -c_k)
        row = [a[i] * (k * w) ** n * cycle[n % 4] for n in range(7)]
        row[0] = c[i] + row[0]
        out.append(row)
    out.append([psi0 + rate * t, rate, *([se.Integer(0)] * 5)])
    return out


def _law_parts() -> tuple[list[Any], list[Any], list[list[Any]]]:
    """The law's Lie derivatives, b and A (4.21), in the thesis' state and the law's
    parameters."""
    result = _dea_result()
    r = result.relative_degree
    lie = [result.lie_se[i][k] for i in range(4) for k in range(r[i])]
    b = [result.lie_se[i][r[i]] for i in range(4)]
    A = [[result.A_se[i][j] for j in range(4)] for i in range(4)]
    return lie, b, A


def _yaw(y: Symbols, ref: list[list[Any]]) -> Any:
    """The yaw of the plant state within pi of the reference's."""
    rep = plant.thesis_replacements(y.state)
    psi = se.Symbol("psi")
    sy, cy = rep[se.sin(psi)], rep[se.cos(psi)]
    psi_d = ref[3][0]
    sd, cd = se.sin(psi_d), se.cos(psi_d)
    return psi_d + se.atan2(sy * cd - cy * sd, cy * cd + sy * sd)


def kinematics_expressions() -> tuple[list[Any], dict[str, slice]]:
    """Build the ``kinematics`` function (see the module's description).

    Returns
    -------
    outputs : list of symengine.Basic
        In the symbols of :func:`symbols`.
    layout : dict of str to slice
        Where each output sits: x (20), e_p (3, m), e_v (3, m/s), e_psi (rad), e_psi_dot
        (rad/s), margins (cos theta, cos beta, cos phi, q . R e3), position_error |e_p| (m),
        velocity_error |e_v| (m/s).
    """
    y = symbols()
    s = y.state
    ref = reference_expressions(y.t, y.trajectory)
    rep = plant.thesis_replacements(s)
    th = {n: se.Symbol(n) for n in ("phi", "theta", "beta", "gamma_alpha", "gamma_beta")}
    alpha, beta, phi, theta, _ = plant.thesis_angles(s)
    psi = _yaw(y, ref)
    x = [*s[plant.P], alpha, beta, phi, theta, psi, *s[plant.V], rep[th["gamma_alpha"]],
         rep[th["gamma_beta"]], *s[plant.OMEGA], *s[plant.XI]]
    sf, cf = rep[se.sin(th["phi"])], rep[se.cos(th["phi"])]
    ct, cb = rep[se.cos(th["theta"])], rep[se.cos(th["beta"])]
    o2, o3 = s[plant.OMEGA][1:]
    psi_dot = (sf * o2 + cf * o3) / ct
    R = plant.rotation(s[plant.QUAT])
    q = s[plant.Q]
    cable_thrust = sum((q[i] * R[i][2] for i in range(3)), se.Integer(0))
    e_p = [s[i] - ref[i][0] for i in range(3)]
    e_v = [s[3 + i] - ref[i][1] for i in range(3)]
    outputs = [*x, *e_p, *e_v, psi - ref[3][0], psi_dot - ref[3][1], ct, cb, cf, cable_thrust,
               se.sqrt(sum((e * e for e in e_p), se.Integer(0))),
               se.sqrt(sum((e * e for e in e_v), se.Integer(0)))]
    return outputs, _slices([("x", 20), ("e_p", 3), ("e_v", 3), ("e_psi", 1), ("e_psi_dot", 1),
                             ("margins", 4), ("position_error", 1), ("velocity_error", 1)])


def nominal_expressions(measured: bool = False) -> tuple[list[Any], dict[str, slice]]:
    """Build the ``nominal`` function (see the module's description).

    Parameters
    ----------
    measured : bool
        z-tilde from the true vehicle's output derivatives (``nominal_measured``).

    Returns
    -------
    outputs : list of symengine.Basic
        In the symbols of :func:`symbols`.
    layout : dict of str to slice
        v_r (4), beta (4), alpha (16, row by row), integral (3), det (1), check (the sum of
        the others: not finite when one is not).
    """
    from offboard.dea.codegen import adjugate_expressions, reference_input_expressions

    y = symbols()
    ref = reference_expressions(y.t, y.trajectory)
    rep = plant.thesis_replacements(y.state)
    rep[se.Symbol("psi")] = _yaw(y, ref)
    lie, b, A = _law_parts()
    lie_rep = {**rep, **dict(zip(y.nominal, y.true, strict=True))} if measured else rep
    lie = [e.xreplace(lie_rep) for e in lie]
    b = [e.xreplace(rep) for e in b]
    A = [[e.xreplace(rep) for e in row] for row in A]
    v_r, z_new = reference_input_expressions(lie, RELATIVE_DEGREE, INTEGRAL, ref, y.integral,
                                             y.gains, y.dt)
    det, adj = adjugate_expressions(A)
    alpha = [[e / det for e in row] for row in adj]
    beta = [-sum((alpha[i][j] * b[j] for j in range(4)), se.Integer(0)) for i in range(4)]
    outputs = [*v_r, *beta, *(e for row in alpha for e in row), *z_new, det]
    outputs.append(sum(outputs, se.Integer(0)))
    return outputs, _slices([("v_r", 4), ("beta", 4), ("alpha", 16), ("integral", 3),
                             ("det", 1), ("check", 1)])


def decoupling_expressions() -> tuple[list[Any], dict[str, slice]]:
    """Build the ``decoupling`` function (see the module's description).

    Returns
    -------
    outputs : list of symengine.Basic
        In the symbols of :func:`symbols`.
    layout : dict of str to slice
        b (4), A (16, row by row).
    """
    y = symbols()
    rep = plant.thesis_replacements(y.state)
    rep.update(zip(y.nominal, y.true, strict=True))
    _, b, A = _law_parts()
    outputs = [*(e.xreplace(rep) for e in b), *(e.xreplace(rep) for row in A for e in row)]
    return outputs, _slices([("b", 4), ("A", 16)])


def act_expressions(structured: bool) -> tuple[list[Any], dict[str, slice]]:
    """Build the ``act_*`` functions: the learned law (4.26) of an action and its loss (4.28).

    The action is a correction in output units: with a = (a_beta, a_alpha),
    beta_theta = alpha_n (s * a_beta) and alpha_theta = alpha_n a_alpha (s the action scale),
    so vbar = beta_n + alpha_n (v_r + s * a_beta + a_alpha v_r); unstructured,
    vbar = beta_n + alpha_n (v_r + s * a).

    Parameters
    ----------
    structured : bool
        20 numbers (a_beta, a_alpha row by row) or 4.

    Returns
    -------
    outputs : list of symengine.Basic
        In the symbols of :func:`symbols`.
    layout : dict of str to slice
        vbar (4), ell (1).
    """
    y = symbols()
    a_beta, a_alpha = y.action[:4], [y.action[4 + 4 * i:8 + 4 * i] for i in range(4)]
    w = []
    for i in range(4):
        wi = y.v_r[i] + y.action_scale[i] * a_beta[i]
        if structured:
            wi = wi + sum((a_alpha[i][j] * y.v_r[j] for j in range(4)), se.Integer(0))
        w.append(wi)
    vbar = [y.beta[i] + sum((y.alpha[i][j] * w[j] for j in range(4)), se.Integer(0))
            for i in range(4)]
    err = [y.v_r[i] - y.b[i] - sum((y.A[i][j] * vbar[j] for j in range(4)), se.Integer(0))
           for i in range(4)]
    ell = sum((e * e for e in err), se.Integer(0))
    return [*vbar, ell], _slices([("vbar", 4), ("ell", 1)])


def _substep(extended: bool, flown: bool = False) -> tuple[list[Any], dict[str, slice]]:
    y = symbols()
    outputs = plant.substep_expressions(y.state, y.input, y.true, y.h, extended,
                                        y.nominal if flown else None, y.disturbance)
    return outputs, _slices([("state", plant.STATE_SIZE), ("tension", 1)])


_BUILDERS = {
    "kinematics": kinematics_expressions,
    "nominal": nominal_expressions,
    "nominal_measured": lambda: nominal_expressions(measured=True),
    "decoupling": decoupling_expressions,
    "act_structured": lambda: act_expressions(True),
    "act_unstructured": lambda: act_expressions(False),
    "substep_extended": lambda: _substep(True),
    "substep_flown": lambda: _substep(True, flown=True),
    "substep_direct": lambda: _substep(False),
}


def _key() -> str:
    h = hashlib.sha256((FORMAT_VERSION + metadata.version("symengine")).encode())
    for name in _SOURCES:
        h.update(Path(importlib.util.find_spec(name).origin).read_bytes())
    return h.hexdigest()[:20]


def _build(name: str) -> Function:
    outputs, layout = _BUILDERS[name]()
    inputs = symbols().flat()
    if len(set(inputs)) != N_INPUTS:
        raise RuntimeError("the input row has repeated symbols")
    fn = se.Lambdify(inputs, outputs, backend="llvm", cse=True, opt_level=3)
    return Function(name=name, outputs=layout, _fn=fn)


@lru_cache(maxsize=1)
def compiled_problem() -> Problem:
    """Return the compiled functions of the learning problem.

    Built once per machine (a few seconds: the DEA with symbolic parameters and LLVM
    compilation; the model's derivation first if it is not cached) and cached on disk
    (``$SLS_CACHE_DIR``) under a key of the source of the modules that make them.

    Returns
    -------
    Problem
        The functions.

    Raises
    ------
    RuntimeError
        Where symengine has no LLVM backend.
    """
    from symengine.lib import symengine_wrapper

    if not getattr(symengine_wrapper, "have_llvm", False):
        raise RuntimeError("the learning environment needs symengine's LLVM backend")
    path = cache_dir() / f"learning-{_key()}.pkl"
    problem = load_pickle(path)
    if isinstance(problem, Problem):
        return problem
    problem = Problem(**{name: _build(name) for name in _BUILDERS})
    store_pickle(path, problem)
    return problem


def ideal_correction(b_p: np.ndarray, A_p: np.ndarray, beta_n: np.ndarray,
                     alpha_n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The exact correction (4.24, 4.25): (beta_p - beta_n, alpha_p - alpha_n).

    Parameters
    ----------
    b_p : ndarray, shape (N, 4)
        b of the true vehicle.
    A_p : ndarray, shape (N, 4, 4)
        A of the true vehicle.
    beta_n : ndarray, shape (N, 4)
        The nominal beta.
    alpha_n : ndarray, shape (N, 4, 4)
        The nominal alpha.

    Returns
    -------
    d_beta : ndarray, shape (N, 4)
        beta_p - beta_n.
    d_alpha : ndarray, shape (N, 4, 4)
        alpha_p - alpha_n.
    """
    alpha_p = np.linalg.inv(A_p)
    beta_p = -np.einsum("nij,nj->ni", alpha_p, b_p)
    return beta_p - beta_n, alpha_p - alpha_n


__all__ = ["GAIN_LAYOUT", "INPUTS", "N_INPUTS", "RELATIVE_DEGREE", "TRAJECTORY_NAMES",
           "Function", "Problem", "Symbols", "act_expressions", "compiled_problem",
           "decoupling_expressions", "ideal_correction", "kinematics_expressions",
           "nominal_expressions", "reference_expressions", "symbols"]
