"""Newton–Euler equations of the vehicle and its slung load, on plain floats for speed.

The state is a flat sequence of 19 floats (SI units, NED world, FRD body)::

    0-2   vehicle position p_bar        (m)
    3-5   vehicle velocity v_bar        (m/s)
    6-9   attitude quaternion (w,x,y,z) body -> NED
    10-12 body rates omega              (rad/s)
    13-15 load position p               (m)
    16-18 load velocity v               (m/s)

Forces that are not constraint forces: thrust ``-u R e3``, gravity ``+g e3``, the disturbance
``d_q`` on the vehicle, linear drag on both bodies. Constraint forces, solved from the active
constraints at every evaluation (see ``docs/physics.md``): the cable tension ``T`` (pulls the
load towards the vehicle and the vehicle towards the load) when the cable is taut, the ground's
normal force ``N`` on the load (with regularized Coulomb friction) when the load rests on the
ground. A landed vehicle is held by the ground: it has no acceleration and no rotation.
"""

from __future__ import annotations

import array
import math
import struct
from collections.abc import Callable, Iterable, Sequence
from itertools import chain as _chain_iterables
from typing import Any, NamedTuple

STATE_SIZE = 19


class Constants(NamedTuple):
    """Physical constants the equations read, SI units."""

    m_q: float  # vehicle mass, kg
    m_p: float  # load mass, kg
    L: float  # cable length, m
    J1: float  # body inertia about FRD x, kg m^2
    J2: float
    J3: float
    g: float  # gravity along +z (NED down), m/s^2
    drag_q: float  # linear drag coefficient of the vehicle, N s/m
    drag_p: float  # linear drag coefficient of the load, N s/m
    friction: float  # Coulomb friction coefficient between load and ground
    slip_speed: float  # friction regularization speed, m/s (friction is viscous below it)


