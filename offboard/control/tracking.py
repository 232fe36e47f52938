"""The DEA output-tracking controller (thesis 3.12-3.14) for the slung-load system.

Each call takes the measured state x (16,) in thesis coordinates and returns (ubar, tau). The
controller integrates its own states: the dynamic compensator xi_1..xi_4 of the DEA and the
integrals of the load-position errors. With z-tilde from the generated Lie derivatives,

    v_r = y_d^(r) + K z-tilde,   vbar = Abar^-1 (v_r - b),

and (ubar, tau) follow from vbar through the extension (3.9). Near a singular point of the law
(3.18: det Abar -> 0, thrust -> 0, cos theta / cos beta / cos phi -> 0, thrust perpendicular to
the cable) it says so and degrades to a level, gravity-compensating hover command instead of
returning anything non-finite.
"""

from __future__ import annotations

import array
import hashlib
import importlib.util
import math
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from importlib import metadata
from operator import itemgetter, mul, sub
from pathlib import Path
from typing import Any

import numpy as np

from airframe import Airframe, Body
from offboard.cache import cache_dir, load_pickle, store_pickle
from offboard.control.gains import ChannelDesign, design_channel, lqr_channel
from offboard.control.interface import ControlOutput
from offboard.control.mass_estimate import MassEstimator
from offboard.control.trajectory import ORDER
from offboard.dea.law import GeneratedLaw, TrackingStep

Trajectory = Callable[[float], np.ndarray]  # t -> (4, 7): outputs x derivative orders 0..6
_ZERO_V = [0.0] * 4  # v_r for the evaluation that only reads the Lie derivatives


def _margins(x: Sequence[float]) -> tuple[float, float, float, float]:
    """Return cos θ, cos β, cos φ and q · R e3 at the thesis state x (16,).

    The margins :func:`offboard.control.systems.sls_margins` writes symbolically (the compiled
    step returns them with the law).
    """
    alpha, beta, phi, theta, psi = x[3:8]
    ca, sa, cb, sb = math.cos(alpha), math.sin(alpha), math.cos(beta), math.sin(beta)
    cp, sp_, ct, st = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta)
    cy, sy = math.cos(psi), math.sin(psi)
    re3 = (cp * st * cy + sp_ * sy, cp * st * sy - sp_ * cy, cp * ct)
    return ct, cb, cp, sb * re3[0] - sa * cb * re3[1] + ca * cb * re3[2]


def _all_finite(values: list[float]) -> bool:
    """Every entry is finite."""
    return all(map(math.isfinite, values))


# the modules whose source decides the slung-load law (part of its cache key)
_LAW_SOURCES = ("offboard.control.model", "offboard.dea.algorithm", "offboard.dea.codegen",
                "offboard.dea.law", "offboard.dea.systems", "offboard.control.systems")


def _law_key() -> str:
    h = hashlib.sha256(metadata.version("symengine").encode())
    for name in _LAW_SOURCES:
        h.update(Path(importlib.util.find_spec(name).origin).read_bytes())
    return h.hexdigest()[:20]


def _cached(name: str, kind: type, build: Callable[[], Any]) -> Any:
    """Return the ``kind`` object cached as ``name``, or ``build()`` stored there."""
    path = cache_dir() / f"sls-{name}-{_law_key()}.pkl"
    obj = load_pickle(path)
    if isinstance(obj, kind):
        return obj
    obj = build()
    if obj is not None:
        store_pickle(path, obj)
    return obj


def sls_parameters(body: Body | Airframe, names: Sequence[str]) -> list[float]:
    """Return a vehicle's values of the slung-load law's parameter inputs.

    Parameters
    ----------
    body : airframe.Body or airframe.Airframe
        The vehicle.
    names : sequence of str
        Parameter names (``GeneratedLaw.param_names``: m_q, m_p, L, J1, J2, J3, g).

    Returns
    -------
    list of float
        The values, in the order of ``names`` (kg, m, kg m^2, m/s^2).
    """
    b = body.body if isinstance(body, Airframe) else body
    values = {"m_q": b.m_q, "m_p": b.m_p, "L": b.L, "J1": b.J[0], "J2": b.J[1], "J3": b.J[2],
              "g": b.g}
    return [float(values[n]) for n in names]


