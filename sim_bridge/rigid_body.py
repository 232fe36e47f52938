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

import math
from collections.abc import Sequence
from typing import NamedTuple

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
) -> tuple[list[float], float, float]:
    """State derivative (19 floats) and the constraint forces ``(T, N)`` (N).

    ``w = (u, tau1, tau2, tau3, dx, dy, dz)``: thrust (N), body torques (N m), disturbance force on
    the vehicle (N, NED). ``taut``: the cable length constraint is active; ``landed``: the vehicle
    is held by the ground; ``grounded``: the load rests on the ground (vertical velocity zero).
    The constraint forces are returned with their signs unchecked; a negative ``T`` or ``N`` tells
    the caller that the constraint would have to push, i.e. that it is about to release.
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
        vh = math.sqrt(vpx * vpx + vpy * vpy)
        k = mu / (vh if vh > slip else slip)
        gx = -k * vpx
        gy = -k * vpy
    if taut:
        rx, ry, rz = xp - xq, yp - yq, zp - zq
        rn = math.sqrt(rx * rx + ry * ry + rz * rz)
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
) -> list[float]:
    """One classical Runge–Kutta step of length ``h`` (s) with the constraint set held fixed.

    ``k1`` is the derivative at ``s`` (the caller has it from choosing the constraint set).
    """
    h2 = 0.5 * h
    mode = (c, taut, landed, grounded)
    k2 = derivative([a + h2 * b for a, b in zip(s, k1, strict=False)], w, *mode)[0]
    k3 = derivative([a + h2 * b for a, b in zip(s, k2, strict=False)], w, *mode)[0]
    k4 = derivative([a + h * b for a, b in zip(s, k3, strict=False)], w, *mode)[0]
    h6, h3 = h / 6.0, h / 3.0
    return [
        a + h6 * (b1 + b4) + h3 * (b2 + b3)
        for a, b1, b2, b3, b4 in zip(s, k1, k2, k3, k4, strict=False)
    ]