def derivative(
    s: Sequence[float],
    w: Sequence[float],
    c: Constants,
    taut: bool,
    landed: bool,
    grounded: bool,
    sqrt: Callable = math.sqrt,
) -> tuple[list[float], float, float]:
    """State derivative (19 floats) and the constraint forces ``(T, N)`` (N).

    ``w = (u, tau1, tau2, tau3, dx, dy, dz)``: thrust (N), body torques (N m), disturbance force on
    the vehicle (N, NED). ``taut``: the cable length constraint is active; ``landed``: the vehicle
    is held by the ground; ``grounded``: the load rests on the ground (vertical velocity zero).
    The constraint forces are returned with their signs unchecked; a negative ``T`` or ``N`` tells
    the caller that the constraint would have to push, i.e. that it is about to release.
    ``sqrt`` is the square root used (symbolic when :class:`CompiledTautStep` builds its code).
    """
    xq, yq, zq, vqx, vqy, vqz, qw, qx, qy, qz, wx, wy, wz, xp, yp, zp, vpx, vpy, vpz = s
    u, t1, t2, t3, dx, dy, dz = w
    m_q, m_p, L, J1, J2, J3, g, cq, cp, mu, slip = c

    # thrust direction R e3 (third column of the rotation matrix)
    b1 = 2.0 * (qx * qz + qw * qy)
    b2 = 2.0 * (qy * qz - qw * qx)
    b3 = 1.0 - 2.0 * (qx * qx + qy * qy)
    Fqx = dx - u * b1 - cq * vqx
    Fqy = dy - u * b2 - cq * vqy
    Fqz = dz - u * b3 - cq * vqz + m_q * g
    Fpx = -cp * vpx
    Fpy = -cp * vpy
    Fpz = m_p * g - cp * vpz

    ip = 1.0 / m_p
    iq = 0.0 if landed else 1.0 / m_q
    T = N = nx = ny = nz = gx = gy = 0.0
    if grounded:
        # ground force on the load per newton of normal force: (gx, gy, -1)
        vh = sqrt(vpx * vpx + vpy * vpy)
        k = mu / (vh if vh > slip else slip)
        gx = -k * vpx
        gy = -k * vpy
    if taut:
        rx, ry, rz = xp - xq, yp - yq, zp - zq
        rn = sqrt(rx * rx + ry * ry + rz * rz)
        nx, ny, nz = rx / rn, ry / rn, rz / rn
        ux, uy, uz = vpx - vqx, vpy - vqy, vpz - vqz
        # n . (a_p - a_q) = -|r_dot|^2 / |r|  (second derivative of |r|^2 = L^2)
        rhs = (
            ip * (nx * Fpx + ny * Fpy + nz * Fpz)
            - iq * (nx * Fqx + ny * Fqy + nz * Fqz)
            + (ux * ux + uy * uy + uz * uz) / rn
        )
        if grounded:
            # rows: (ip + iq) T - ip (n.gdir) N = rhs ;  nz T + N = Fpz  (a_pz = 0)
            ng = nx * gx + ny * gy - nz
            T = (rhs + ip * ng * Fpz) / (ip + iq + ip * ng * nz)
            N = Fpz - nz * T
        else:
            T = rhs / (ip + iq)
    elif grounded:
        N = Fpz

    apx = ip * (Fpx - T * nx + N * gx)
    apy = ip * (Fpy - T * ny + N * gy)
    apz = ip * (Fpz - T * nz - N)
    if landed:
        return (
            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
             vpx, vpy, vpz, apx, apy, apz],
            T,
            N,
        )  # fmt: skip
    return (
        [
            vqx,
            vqy,
            vqz,
            iq * (Fqx + T * nx),
            iq * (Fqy + T * ny),
            iq * (Fqz + T * nz),
            0.5 * (-qx * wx - qy * wy - qz * wz),
            0.5 * (qw * wx + qy * wz - qz * wy),
            0.5 * (qw * wy + qz * wx - qx * wz),
            0.5 * (qw * wz + qx * wy - qy * wx),
            (t1 - (J3 - J2) * wy * wz) / J1,
            (t2 - (J1 - J3) * wz * wx) / J2,
            (t3 - (J2 - J1) * wx * wy) / J3,
            vpx,
            vpy,
            vpz,
            apx,
            apy,
            apz,
        ],
        T,
        N,
    )


def rk4_step(
    s: Sequence[float],
    h: float,
    w: Sequence[float],
    c: Constants,
    taut: bool,
    landed: bool,
    grounded: bool,
    k1: Sequence[float],
    sqrt: Callable = math.sqrt,
) -> list[float]:
    """One classical Runge–Kutta step of length ``h`` (s) with the constraint set held fixed.

    ``k1`` is the derivative at ``s`` (the caller has it from choosing the constraint set).
    """
    h2 = 0.5 * h
    mode = (c, taut, landed, grounded, sqrt)
    k2 = derivative([a + h2 * b for a, b in zip(s, k1, strict=False)], w, *mode)[0]
    k3 = derivative([a + h2 * b for a, b in zip(s, k2, strict=False)], w, *mode)[0]
    k4 = derivative([a + h * b for a, b in zip(s, k3, strict=False)], w, *mode)[0]
    h6, h3 = h / 6.0, h / 3.0
    return [
        a + h6 * (b1 + b4) + h3 * (b2 + b3)
        for a, b1, b2, b3, b4 in zip(s, k1, k2, k3, k4, strict=False)
    ]


def normalize_quaternion(s: list[float], sqrt: Callable = math.sqrt) -> None:
    """Renormalize the attitude quaternion s[6:10] in place."""
    qw, qx, qy, qz = s[6:10]
    qn = 1.0 / sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    s[6:10] = [qw * qn, qx * qn, qy * qn, qz * qn]