def _parametric_system() -> tuple[Any, dict[Any, float]]:
    from offboard.control.systems import slung_load_parametric_system

    return slung_load_parametric_system()


def sls_law(body: Body | Airframe | None = None) -> GeneratedLaw:
    """Return the slung-load system's DEA law, with a vehicle's parameter values.

    The law is generated once for any vehicle: its parameters (m_q, m_p, L, J, g) are inputs
    of the compiled function, and the law returned is bound to ``body``'s values
    (:meth:`~offboard.dea.law.GeneratedLaw.bind` gives another vehicle's without new code). A
    cache hit takes milliseconds and imports no symbolic package (the key is the source of
    the modules that derive the law); a miss derives the model, runs the DEA and compiles the
    law (seconds; the model derivation once per machine). The DEA's decisions are made at
    thesis Table 3.1.

    Parameters
    ----------
    body : airframe.Body or airframe.Airframe, optional
        The nominal parameters; default thesis Table 3.1.

    Returns
    -------
    GeneratedLaw
        The compiled law of the extended state (16 + 4 compensator states).
    """
    def build() -> GeneratedLaw:
        from offboard.dea.codegen import compile_system

        system, params = _parametric_system()
        return compile_system(system.f, system.g, system.h, system.x, system.x0, params=params)

    law = _cached("law", GeneratedLaw, build)
    return law.bind(sls_parameters(body or Body(), law.param_names))


#: Outputs (p1, p2, p3, psi) whose tracking error is integrated (thesis 3.12).
INTEGRAL = (True, True, True, False)


def sls_tracking_step() -> TrackingStep | None:
    """Return the compiled tracking step of the slung-load law.

    Error integrals on the load position (:data:`INTEGRAL`); the parameter values are its last
    inputs (``layout.inputs["params"]``, in the order of :attr:`GeneratedLaw.param_names
    <offboard.dea.law.GeneratedLaw.param_names>`); cached as :func:`sls_law`.

    Returns
    -------
    TrackingStep or None
        The step, or None where symengine has no LLVM backend.
    """
    def build() -> TrackingStep | None:
        from offboard.dea.algorithm import dynamic_extension
        from offboard.dea.codegen import generate_tracking_step

        system, params = _parametric_system()
        result = dynamic_extension(system.f, system.g, system.h, system.x, system.x0,
                                   params=params)
        return generate_tracking_step(result, INTEGRAL, system.monitors, cache=False)

    return _cached("step", TrackingStep, build)


@dataclass(frozen=True)
class DEAGains:
    """Per-channel gains: three position chains (order 7 with integral) and yaw (order 2).

    Parameters
    ----------
    position : tuple of ChannelDesign, length 3
        The designs of p1, p2, p3 (7 gains each: the integral gain first).
    yaw : ChannelDesign
        The design of psi (2 gains).
    """

    position: tuple[ChannelDesign, ChannelDesign, ChannelDesign]
    yaw: ChannelDesign

    def describe(self) -> str:
        """Describe the gains and closed-loop poles, as printed at start-up.

        Returns
        -------
        str
            Two lines per channel: settling, overshoot and poles; the gains.
        """
        lines = []
        for name, d in (("x", self.position[0]), ("y", self.position[1]),
                        ("z", self.position[2]), ("yaw", self.yaw)):
            poles = ", ".join(f"{p.real:.3f}{p.imag:+.3f}j" if abs(p.imag) > 1e-9
                              else f"{p.real:.3f}" for p in sorted(d.poles, key=lambda p: p.real))
            lines.append(f"  {name:>3}: settling {d.settling:.2f} s, overshoot "
                         f"{100 * d.overshoot:.1f} %, poles [{poles}]")
            lines.append(f"       K = [{', '.join(f'{k:.6g}' for k in d.K)}]")
        return "\n".join(lines)


def spec_gains(settling: float = 3.0, overshoot: float = 0.15,
               slow_integral: float | None = None) -> DEAGains:
    """Place the poles so each offset response meets the spec (thesis 3.5: 3 s, 15 %).

    Parameters
    ----------
    settling : float
        10 % settling time, s.
    overshoot : float
        Overshoot, a fraction.
    slow_integral : float, optional
        Passed to :func:`~offboard.control.gains.design_channel` for the position channels.

    Returns
    -------
    DEAGains
        The same design on the three position channels, and yaw.
    """
    pos = design_channel(7, settling, overshoot, integral=True, slow_integral=slow_integral)
    yaw = design_channel(2, settling, overshoot, integral=False)
    return DEAGains(position=(pos, pos, pos), yaw=yaw)


