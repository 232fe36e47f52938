"""The quadrotor mixer (thesis eq. 2.4): W̃ ∈ [0,1]⁴ ↔ (ū, τ), with PX4's geometry and signs.

Conventions (see ``docs/mixer.md``): FRD body frame; rotor thrust along −b3 with magnitude
``K_u W̃ᵢ²``; ū is the total thrust magnitude (N, positive up); τ = (τ1, τ2, τ3) is the torque
about b1, b2, b3 (N·m), τ = Σ rᵢ × fᵢ plus the rotors' reaction torques ``±K_τ W̃ᵢ²``. Motor order
and spin are PX4's: quad X 1 front-right CCW, 2 rear-left CCW, 3 front-left CW, 4 rear-right CW;
quad + 1 right CCW, 2 left CCW, 3 front CW, 4 rear CW (CCW seen from above). A CCW rotor's
reaction torque on the body is clockwise seen from above, i.e. +τ3 (PX4: CA_ROTORn_KM > 0).

The inverse works in y = W̃² space, where the map is linear (y = B⁻¹ u), desaturates in closed
form with the priorities thrust > roll/pitch > yaw, then takes W̃ = √y.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import NamedTuple

import numpy as np

from airframe import Rotors

#: Spin of motors 1..4 seen from above: +1 counter-clockwise (PX4 KM > 0), −1 clockwise.
ROTOR_SPIN: tuple[int, int, int, int] = (1, 1, -1, -1)
_EPS = 1e-12  # tolerance on W̃² ∈ [0, 1] for a request to count as reachable


def rotor_angles_deg(rotors: Rotors) -> tuple[float, float, float, float]:
    """Return the azimuth of motors 1..4 from b1 (front) towards b2 (right), PX4 order.

    Quad X uses the arm angle Θ (``arm_angle_deg``): 1 at Θ, 2 at 180°+Θ, 3 at −Θ, 4 at 180°−Θ.
    Quad + puts the arms on the body axes (1 right, 2 left, 3 front, 4 rear) and ignores Θ.

    Parameters
    ----------
    rotors : airframe.Rotors
        Rotor geometry.

    Returns
    -------
    tuple of float, shape (4,)
        Azimuths, degrees.
    """
    if rotors.configuration == "+":
        return (90.0, 270.0, 0.0, 180.0)
    t = rotors.arm_angle_deg
    return (t, 180.0 + t, -t, 180.0 - t)


def rotor_positions(rotors: Rotors) -> np.ndarray:
    """Return the rotor hub positions in the FRD body frame, PX4 motor order.

    Parameters
    ----------
    rotors : airframe.Rotors
        Rotor geometry.

    Returns
    -------
    ndarray, shape (4, 3)
        Hub positions, m; row i is motor i + 1.
    """
    ang = np.radians(rotor_angles_deg(rotors))
    ell = rotors.arm_length
    return np.column_stack([ell * np.cos(ang), ell * np.sin(ang), np.zeros(4)])


def effectiveness_matrix(rotors: Rotors) -> np.ndarray:
    """Build the effectiveness matrix B: [ū (N), τ1, τ2, τ3 (N·m, FRD)] = B · [W̃1², …, W̃4²].

    Column i is rotor i's contribution at W̃ᵢ = 1: thrust fᵢ = −K_u b3 at rᵢ gives ū = K_u and
    τ = rᵢ × fᵢ = K_u (−yᵢ, xᵢ, 0); the reaction torque adds ``spin · K_τ`` about b3.

    Parameters
    ----------
    rotors : airframe.Rotors
        Rotor geometry and constants.

    Returns
    -------
    ndarray, shape (4, 4)
        B; rows in N (thrust) and N·m (torques).
    """
    r = rotor_positions(rotors)
    ku, kt = rotors.k_u, rotors.k_tau
    return np.vstack([
        np.full(4, ku),
        -ku * r[:, 1],
        ku * r[:, 0],
        kt * np.asarray(ROTOR_SPIN, dtype=float),
    ])


class MixResult(NamedTuple):
    """What the mixer sends and what it achieves.

    Attributes
    ----------
    W : ndarray, shape (4,)
        Normalized commands W̃, always finite and in [0, 1].
    pwm_us : ndarray, shape (4,)
        Pulse widths W_min + W̃ (W_max − W_min), µs.
    achieved : ndarray, shape (4,)
        forward(W) = [ū (N), τ1, τ2, τ3 (N·m)] actually produced.
    deficit : ndarray, shape (4,)
        achieved − requested per axis, zero where the request was met (not finite where the
        request was not).
    saturated : bool
        The request was not met exactly.
    nonfinite_input : bool
        The request held NaN/inf; the output is then all motors at W̃ = 0.
    thrust_scale, roll_pitch_scale, yaw_scale : float
        The factors in [0, 1] the desaturation kept of the requested thrust, (τ1, τ2) and τ3.
    """

    W: np.ndarray
    pwm_us: np.ndarray
    achieved: np.ndarray
    deficit: np.ndarray
    saturated: bool
    nonfinite_input: bool
    thrust_scale: float
    roll_pitch_scale: float
    yaw_scale: float


def _desaturate(base: list[float], d: list[float], e: list[float]) -> tuple[float, float]:
    """Largest s ∈ [0, 1], then largest t ∈ [0, 1], with 0 ≤ base + s·d + t·e ≤ 1 (4 motors).

    base is feasible. Each motor bounds t between lines in s; s is feasible while every upper
    line stays above every lower line, which gives s in closed form (a 2-variable LP).
    """
    for b, di, ei in zip(base, d, e, strict=True):
        if not -_EPS <= b + di + ei <= 1.0 + _EPS:
            break
    else:
        return 1.0, 1.0  # reachable as requested (rounding at the bounds is clipped later)
    ups = [(1.0, 0.0)]  # t <= p + q s
    los = [(0.0, 0.0)]  # t >= p + q s
    s_max = 1.0
    for b, di, ei in zip(base, d, e, strict=True):
        lo, hi = -b, 1.0 - b
        if ei > 0.0:
            ups.append((hi / ei, -di / ei))
            los.append((lo / ei, -di / ei))
        elif ei < 0.0:
            ups.append((lo / ei, -di / ei))
            los.append((hi / ei, -di / ei))
        elif di > 0.0:
            s_max = min(s_max, hi / di)
        elif di < 0.0:
            s_max = min(s_max, lo / di)
    for pu, qu in ups:
        for pl, ql in los:
            m = qu - ql
            if m < 0.0:
                s_max = min(s_max, (pu - pl) / -m)
    s = max(s_max, 0.0)
    t = min(p + q * s for p, q in ups)
    return s, max(t, 0.0)


class Mixer:
    """Precomputed mixer for one rotor set; :func:`forward` and :func:`inverse` cache these.

    Parameters
    ----------
    rotors : airframe.Rotors
        Rotor geometry and constants.

    Attributes
    ----------
    B : ndarray, shape (4, 4)
        The :func:`effectiveness_matrix`.
    thrust_max : float
        Thrust of all four rotors at W̃ = 1, N.
    """

    def __init__(self, rotors: Rotors) -> None:
        self.rotors = rotors
        self.B = effectiveness_matrix(rotors)
        A = np.linalg.inv(self.B)
        # per motor: its row of B⁻¹ (the y = W̃² it needs per unit thrust, roll, pitch, yaw)
        self._columns = [tuple(float(v) for v in row) for row in A]
        self._B_rows = [[float(v) for v in row] for row in self.B]
        self.thrust_max = float(self.B[0].sum())
        # Caps larger than anything reachable: scaling a request down to them changes nothing
        # (only its direction matters once it is out of reach) and keeps B⁻¹·u from overflowing.
        self._rp_cap = 4.0 * rotors.k_u * rotors.arm_length
        self._yaw_cap = 4.0 * rotors.k_tau
        self.pwm_min = rotors.pwm_min
        self.pwm_span = rotors.pwm_max - rotors.pwm_min

    def forward(self, W: np.ndarray) -> np.ndarray:
        """Compute the thrust and torque that commands produce.

        Parameters
        ----------
        W : ndarray, shape (4,)
            Normalized commands W̃, clipped to [0, 1] as an ESC saturates.

        Returns
        -------
        ndarray, shape (4,)
            [ū (N), τ1, τ2, τ3 (N·m)].
        """
        w = np.clip(W, 0.0, 1.0)
        return self.B @ (w * w)

    def pwm(self, W: np.ndarray) -> np.ndarray:
        """Convert normalized commands to PWM pulse widths.

        Parameters
        ----------
        W : ndarray, shape (4,)
            Normalized commands W̃.

        Returns
        -------
        ndarray, shape (4,)
            Pulse widths, µs.
        """
        return self.pwm_min + np.asarray(W, dtype=float) * self.pwm_span

    def _desaturated(self, u0: float, u1: float, u2: float, u3: float
                     ) -> tuple[list[float], float, float, float]:
        """Return y = W̃² (4,) for a finite request, desaturated (see :func:`inverse`).

        Also returns what it kept of the request: the thrust, the factor of (τ1, τ2) and the
        factor of τ3.
        """
        # 1. Thrust: clipped to what four rotors can give, never traded for torque.
        thrust = u0 if 0.0 <= u0 <= self.thrust_max else min(max(u0, 0.0), self.thrust_max)
        # 2. Roll/pitch: the largest common scale s of (τ1, τ2) for which some yaw scale
        #    t ∈ [0, 1] fits on top of the thrust; 3. yaw: the largest t given s.
        n = math.hypot(u1, u2)
        c = self._rp_cap / n if n > self._rp_cap else 1.0
        cap = self._yaw_cap
        t3 = u3 if -cap <= u3 <= cap else min(max(u3, -cap), cap)
        cols = self._columns
        r1, r2 = u1 * c, u2 * c
        (a0, b0, c0, d0), (a1, b1, c1, d1), (a2, b2, c2, d2), (a3, b3, c3, d3) = cols
        y0 = a0 * thrust + b0 * r1 + c0 * r2 + d0 * t3
        y1 = a1 * thrust + b1 * r1 + c1 * r2 + d1 * t3
        y2 = a2 * thrust + b2 * r1 + c2 * r2 + d2 * t3
        y3 = a3 * thrust + b3 * r1 + c3 * r2 + d3 * t3
        lo, hi = -_EPS, 1.0 + _EPS
        if lo <= y0 <= hi and lo <= y1 <= hi and lo <= y2 <= hi and lo <= y3 <= hi:
            # reachable as requested (rounding just outside [0, 1] clipped)
            if not (0.0 <= y0 <= 1.0 and 0.0 <= y1 <= 1.0 and 0.0 <= y2 <= 1.0
                    and 0.0 <= y3 <= 1.0):
                y0, y1, y2, y3 = (min(max(v, 0.0), 1.0) for v in (y0, y1, y2, y3))
            return [y0, y1, y2, y3], thrust, c, t3 / u3 if u3 != 0.0 else 1.0
        base = [a_t * thrust for a_t, _, _, _ in cols]
        d = [a_r * r1 + a_p * r2 for _, a_r, a_p, _ in cols]
        e = [a_y * t3 for _, _, _, a_y in cols]
        s, t = _desaturate(base, d, e)
        y = [min(max(b + s * di + t * ei, 0.0), 1.0) for b, di, ei in zip(base, d, e, strict=True)]
        return y, thrust, s * c, t * t3 / u3 if u3 != 0.0 else 1.0

    def commands(self, u: np.ndarray | list[float]) -> tuple[list[float], bool]:
        """Compute the commands for a request, as plain floats.

        :meth:`inverse`'s ``W`` and ``saturated`` alone: the per-step path of a flight (nothing
        but plain floats).

        Parameters
        ----------
        u : ndarray or list of float, shape (4,)
            Requested [ū (N), τ1, τ2, τ3 (N·m)].

        Returns
        -------
        W : list of float
            The commands W̃ (4 floats in [0, 1]); NaN or inf anywhere in ``u`` gives all
            motors 0.
        saturated : bool
            Whether the request was not met exactly.
        """
        u0, u1, u2, u3 = u.tolist() if type(u) is np.ndarray else (float(v) for v in u)
        if not (math.isfinite(u0) and math.isfinite(u1) and math.isfinite(u2)
                and math.isfinite(u3)):
            return [0.0, 0.0, 0.0, 0.0], True
        (y0, y1, y2, y3), thrust, rp_scale, yaw_scale = self._desaturated(u0, u1, u2, u3)
        sqrt = math.sqrt
        return ([sqrt(y0), sqrt(y1), sqrt(y2), sqrt(y3)],
                thrust != u0 or rp_scale < 1.0 or yaw_scale < 1.0)

    def inverse(self, u: np.ndarray) -> MixResult:
        """Compute the commands for a request, desaturated as :func:`inverse` documents.

        Parameters
        ----------
        u : ndarray, shape (4,)
            Requested [ū (N), τ1, τ2, τ3 (N·m)].

        Returns
        -------
        MixResult
            The commands W̃ and what they achieve.
        """
        u0, u1, u2, u3 = u.tolist() if type(u) is np.ndarray else (float(v) for v in u)
        if not (math.isfinite(u0) and math.isfinite(u1) and math.isfinite(u2)
                and math.isfinite(u3)):
            W = np.zeros(4)
            achieved = self.forward(W)
            return MixResult(W, self.pwm(W), achieved, achieved - np.array([u0, u1, u2, u3]),
                             True, True, 0.0, 0.0, 0.0)
        y, thrust, rp_scale, yaw_scale = self._desaturated(u0, u1, u2, u3)
        y0, y1, y2, y3 = y
        w0, w1, w2, w3 = W = list(map(math.sqrt, y))
        (a0, a1, a2, a3) = achieved = [r0 * y0 + r1 * y1 + r2 * y2 + r3 * y3
                                       for r0, r1, r2, r3 in self._B_rows]
        pwm_min, span = self.pwm_min, self.pwm_span
        # one array, four rows: W, pwm, achieved, deficit
        rows = np.array([*W, pwm_min + w0 * span, pwm_min + w1 * span, pwm_min + w2 * span,
                         pwm_min + w3 * span, *achieved, a0 - u0, a1 - u1, a2 - u2,
                         a3 - u3]).reshape(4, 4)
        thrust_scale = thrust / u0 if u0 != 0.0 else 1.0
        saturated = thrust != u0 or rp_scale < 1.0 or yaw_scale < 1.0
        return MixResult(rows[0], rows[1], rows[2], rows[3], saturated, False, thrust_scale,
                         rp_scale if u1 != 0.0 or u2 != 0.0 else 1.0, yaw_scale)


@lru_cache(maxsize=32)
def mixer_for(rotors: Rotors) -> Mixer:
    """Return the cached :class:`Mixer` of a rotor set.

    Parameters
    ----------
    rotors : airframe.Rotors
        Rotor geometry and constants (frozen, hence a cache key).

    Returns
    -------
    Mixer
        The mixer, built on first use.

    Examples
    --------
    >>> from airframe import Rotors
    >>> mixer = mixer_for(Rotors())  # quad X, K_u = 8 N per rotor
    >>> mixer.thrust_max
    32.0
    >>> W, saturated = mixer.commands([16.0, 0.0, 0.0, 0.0])
    >>> [round(w, 4) for w in W], saturated
    ([0.7071, 0.7071, 0.7071, 0.7071], False)
    """
    return Mixer(rotors)


def forward(W: np.ndarray, rotors: Rotors) -> np.ndarray:
    """Compute the thrust and torque that normalized commands produce.

    Parameters
    ----------
    W : ndarray, shape (4,)
        Normalized commands W̃, clipped to [0, 1].
    rotors : airframe.Rotors
        Rotor geometry and constants.

    Returns
    -------
    ndarray, shape (4,)
        [ū (N), τ1, τ2, τ3 (N·m)].
    """
    return mixer_for(rotors).forward(W)


def inverse(u: np.ndarray, rotors: Rotors) -> MixResult:
    """Compute the normalized commands for a requested thrust and torque.

    Desaturation priorities: (1) thrust ū, clipped to [0, 4 K_u]; (2) roll/pitch (τ1, τ2),
    scaled by one common factor so their direction is kept; (3) yaw τ3 gets the room left.

    Parameters
    ----------
    u : ndarray, shape (4,)
        Requested [ū (N), τ1, τ2, τ3 (N·m)]. NaN or inf anywhere gives all motors W̃ = 0 and
        ``nonfinite_input=True``.
    rotors : airframe.Rotors
        Rotor geometry and constants.

    Returns
    -------
    MixResult
        The commands W̃ and what they achieve.

    Examples
    --------
    >>> from airframe import Rotors
    >>> result = inverse(np.array([16.0, 0.0, 0.0, 0.0]), Rotors())
    >>> result.W.round(4), result.saturated
    (array([0.7071, 0.7071, 0.7071, 0.7071]), False)
    >>> result = inverse(np.array([40.0, 0.0, 0.0, 0.0]), Rotors())  # beyond 4 K_u = 32 N
    >>> result.W, result.saturated, result.thrust_scale
    (array([1., 1., 1., 1.]), True, 0.8)
    """
    return mixer_for(rotors).inverse(u)


def pwm_us(W: np.ndarray, rotors: Rotors) -> np.ndarray:
    """Convert normalized commands to PWM pulse widths W = W_min + W̃ (W_max − W_min).

    Parameters
    ----------
    W : ndarray, shape (4,)
        Normalized commands W̃.
    rotors : airframe.Rotors
        Rotors, for ``pwm_min`` and ``pwm_max``.

    Returns
    -------
    ndarray, shape (4,)
        Pulse widths, µs.
    """
    return mixer_for(rotors).pwm(W)