def project_onto_cable(s: list[float], c: Constants, *, vehicle_fixed: bool = False,
                       jerk_only_if_separating: bool = False,
                       sqrt: Callable = math.sqrt) -> bool:
    """Put the bodies back on ``|r| = L`` along the cable, in inverse proportion to their masses,
    and take out their relative velocity along it with equal and opposite impulses (in place).

    ``vehicle_fixed``: the vehicle is held by the ground (infinite mass). With
    ``jerk_only_if_separating`` the impulse is applied only when the bodies move apart (the
    tightening jerk of a slack cable). Returns whether the impulse was applied.
    """
    rx, ry, rz = s[13] - s[0], s[14] - s[1], s[15] - s[2]
    rn = sqrt(rx * rx + ry * ry + rz * rz)
    nx, ny, nz = rx / rn, ry / rn, rz / rn
    ip = 1.0 / c.m_p
    iq = 0.0 if vehicle_fixed else 1.0 / c.m_q
    ik = 1.0 / (ip + iq)
    e = (rn - c.L) * ik
    ep, eq = ip * e, iq * e
    s[0:3] = [s[0] + eq * nx, s[1] + eq * ny, s[2] + eq * nz]
    s[13:16] = [s[13] - ep * nx, s[14] - ep * ny, s[15] - ep * nz]
    vr = nx * (s[16] - s[3]) + ny * (s[17] - s[4]) + nz * (s[18] - s[5])
    if jerk_only_if_separating and not vr > 0.0:
        return False
    jp, jq = ip * vr * ik, iq * vr * ik
    s[3:6] = [s[3] + jq * nx, s[4] + jq * ny, s[5] + jq * nz]
    s[16:19] = [s[16] - jp * nx, s[17] - jp * ny, s[18] - jp * nz]
    return True


def settle_taut(s: Sequence[float], c: Constants, sqrt: Callable = math.sqrt) -> list[float]:
    """The end of a substep on a taut cable, both bodies airborne (see ``docs/physics.md``):
    the quaternion renormalized and the bodies projected onto the cable constraint. This is the
    common case of :meth:`sim_bridge.physics.SlungLoadPlant.step`'s event handling, as the
    compiled step evaluates it."""
    s = list(s)
    normalize_quaternion(s, sqrt)
    project_onto_cable(s, c, sqrt=sqrt)
    return s


# ---------------------------------------------------------------------- compiled taut step
# Inputs of the compiled function: state (19), input w (7), step h, then the constants it reads.
_CONST_FIELDS = ("m_q", "m_p", "L", "J1", "J2", "J3", "g", "drag_q", "drag_p")
_N_IN = STATE_SIZE + 7 + 1 + len(_CONST_FIELDS)
_PACK_SW = struct.Struct(f"{STATE_SIZE + 8}d")  # state, input w and h, packed into a buffer
_PACK_W = struct.Struct("7d")  # input w alone
_CHECKS = struct.Struct("4d")  # the checks after chained substeps (see _build_taut_steps)
_W_OFFSET = STATE_SIZE * 8  # its byte offset in the buffer
_compiled: dict[int, Any] = {}  # the process-wide compiled functions by substeps per call
MAX_CHAINED = 8  # most substeps one compiled call takes


