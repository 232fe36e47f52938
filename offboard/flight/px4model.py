"""PX4's thrust model and rate controller as the client models them from the autopilot's
parameters (:data:`RATE_PARAMS`): what the rate-level stage inverts (the equations:
:mod:`offboard.flight.rates`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from airframe import Airframe
from mixer.mixer import effectiveness_matrix

_AXES = ("ROLL", "PITCH", "YAW")
_INT_LIM = ("MC_RR_INT_LIM", "MC_PR_INT_LIM", "MC_YR_INT_LIM")
MAX_ROTORS = 8
#: The autopilot parameters the stage reads (those an autopilot does not have take PX4's
#: defaults, see :meth:`RateLoop.from_params`).
RATE_PARAMS: tuple[str, ...] = (
    ("THR_MDL_FAC", "CA_ROTOR_COUNT", *_INT_LIM)
    + tuple(f"MC_{a}RATE_{g}" for a in _AXES for g in ("P", "I", "D", "FF", "K"))
    + tuple(f"CA_ROTOR{i}_{k}" for i in range(MAX_ROTORS) for k in ("PX", "PY", "KM", "CT"))
)
#: PX4's defaults (mc_rate_control, control_allocator parameter files) of gains a PX4 reports
#: but an autopilot without them may leave out.
PX4_DEFAULTS: dict[str, float] = {
    "MC_ROLLRATE_FF": 0.0, "MC_PITCHRATE_FF": 0.0, "MC_YAWRATE_FF": 0.0,
    "MC_ROLLRATE_K": 1.0, "MC_PITCHRATE_K": 1.0, "MC_YAWRATE_K": 1.0,
    "MC_ROLLRATE_P": 0.15, "MC_PITCHRATE_P": 0.15, "MC_YAWRATE_P": 0.2,
    "MC_ROLLRATE_I": 0.2, "MC_PITCHRATE_I": 0.2, "MC_YAWRATE_I": 0.1,
    "MC_ROLLRATE_D": 0.003, "MC_PITCHRATE_D": 0.003, "MC_YAWRATE_D": 0.0,
    "MC_RR_INT_LIM": 0.3, "MC_PR_INT_LIM": 0.3, "MC_YR_INT_LIM": 0.3,
}
I_FACTOR_RATE = math.radians(400.0)  # PX4: the integrator's gain falls as 1 − (e / this)²


@dataclass(frozen=True)
class ThrustModel:
    """PX4's collective thrust normalization for a rotor set K_u W̃² (:mod:`offboard.flight.rates`).

    Parameters
    ----------
    k_u : float
        Thrust of one rotor at command 1, N.
    rotors : int
        Number of rotors.
    thr_mdl_fac : float
        PX4's THR_MDL_FAC f in [0, 1].
    """

    k_u: float
    rotors: int
    thr_mdl_fac: float

    def command(self, thrust: float) -> float:
        """The motor command x of each rotor for a collective thrust, equal shares.

        Parameters
        ----------
        thrust : float
            ū, N.

        Returns
        -------
        float
            x = √(ū / (n K_u)) (above 1 when ū is beyond the rotors; 0 for ū ≤ 0).
        """
        return math.sqrt(max(thrust, 0.0) / (self.rotors * self.k_u))

    def normalized(self, thrust: float) -> float:
        """PX4's normalized collective thrust t for a collective thrust.

        Parameters
        ----------
        thrust : float
            ū, N.

        Returns
        -------
        float
            t = f x² + (1 − f) x, not clipped.
        """
        x = self.command(thrust)
        f = self.thr_mdl_fac
        return f * x * x + (1.0 - f) * x

    def slope(self, x: float) -> float:
        """d(x²)/dt at motor command x: how a rotor's relative thrust (W̃², thrust / K_u) grows
        with PX4's relative command t there.

        Parameters
        ----------
        x : float
            Motor command.

        Returns
        -------
        float
            2 x / (1 − f + 2 f x).
        """
        f = self.thr_mdl_fac
        return 2.0 * x / max(1.0 - f + 2.0 * f * x, 1e-6)


@dataclass(frozen=True)
class RateLoop:
    """The autopilot's rate controller and torque allocation as the client models them.

    Parameters
    ----------
    p, i, d, ff : ndarray (3,)
        Rate-loop gains per body axis (roll, pitch, yaw), normalized torque per rad/s (``i``:
        per rad; ``d``: per rad/s²), ``MC_*RATE_K`` applied.
    int_lim : ndarray (3,)
        The integrator's limit, normalized torque.
    allocation : ndarray (n, 3)
        Each rotor's relative command t per unit of normalized torque on each axis.
    torque_map : ndarray (3, n)
        The airframe's torque (N·m) per rotor relative thrust W̃² (:func:`mixer.mixer.
        effectiveness_matrix` rows τ1..τ3).
    thrust : ThrustModel
        The thrust normalization (also sets how t becomes W̃²).
    """

    p: np.ndarray
    i: np.ndarray
    d: np.ndarray
    ff: np.ndarray
    int_lim: np.ndarray
    allocation: np.ndarray
    torque_map: np.ndarray
    thrust: ThrustModel

    @classmethod
    def from_params(cls, params: Mapping[str, float], airframe: Airframe) -> RateLoop:
        """The model from the autopilot's parameters.

        A PX4 reports ``CA_ROTOR_COUNT`` and its rotor geometry ``CA_ROTORn_PX/PY/KM/CT``:
        the allocation is PX4's (moment CT (r × a) − CT KM a, thrust CT a, a = (0, 0, −1);
        the pseudo-inverse; roll and pitch columns divided by the larger of
        √(‖col‖² / (k / 2)), k the rotors that act, yaw by its largest entry, thrust by its
        mean magnitude), and THR_MDL_FAC its thrust model. An autopilot without them (the
        emulated one) normalizes as it documents: torque ±1 on an axis is the airframe's full
        differential authority there, thrust 1 all motors at full command, linear in newtons.
        Gains it leaves out take :data:`PX4_DEFAULTS`.

        Parameters
        ----------
        params : mapping of str to float
            What the autopilot answered
            (:func:`offboard.flight.params.read_params`).
        airframe : Airframe
            The vehicle (its rotors: K_u, K_τ, geometry).

        Returns
        -------
        RateLoop
            The model.

        Raises
        ------
        ValueError
            When the parameters describe no usable allocation for this airframe.
        """
        get = {**PX4_DEFAULTS, **params}.get
        k = np.array([get(f"MC_{a}RATE_K") for a in _AXES], float)
        p, i, d = (k * np.array([get(f"MC_{a}RATE_{g}") for a in _AXES], float)
                   for g in ("P", "I", "D"))
        ff = np.array([get(f"MC_{a}RATE_FF") for a in _AXES], float)  # not scaled by K
        lim = np.array([get(n) for n in _INT_LIM], float)
        B = effectiveness_matrix(airframe.rotors)
        n = B.shape[1]
        if "CA_ROTOR_COUNT" in params:
            count = int(params["CA_ROTOR_COUNT"])
            if count != n:
                raise ValueError(f"the autopilot allocates {count} rotors, the airframe has {n}")
            allocation = px4_allocation([(get(f"CA_ROTOR{r}_PX", 0.0), get(f"CA_ROTOR{r}_PY", 0.0),
                                          get(f"CA_ROTOR{r}_KM", 0.05), get(f"CA_ROTOR{r}_CT", 6.5))
                                         for r in range(n)])
            f = float(get("THR_MDL_FAC", 0.0))
        else:
            authority = np.clip(B[1:], 0.0, None).sum(axis=1)  # N·m at torque 1
            allocation = np.linalg.inv(B)[:, 1:] * authority
            f = 1.0
        if not (0.0 <= f <= 1.0 and np.all(np.isfinite(allocation))):
            raise ValueError(f"no usable thrust model or allocation (THR_MDL_FAC {f})")
        loop = cls(p, i, d, ff, lim, allocation, B[1:], ThrustModel(airframe.rotors.k_u, n, f))
        if not p.min() > 0 or abs(np.linalg.det(loop.torque_gain(0.5))) < 1e-12:
            raise ValueError("the autopilot's rate loop has no authority on some axis")
        return loop

    def torque_gain(self, x: float) -> np.ndarray:
        """G: the physical torque per unit of normalized torque at motor command x.

        Parameters
        ----------
        x : float
            The rotors' common motor command.

        Returns
        -------
        ndarray (3, 3)
            N·m per normalized torque, body FRD.
        """
        return self.thrust.slope(x) * (self.torque_map @ self.allocation)


def px4_allocation(rotors: Sequence[tuple[float, float, float, float]]) -> np.ndarray:
    """PX4's normalized allocation of torque to rotors (``ControlAllocationPseudoInverse``
    with roll, pitch and yaw normalized, as for a multicopter).

    Parameters
    ----------
    rotors : sequence of (px, py, km, ct)
        Each rotor's position (m, FRD), moment ratio and thrust coefficient, in PX4's order.

    Returns
    -------
    ndarray (n, 3)
        Each rotor's relative command per unit of normalized roll, pitch and yaw torque.
    """
    axis = np.array([0.0, 0.0, -1.0])
    E = np.zeros((6, len(rotors)))
    for j, (px, py, km, ct) in enumerate(rotors):
        E[:3, j] = ct * np.cross([px, py, 0.0], axis) - ct * km * axis
        E[3:, j] = ct * axis
    mix = np.linalg.pinv(E)

    def rp_scale(col: np.ndarray) -> float:
        acting = int(np.sum(np.abs(col) > 1e-3))
        return math.sqrt(float(col @ col) / (acting / 2.0)) if acting else 1.0

    rp = max(rp_scale(mix[:, 0]), rp_scale(mix[:, 1]))
    yaw = float(mix[:, 2].max())
    return mix[:, :3] / np.array([rp, rp, yaw if yaw > 0 else 1.0])