def lqr_gains(q: float = 1.0, r: float = 1.0) -> DEAGains:
    """Design LQR gains (Q = q I, R = r) for every channel.

    Parameters
    ----------
    q : float
        State weight.
    r : float
        Input weight.

    Returns
    -------
    DEAGains
        The gains.
    """
    pos = lqr_channel(7, q, r, integral=True)
    return DEAGains(position=(pos, pos, pos), yaw=lqr_channel(2, q, r, integral=False))


@dataclass
class Margins:
    """Distances to the singular points (3.18) at the last step (1 = far, 0 = singular).

    Attributes
    ----------
    det : float
        det Abar.
    thrust : float
        ubar, N.
    cos_theta, cos_beta, cos_phi : float
        The Euler and pendulum angles' margins (3.18a).
    cable_thrust : float
        q . R e3, the scaled a31 of (3.4) (3.18b).
    xi1_minus_g : float
        m/s^2 below free fall of the load (3.18d).
    """

    det: float = math.inf
    thrust: float = math.inf  # N
    cos_theta: float = 1.0
    cos_beta: float = 1.0
    cos_phi: float = 1.0
    cable_thrust: float = 1.0  # q . R e3, the scaled a31 of (3.4)
    xi1_minus_g: float = math.inf  # m/s^2 below free fall of the load (3.18d)