def _build_taut_steps(k: int) -> Any:
    """Compile (symengine, LLVM, common subexpressions) ``k`` RK4 substeps on a taut cable in
    flight, each followed by :func:`settle_taut`. Inputs: the state (19), the input w of each
    substep (7 each), h, the constants. Outputs, for ``k == 1``: the new state (19), the other
    inputs unchanged (so that the output of one substep is the input of the next) and the
    tension at the start of the substep; for ``k > 1``: the state after each substep and the
    tension at its start (20 per substep), then the sum of the tensions and of both bodies'
    heights (z), the least tension and the greatest heights (4). One substep takes about 0.2 s
    to build, four 0.3 s.
    """
    import symengine as se

    n_w = 7 * k
    syms = se.symbols(f"x0:{STATE_SIZE + n_w + 1 + len(_CONST_FIELDS)}")
    s = list(syms[:STATE_SIZE])
    h = syms[STATE_SIZE + n_w]
    c = Constants(*syms[STATE_SIZE + n_w + 1:], friction=0.0, slip_speed=1.0)
    outputs = []
    for i in range(k):
        w = syms[STATE_SIZE + 7 * i:STATE_SIZE + 7 * (i + 1)]
        k1, T, _ = derivative(s, w, c, True, False, False, se.sqrt)
        s = settle_taut(rk4_step(s, h, w, c, True, False, False, k1, se.sqrt), c, se.sqrt)
        outputs += [*s, T]
    if k == 1:
        outputs[STATE_SIZE:STATE_SIZE] = syms[STATE_SIZE:]
    else:  # what CompiledTautStep.whole checks: NaN anywhere in them, their extremes
        T, zq, zp = outputs[19::20], outputs[2::20], outputs[15::20]
        outputs += [se.Add(*T, *zq, *zp), se.Min(*T), se.Max(*zq), se.Max(*zp)]
    # chained substeps build in a quarter of the time at opt_level 2, and run as fast
    return se.Lambdify(list(syms), outputs, backend="llvm", cse=True,
                       opt_level=3 if k == 1 else 2)


def compiled_taut_function(k: int = 1) -> Any | None:
    """The compiled function of ``k`` chained taut-cable substeps (built once per process; the
    airframe's constants are inputs), or None where symengine has no LLVM backend."""
    if k not in _compiled:
        from symengine.lib import symengine_wrapper

        have = getattr(symengine_wrapper, "have_llvm", False)
        _compiled[k] = _build_taut_steps(k) if have else None
    return _compiled[k]


def chain_length(n: int) -> int:
    """Substeps per compiled call for ``n`` substeps a step: the largest divisor of ``n`` up
    to :data:`MAX_CHAINED` (a call costs about the same for one substep or several, while its
    build time grows with them)."""
    return max(d for d in range(1, min(n, MAX_CHAINED) + 1) if n % d == 0)


Substeps = list[tuple[list[float], float]]  # (state after a substep, tension at its start)
_flatten = _chain_iterables.from_iterable


