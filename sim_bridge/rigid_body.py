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
from collections.abc import Callable, Sequence
from itertools import chain
from typing import Any, NamedTuple

STATE_SIZE = 19
#: where each part of the state is (see the module docstring)
VEHICLE_POSITION, VEHICLE_VELOCITY, QUATERNION, BODY_RATES, LOAD_POSITION, LOAD_VELOCITY = (
    slice(0, 3), slice(3, 6), slice(6, 10), slice(10, 13), slice(13, 16), slice(16, 19))


class Constants(NamedTuple):
    """Physical constants the equations read, SI units.

    Attributes
    ----------
    m_q : float
        Vehicle mass, kg.
    m_p : float
        Load mass, kg.
    L : float
        Cable length, m.
    J1, J2, J3 : float
        Body inertia about FRD x, y, z, kg·m^2.
    g : float
        Gravity along +z (NED down), m/s^2.
    drag_q : float
        Linear drag coefficient of the vehicle, N·s/m.
    drag_p : float
        Linear drag coefficient of the load, N·s/m.
    friction : float
        Coulomb friction coefficient between load and ground (dimensionless).
    slip_speed : float
        Friction regularization speed, m/s (friction is viscous below it).
    """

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
    """State derivative (19 floats) and the constraint forces ``(T, N)``.

    The constraint forces are returned with their signs unchecked; a negative ``T`` or ``N`` tells
    the caller that the constraint would have to push, i.e. that it is about to release.

    Parameters
    ----------
    s : sequence of float, length 19
        The state, in the order of the module docstring (m, m/s, quaternion, rad/s).
    w : sequence of float, length 7
        ``(u, tau1, tau2, tau3, dx, dy, dz)``: thrust (N), body torques (N·m, FRD), disturbance
        force on the vehicle (N, NED).
    c : Constants
        The physical constants.
    taut : bool
        The cable length constraint is active.
    landed : bool
        The vehicle is held by the ground.
    grounded : bool
        The load rests on the ground (vertical velocity zero).
    sqrt : callable
        The square root used (symbolic when :class:`CompiledTautStep` builds its code).

    Returns
    -------
    ds : list of float, length 19
        The state's time derivative (m/s, m/s^2, quaternion rate 1/s, rad/s^2).
    T : float
        Cable tension, N (0 when not taut).
    N : float
        Ground's normal force on the load, N (0 when not grounded).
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
    """One classical Runge–Kutta step of length ``h`` with the constraint set held fixed.

    Parameters
    ----------
    s : sequence of float, length 19
        The state at the start of the step (order of the module docstring).
    h : float
        Step length, s.
    w : sequence of float, length 7
        The input held over the step, as :func:`derivative`'s ``w`` (N, N·m, N).
    c : Constants
        The physical constants.
    taut, landed, grounded : bool
        The constraint set, as :func:`derivative`'s.
    k1 : sequence of float, length 19
        The derivative at ``s`` (the caller has it from choosing the constraint set).
    sqrt : callable
        The square root used.

    Returns
    -------
    list of float, length 19
        The state after ``h``.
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
    """Renormalize the attitude quaternion s[6:10] in place.

    Parameters
    ----------
    s : list of float, length 19
        The state (order of the module docstring); modified in place.
    sqrt : callable
        The square root used.
    """
    qw, qx, qy, qz = s[6:10]
    qn = 1.0 / sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    s[6:10] = [qw * qn, qx * qn, qy * qn, qz * qn]