@dataclass
class DEAController:
    """Discrete-time DEA tracking controller with integral action.

    ``ctrl(t, x)`` takes the thesis state (16,) and returns a :class:`ControlOutput`; near a
    singular point of the law it falls back to a level, gravity-compensating hover command
    (flagged ``degraded``) and records why in :attr:`margins` and the output's ``status``.

    Parameters
    ----------
    body : airframe.Body or airframe.Airframe
        Vehicle parameters (the nominal model: the law's parameter inputs take its values).
    trajectory : Trajectory
        y_d(t) as a (4, 7) array.
    rate_hz : float
        The rate at which it is called, Hz: each call advances the compensator xi by one
        nominal period 1/rate_hz, Heun with v_r held, and the error integrals by the measured
        time since the previous call.
    gains : DEAGains, optional
        Default :func:`spec_gains` ().
    min_thrust : float
        Below this thrust (N) the law is considered singular (3.18c).
    compiled_step : bool
        Run each step as one call of the generated tracking step (:func:`sls_tracking_step`)
        where LLVM is available, else in Python around the generated law (the two agree to
        rounding; the tests compare them).
    estimate_mass : bool
        Build the extension's thrust map (the thrust that realizes xi_1, 3.9) on an online
        estimate of the vehicle's mass (:class:`~offboard.control.mass_estimate.MassEstimator`)
        instead of the nominal one; the rest of the law keeps the nominal parameters. That is
        the thesis' plant (its footnote 6: the extension on the true parameters), on which the
        nominal law tracks despite a mass error.

    Attributes
    ----------
    law : GeneratedLaw
        The law (:func:`sls_law`).
    margins : Margins
        Distances to the singular points at the last call.
    xi : list of float
        The compensator states xi_1..xi_4.
    integral : list of float
        The integrals of the load-position errors, m s.
    mass : MassEstimator or None
        The mass estimate (``estimate_mass``), else None.

    Raises
    ------
    ValueError
        When ``rate_hz`` is not > 0.

    Examples
    --------
    >>> from airframe import Body
    >>> from offboard.control.trajectory import hold
    >>> ctrl = DEAController(Body(), hold((0.0, 0.0, 0.0)), rate_hz=250.0)
    >>> x = np.zeros(16)  # thesis state: at rest at the target
    >>> ctrl.reset(0.0, x)
    >>> out = ctrl(0.0, x)
    >>> out.u.round(4), out.degraded  # hover thrust (m_q + m_p) g (N), no torque
    (array([17.2656,  0.    ,  0.    ,  0.    ]), False)
    """

    body: Body | Airframe
    trajectory: Trajectory
    rate_hz: float = 250.0
    gains: DEAGains | None = None
    min_thrust: float = 0.5  # N, below this the law is considered singular (3.18c)
    compiled_step: bool = True  # one generated call per step where LLVM is available
    estimate_mass: bool = False
    law: GeneratedLaw = field(init=False, repr=False)

    def __post_init__(self) -> None:
        """Check the rate, load the law and the tracking step, and allocate the buffers."""
        if isinstance(self.body, Airframe):
            self.body = self.body.body
        if not self.rate_hz > 0:
            raise ValueError(f"rate_hz must be > 0, got {self.rate_hz}")
        self.law = sls_law(self.body)
        if self.law.relative_degrees[-1] != (6, 6, 6, 2):
            raise ValueError(f"unexpected relative degree {self.law.relative_degrees[-1]}")
        self.gains = self.gains or spec_gains()
        self._K = [tuple(float(k) for k in d.K) for d in (*self.gains.position, self.gains.yaw)]
        layout = self.law.layout
        self._n = layout.n_state
        self._in = np.zeros(layout.n_inputs)  # the law's input [xbar, v_r, parameters]
        self._in[layout.n_state + layout.m:] = self.law.params
        self._out = np.empty(layout.size)
        sl = layout.slices
        self._lie, self._u, self._xi_dot = sl["lie"], sl["u"], sl["xi_dot"]
        self._det = sl["det"].start
        # y_d entries the Lie derivatives are compared with: orders 0..5 of p1..p3, 0..1 of psi
        cols = ORDER + 1
        self._yd_lie = itemgetter(*[i * cols + k for i in range(3) for k in range(6)],
                                  3 * cols, 3 * cols + 1)
        self._yd_top = itemgetter(6, cols + 6, 2 * cols + 6, 3 * cols + 2)  # y_d^(r)
        self._step = sls_tracking_step() if self.compiled_step else None
        if self._step is not None:
            si, so = self._step.layout.inputs, self._step.layout.outputs
            # plain float64 buffers: cheaper to fill, call and read than numpy arrays
            inp = [0.0] * si["h"].stop
            inp[si["gains"]] = [k for ks in self._K for k in ks]
            inp[si["h"].start] = 1.0 / self.rate_hz
            inp[si["params"]] = self.law.params
            self._step_in = array.array("d", inp)
            self._step_out = array.array("d", [0.0] * self._step.layout.n_out)
            # the inputs that change each step, [x, xi, ref, integral], lie side by side
            if not (si["ref"].start == layout.n_state and si["integral"].start == si["ref"].stop):
                raise ValueError(f"unexpected tracking-step input layout {si}")
            self._pack_varying = struct.Struct(f"{si['integral'].stop}d").pack_into
            self._step_at = (si["dt"].start, so["u"], so["xi"], so["integral"], so["det"].start,
                             so["monitor"])
            if self._step.layout.n_monitor != 4:
                raise ValueError(f"unexpected tracking-step monitors {self._step.layout}")
            self._ref = itemgetter(*[i * cols + k for i, r in enumerate((6, 6, 6, 2))
                                     for k in range(r + 1)])
        self.mass = None
        if self.estimate_mass:
            b = self.body
            self.mass = MassEstimator(m_q=b.m_q, m_p=b.m_p, L=b.L, g=b.g)
            self._in_mass = self._in.copy()  # the law's input with the estimated mass
            self._m_q_at = layout.n_state + layout.m + self.law.param_names.index("m_q")
        self.margins = Margins()
        hover = self.law.evaluate(np.zeros(layout.n_state))
        self._det_hover = abs(hover.det)  # scale for the det-Abar guard
        self.reset(0.0, np.zeros(16))

    @property
    def hover_thrust(self) -> float:
        """Thrust that holds the whole system still, (m_q + m_p) g, N (m_q estimated or not)."""
        m_q = self.body.m_q if self.mass is None else self.mass.m_hat
        return (m_q + self.body.m_p) * self.body.g

    def reset(self, t: float, x: np.ndarray, xi: np.ndarray | None = None) -> None:
        """Start at a time and state.

        Parameters
        ----------
        t : float
            Time, s.
        x : ndarray, shape (16,)
            Thesis state.
        xi : ndarray, shape (4,), optional
            Compensator states; default the load at rest (xi = 0: no jerk).
        """
        self._t = float(t)
        self.xi = [0.0] * 4 if xi is None else [float(v) for v in np.asarray(xi).reshape(4)]
        self.integral = [0.0] * 3
        self._started = False
        self._u_last: Sequence[float] = (self.hover_thrust, 0.0, 0.0, 0.0)
        if self.mass is not None:
            self.mass.reset()
        self._prepared: tuple[float, list[float], tuple[float, ...] | None] | None = None

    def prepare(self, t: float) -> None:
        """Evaluate the reference for the call at time ``t`` ahead of it.

        E.g. while the next measurement is on its way (a call at another time evaluates its
        own); for the compiled step, also its entries in the step's input order.

        Parameters
        ----------
        t : float
            Time of the next call, s.
        """
        yd = self._reference(t)
        self._prepared = (t, yd, self._ref(yd) if self._step is not None else None)

    def _reference(self, t: float) -> list[float]:
        """y_d(t) (4, 7), flat, row by row."""
        return np.asarray(self.trajectory(t), dtype=float).ravel().tolist()

    def _evaluate(self, xi: list[float], v_r: list[float]) -> list[float]:
        """Return the law's flat output at (x already in the input buffer, ``xi``, ``v_r``)."""
        inp, n = self._in, self._n
        inp[16:n] = xi
        inp[n:n + 4] = v_r
        return self.law.raw(inp, self._out).tolist()

    def __call__(self, t: float, x: np.ndarray | list[float]) -> ControlOutput:
        """Compute (ubar, tau) for the measured state.

        Parameters
        ----------
        t : float
            Time, s.
        x : ndarray or list of float, shape (16,)
            Thesis state; a list of 16 floats is the cheaper form for a control loop.

        Returns
        -------
        ControlOutput
            [ubar (N), tau (N m)], or the hover fallback (``degraded``) for an invalid state or
            near a singular point.
        """
        dt = t - self._t if self._started else 0.0
        self._t = float(t)
        self._started = True
        if type(x) is list and len(x) == 16 and type(x[0]) is float:
            xs = x
        else:
            x = np.asarray(x, dtype=float)
            if x.shape != (16,):
                return self._fallback(x, "invalid state (non-finite or wrong shape)")
            xs = x.tolist()
        if not _all_finite(xs):
            return self._fallback(x, "invalid state (non-finite or wrong shape)")
        if self.mass is not None:
            self.mass.update(dt if dt > 0 else 0.0, xs, self._u_last)
        prepared = self._prepared
        dt = dt if dt > 0 else 0.0
        if prepared is not None and prepared[0] == t:
            yd, ref = prepared[1], prepared[2]
        else:
            yd, ref = self._reference(t), None
        if self._step is not None:
            return self._compiled(x, xs, self._ref(yd) if ref is None else ref, dt)
        self._in[:16] = x
        lie = self._evaluate(self.xi, _ZERO_V)[self._lie]
        e = list(map(sub, lie, self._yd_lie(yd)))
        # integral of the position errors (thesis 3.12)
        i1, i2, i3 = self.integral
        i1, i2, i3 = i1 + dt * e[0], i2 + dt * e[6], i3 + dt * e[12]
        k1, k2, k3, k_yaw = self._K
        f1, f2, f3, f_yaw = self._yd_top(yd)
        v_r = [f1 + sum(map(mul, k1, (i1, *e[0:6]))),
               f2 + sum(map(mul, k2, (i2, *e[6:12]))),
               f3 + sum(map(mul, k3, (i3, *e[12:18]))),
               f_yaw + sum(map(mul, k_yaw, e[18:20]))]
        v_r, note = self._corrected(xs, e, v_r)
        flat = self._evaluate(self.xi, v_r)
        out = self._commit(x, xs, flat[self._u], self._heun_xi(flat[self._xi_dot], v_r),
                           [i1, i2, i3], flat[self._det], flat)
        if note and not out.degraded:
            return ControlOutput(out.u, status=note)
        return out

    def _corrected(self, xs: list[float], e: list[float],
                   v_r: list[float]) -> tuple[list[float], str]:
        """Return the reference input the law is evaluated at, and a note for ``status``.

        The nominal law takes v_r as it is (a learned correction replaces this:
        :class:`offboard.learning.controller.LearnedController`). ``xs``: the state (16,);
        ``e``: the output errors and their derivatives (20,), output by output; ``v_r`` (4,).
        """
        return v_r, ""

    def _compiled(self, x: np.ndarray | list[float], xs: list[float], ref: Sequence[float],
                  dt: float) -> ControlOutput:
        """Run :meth:`__call__` by the generated tracking step: one compiled call.

        ``ref``: the reference entries in the step's input order.
        """
        inp = self._step_in
        dt_at, u, xi, integral, det, margins = self._step_at
        self._pack_varying(inp, 0, *xs, *self.xi, *ref, *self.integral)
        inp[dt_at] = dt
        vals = self._step.raw(inp, self._step_out).tolist()
        return self._commit(x, xs, vals[u], vals[xi], vals[integral], vals[det], vals,
                            vals[margins])

    def _commit(self, x: np.ndarray | list[float], xs: list[float], u: list[float], xi: list[float],
                integral: list[float], det: float, values: list[float],
                margins: Sequence[float] | None = None) -> ControlOutput:
        """Keep the new error integrals and compensator states, and return u or the fallback.

        The integrals are kept when finite, the compensator states when the law can be used
        at x. ``margins``: :func:`_margins` of x when the compiled step gave them.
        """
        if _all_finite(integral):
            self.integral = integral
        if self.mass is not None:
            u = [self._estimated_thrust(xs), *u[1:]]
        reason = self._check(u[0], det, values, _margins(xs) if margins is None else margins)
        if reason:
            return self._fallback(x, reason)
        self.xi = xi
        self._u_last = u
        return ControlOutput(u)

    def _estimated_thrust(self, xs: list[float]) -> float:
        """The extension's thrust at (x, xi) with the estimated mass (it does not depend on v_r)."""
        inp, n = self._in_mass, self._n
        inp[:16] = xs
        inp[16:n] = self.xi
        inp[self._m_q_at] = self.mass.m_hat
        return float(self.law.raw(inp, self._out)[self._u][0])

    def _heun_xi(self, xi_dot: list[float], v_r: list[float]) -> list[float]:
        """Return xi after one period, v_r held (Heun: slope re-evaluated at the Euler guess)."""
        dt = 1.0 / self.rate_hz
        xi = self.xi
        guess = [a + dt * b for a, b in zip(xi, xi_dot, strict=True)]
        slope = self._evaluate(guess, v_r)[self._xi_dot]
        h = 0.5 * dt
        return [a + h * (b + c) for a, b, c in zip(xi, xi_dot, slope, strict=True)]

    def _check(self, thrust: float, det: float, values: list[float],
               margins: Sequence[float]) -> str:
        """Return why the law cannot be used at the state (empty when it can).

        Updates :attr:`margins`. ``values``: the law's outputs, all of which must be finite;
        ``margins``: :func:`_margins` of the state.
        """
        m = self.margins
        m.det = det
        m.thrust = thrust
        ct, cb, cp, m.cable_thrust = margins
        m.cos_theta, m.cos_beta, m.cos_phi = ct, cb, cp
        m.xi1_minus_g = self.body.g - self.xi[0]
        if m.xi1_minus_g < 0.05 * self.body.g:  # the compensator's own state (the law is
            return "thrust near zero: load near free fall (3.18c/d)"  # singular at free fall)
        if not _all_finite(values):
            return "law not finite (singular point)"
        if abs(ct) < 0.1 or abs(cb) < 0.1 or abs(cp) < 0.1:
            return "attitude or cable angle near 90 deg (3.18a, Euler/pendulum singularity)"
        if m.cable_thrust < 0.1:
            return "thrust nearly perpendicular to the cable (3.18b)"
        if m.thrust < self.min_thrust:
            return "thrust near zero: load near free fall (3.18c/d)"
        if abs(m.det) < 1e-3 * self._det_hover:
            return "decoupling matrix nearly singular (det Abar -> 0)"
        return ""

    def _fallback(self, x: np.ndarray | list[float], reason: str) -> ControlOutput:
        """Level, gravity-compensating command (finite for any x) while the law is unusable."""
        x = np.asarray(x, dtype=float)
        u = np.array([self.hover_thrust, 0.0, 0.0, 0.0])
        if x.shape == (16,) and np.all(np.isfinite(x)):
            J = np.asarray(self.body.J)
            u[1:] = -J * (16.0 * np.array([x[5], x[6], 0.0]) + 8.0 * x[13:16])
        self._u_last = u.tolist()
        return ControlOutput(u=u, degraded=True, status=reason)