class CompiledTautStep:
    """Substeps of the common flight case — cable taut, neither body touching the ground — as
    compiled calls of :func:`rk4_step` then :func:`settle_taut`: ``chain`` substeps a call
    (see :func:`chain_length`) while that many are left, one a call after that.

    :meth:`run` stops before the first substep that has an event it does not handle (the cable
    would push, a body reaches the ground, a non-finite value); the caller takes the general
    path from there, starting again from the last accepted state.
    """

    def __init__(self, c: Constants, chain: int = 1) -> None:
        single = compiled_taut_function(1)
        if single is None:
            raise RuntimeError("symengine has no LLVM backend")
        self._fn = single.unsafe_real
        consts = [float(getattr(c, name)) for name in _CONST_FIELDS]
        # one substep a call: the state stays in two buffers that take turns as input and output
        self._a = array.array("d", [0.0] * 27 + consts + [0.0])
        self._b = array.array("d", self._a)
        self.chain = chain
        if chain > 1:
            self._chained = compiled_taut_function(chain).unsafe_real
            self._pack_chain = struct.Struct(f"{STATE_SIZE + 7 * chain + 1}d").pack_into
            self._in = array.array("d", [0.0] * (STATE_SIZE + 7 * chain + 1) + consts)
            self._out = array.array("d", [0.0] * (20 * chain + 4))
            self._last_at, self._checks_at = 20 * (chain - 1), 8 * 20 * chain

    def run(self, s: Sequence[float], w: Sequence[float], h: float, n: int, z_legs: float,
            z_load: float, inputs: Sequence[Sequence[float]] | None = None,
            every: bool = False) -> tuple[int, Substeps]:
        """Up to ``n`` substeps of ``h`` s from ``s`` under input ``w``, each accepted only if the
        tension at its start is >= 0 and it ends with the vehicle above ``z_legs`` and the load
        above ``z_load`` (NED). ``inputs``: the input of each substep where it changes from one
        to the next (motor lag; ``inputs[0]`` is ``w``). Returns how many were accepted and,
        for each of them (``every``) or for the last alone, the state after it (19) and the
        tension at its start."""
        k, done, out = self.chain, 0, []
        event = False
        while k > 1 and n - done >= k and not event:
            ws = _flatten(inputs[done:done + k]) if inputs is not None else tuple(w) * k
            taken = self._chain(s, ws, h, z_legs, z_load, out if every else None)
            done += taken
            event = taken < k
            s = self._last if taken else s
        if done < n and not event:
            rest = inputs[done:] if inputs is not None else None
            done += self._singles(s, rest[0] if rest else w, h, n - done, z_legs, z_load, rest,
                                  out if every else None)
        if not every and done:
            out.append((self._last, self._last_T))
        return done, out

    def whole(self, s: Sequence[float], w: Sequence[float], h: float, z_legs: float,
              z_load: float) -> tuple[list[float], float] | None:
        """:attr:`chain` substeps of ``h`` s from ``s`` under the steady input ``w`` in one call:
        the state after the last (19) and the tension at its start, or None when one of them
        fails :meth:`run`'s checks (the caller then takes them one by one). The checks of all
        substeps at once (computed in the same call): no NaN among the tensions and heights,
        then their extremes."""
        a, b = self._in, self._out
        self._pack_chain(a, 0, *s, *(w * self.chain), h)
        self._chained(a, b)
        total, least_T, top_q, top_p = _CHECKS.unpack_from(b, self._checks_at)
        if total == total and least_T >= 0.0 and top_q < z_legs and top_p < z_load:
            return b[self._last_at:self._last_at + STATE_SIZE].tolist(), b[self._last_at + 19]
        return None

    def _chain(self, s: Sequence[float], ws: Iterable[float], h: float, z_legs: float,
               z_load: float, out: Substeps | None) -> int:
        """One call of :attr:`chain` substeps with the inputs ``ws`` (7 a substep, one after
        the other); how many of them passed (their results in ``out`` when given, the last in
        ``_last``, ``_last_T``)."""
        a, b = self._in, self._out
        self._pack_chain(a, 0, *s, *ws, h)
        self._chained(a, b)
        taken = 0
        for i in range(0, 20 * self.chain, 20):
            T = b[i + 19]
            if not (T >= 0.0 and b[i + 2] < z_legs and b[i + 15] < z_load):
                break
            taken += 1
            if out is not None:
                out.append((b[i:i + STATE_SIZE].tolist(), T))
        if taken:
            i = 20 * (taken - 1)
            self._last, self._last_T = b[i:i + STATE_SIZE].tolist(), b[i + 19]
        return taken

    def _singles(self, s: Sequence[float], w: Sequence[float], h: float, n: int,
                 z_legs: float, z_load: float, inputs: Sequence[Sequence[float]] | None,
                 out: Substeps | None) -> int:
        """Up to ``n`` substeps, one compiled call each; how many passed (as :meth:`_chain`)."""
        a, b, fn = self._a, self._b, self._fn
        _PACK_SW.pack_into(a, 0, *s, *w, h)
        done = 0
        while done < n:
            if done and inputs is not None:
                _PACK_W.pack_into(a, _W_OFFSET, *inputs[done])
            fn(a, b)
            T = b[_N_IN]
            if not (T >= 0.0 and b[2] < z_legs and b[15] < z_load):
                break
            a, b = b, a
            done += 1
            self._last_T = T
            if out is not None:
                out.append((a[:STATE_SIZE].tolist(), T))
        if done:
            self._last = a[:STATE_SIZE].tolist()
        return done