def project_onto_cable(s: list[float], c: Constants, *, vehicle_fixed: bool = False,
                       jerk_only_if_separating: bool = False,
                       sqrt: Callable = math.sqrt) -> bool:
    """Put the bodies back on ``|r| = L`` along the cable and take out their relative velocity.

    The positions move in inverse proportion to the masses; the relative velocity along the
    cable is removed with equal and opposite impulses (in place).

    Parameters
    ----------
    s : list of float, length 19
        The state (order of the module docstring); modified in place.
    c : Constants
        The physical constants (``m_q``, ``m_p`` in kg, ``L`` in m are read).
    vehicle_fixed : bool
        The vehicle is held by the ground (infinite mass).
    jerk_only_if_separating : bool
        Apply the impulse only when the bodies move apart (the tightening jerk of a slack
        cable); the positions are projected either way.
    sqrt : callable
        The square root used.

    Returns
    -------
    bool
        Whether the impulse was applied.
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
    """The end of a substep on a taut cable, both bodies airborne (see ``docs/physics.md``).

    The quaternion is renormalized and the bodies projected onto the cable constraint. This is
    the common case of :meth:`sim_bridge.physics.SlungLoadPlant.step`'s event handling, as the
    compiled step evaluates it.

    Parameters
    ----------
    s : sequence of float, length 19
        The state after the RK4 substep (not modified).
    c : Constants
        The physical constants.
    sqrt : callable
        The square root used (symbolic when the compiled step is built).

    Returns
    -------
    list of float, length 19
        The settled state.
    """
    s = list(s)
    normalize_quaternion(s, sqrt)
    project_onto_cable(s, c, sqrt=sqrt)
    return s


# ---------------------------------------------------------------------- compiled taut step
# The compiled function of k chained substeps reads the state (19), the input w of each substep
# (7 each), the substep h and the constants _CONST_FIELDS. It writes, for each substep, the state
# after it and the tension at its start (SUBSTEP_OUT numbers), then the checks of all k at once
# (CHECKS_OUT numbers): the sum of the tensions and heights (NaN if any of them is), the least
# tension and the greatest heights (NED z) of the vehicle and of the load.
_CONST_FIELDS = ("m_q", "m_p", "L", "J1", "J2", "J3", "g", "drag_q", "drag_p")
SUBSTEP_OUT = STATE_SIZE + 1
TENSION = STATE_SIZE  # where the tension is in a substep's outputs
Z_VEHICLE, Z_LOAD = VEHICLE_POSITION.start + 2, LOAD_POSITION.start + 2  # heights (NED z)
CHECKS_OUT = 4
MAX_CHAINED = 8  # most substeps one compiled call takes
_compiled: dict[int, Any] = {}  # the process-wide compiled functions by substeps per call


def _build_taut_steps(k: int) -> Any:
    """Compile (symengine, LLVM, common subexpressions) ``k`` RK4 substeps on a taut cable in
    flight, each followed by :func:`settle_taut` (inputs and outputs as above). One substep
    takes about 0.2 s to build, four 0.3 s."""
    import symengine as se

    syms = se.symbols(f"x0:{STATE_SIZE + 7 * k + 1 + len(_CONST_FIELDS)}")
    s = list(syms[:STATE_SIZE])
    h = syms[STATE_SIZE + 7 * k]
    c = Constants(*syms[STATE_SIZE + 7 * k + 1:], friction=0.0, slip_speed=1.0)
    outputs, tensions, z_vehicle, z_load = [], [], [], []
    for i in range(k):
        w = syms[STATE_SIZE + 7 * i:STATE_SIZE + 7 * (i + 1)]
        k1, T, _ = derivative(s, w, c, True, False, False, se.sqrt)
        s = settle_taut(rk4_step(s, h, w, c, True, False, False, k1, se.sqrt), c, se.sqrt)
        outputs += [*s, T]
        tensions.append(T)
        z_vehicle.append(s[Z_VEHICLE])
        z_load.append(s[Z_LOAD])
    outputs += [se.Add(*tensions, *z_vehicle, *z_load), se.Min(*tensions), se.Max(*z_vehicle),
                se.Max(*z_load)]
    # chained substeps build in a quarter of the time at opt_level 2, and run as fast
    return se.Lambdify(list(syms), outputs, backend="llvm", cse=True,
                       opt_level=3 if k == 1 else 2)


def compiled_taut_function(k: int = 1) -> Any | None:
    """The compiled function of ``k`` chained taut-cable substeps.

    Built once per process; the airframe's constants are inputs.

    Parameters
    ----------
    k : int
        Substeps per call (1 to :data:`MAX_CHAINED`).

    Returns
    -------
    symengine.Lambdify or None
        The function, or None where symengine has no LLVM backend. Its inputs: the state (19),
        each substep's ``w`` (7 each), the substep (s) and the constants; its outputs: each
        substep's state and the tension at its start (:data:`SUBSTEP_OUT` numbers each), then
        :data:`CHECKS_OUT` checks of all ``k``.
    """
    if k not in _compiled:
        from symengine.lib import symengine_wrapper

        have = getattr(symengine_wrapper, "have_llvm", False)
        _compiled[k] = _build_taut_steps(k) if have else None
    return _compiled[k]


def chain_length(n: int) -> int:
    """Substeps per compiled call for ``n`` substeps a step.

    A call costs about the same for one substep or several, while its build time grows with
    them.

    Parameters
    ----------
    n : int
        Substeps per step (>= 1).

    Returns
    -------
    int
        The largest divisor of ``n`` up to :data:`MAX_CHAINED`.
    """
    return max(d for d in range(1, min(n, MAX_CHAINED) + 1) if n % d == 0)


Substeps = list[tuple[list[float], float]]  # (state after a substep, tension at its start)


class CompiledTautStep:
    """Substeps of the common flight case — cable taut, neither body touching the ground — as
    compiled calls of :func:`rk4_step` then :func:`settle_taut`, ``chain`` substeps a call (see
    :func:`chain_length`).

    Parameters
    ----------
    c : Constants
        The plant's constants.
    chain : int
        Substeps per compiled call.
    """

    def __init__(self, c: Constants, chain: int = 1) -> None:
        fn = compiled_taut_function(chain)
        if fn is None:
            raise RuntimeError("symengine has no LLVM backend")
        self._fn = fn.unsafe_real
        self.chain = chain
        n_in = STATE_SIZE + 7 * chain + 1
        self._pack = struct.Struct(f"{n_in}d").pack_into
        self._in = array.array("d", [0.0] * n_in + [float(getattr(c, f)) for f in _CONST_FIELDS])
        self._out = array.array("d", [0.0] * (SUBSTEP_OUT * chain + CHECKS_OUT))
        self._checks = SUBSTEP_OUT * chain

    def run(self, s: Sequence[float], inputs: Sequence[Sequence[float]], h: float,
            z_legs: float, z_load: float, every: bool = False) -> tuple[int, Substeps]:
        """One call: :attr:`chain` substeps, accepted up to the first that fails a check (the
        tension at its start must be >= 0 and, at its end, the vehicle above ``z_legs`` and the
        load above ``z_load``, which NaN fails too). The caller takes the general path from
        there.

        Parameters
        ----------
        s : sequence of float, shape (19,)
            The state before the first substep.
        inputs : sequence of sequence of float, shape (chain, 7)
            The input ``w`` of each substep (:func:`derivative`).
        h : float
            The substep, s.
        z_legs, z_load : float
            NED heights (m) the vehicle's centre of mass and the load must stay above.
        every : bool
            Return the state after each accepted substep, not only after the last.

        Returns
        -------
        accepted : int
            How many substeps passed.
        states : list of (list of float, float)
            The state after a substep (19) and the tension at its start (N): of each accepted
            substep with ``every``, else of the last alone (empty when none passed).
        """
        b = self._out
        self._pack(self._in, 0, *s, *chain.from_iterable(inputs), h)
        self._fn(self._in, b)
        total, least_T, top_vehicle, top_load = b[self._checks:]
        if total == total and least_T >= 0.0 and top_vehicle < z_legs and top_load < z_load:
            passed = self.chain  # all at once: the usual case
        else:
            passed = next((j for j in range(self.chain) if not self._passes(j, z_legs, z_load)),
                          self.chain)
        if every:
            return passed, [self._substep(j) for j in range(passed)]
        return passed, [self._substep(passed - 1)] if passed else []

    def _substep(self, j: int) -> tuple[list[float], float]:
        """Substep ``j`` of the last call: the state after it and the tension at its start."""
        at = SUBSTEP_OUT * j
        return self._out[at:at + STATE_SIZE].tolist(), self._out[at + TENSION]

    def _passes(self, j: int, z_legs: float, z_load: float) -> bool:
        """Substep ``j`` of the last call passes :meth:`run`'s checks."""
        at, b = SUBSTEP_OUT * j, self._out
        return b[at + TENSION] >= 0.0 and b[at + Z_VEHICLE] < z_legs and b[at + Z_LOAD] < z_load
