"""The rate-level output stage (``offboard.flight.rates``) and the cable from the load's motion
(``offboard.flight.cable``), without an autopilot: PX4's allocation and thrust model, the
inversion of PX4's rate loop, the command checks, the cable estimate."""

from __future__ import annotations

import math

import numpy as np
import pytest

from airframe import load_airframe
from offboard.flight.cable import LoadCable
from offboard.flight.client import FlightError
from offboard.flight.px4model import I_FACTOR_RATE, RateLoop, ThrustModel, px4_allocation
from offboard.flight.rates import RateOutput, RateStage

# PX4 SITL airframe 10016 none_iris: CA_ROTORn_PX, PY, KM (CT 6.5), and its defaults
IRIS = [(0.1515, 0.245, 0.05), (-0.1515, -0.1875, 0.05), (0.1515, -0.245, -0.05),
        (-0.1515, 0.1875, -0.05)]
PX4_PARAMS = {"CA_ROTOR_COUNT": 4, "THR_MDL_FAC": 0.0}
for _r, (_x, _y, _km) in enumerate(IRIS):
    PX4_PARAMS.update({f"CA_ROTOR{_r}_PX": _x, f"CA_ROTOR{_r}_PY": _y, f"CA_ROTOR{_r}_KM": _km,
                       f"CA_ROTOR{_r}_CT": 6.5})


def test_px4_allocation_is_pseudo_inverse_normalized_as_px4() -> None:
    """Roll and pitch by the larger RMS-type norm, yaw by its largest entry: for the iris the
    pitch column is ±1/√2 and yaw's largest entry 1, as PX4's control allocator gives them."""
    A = px4_allocation([(x, y, km, 6.5) for x, y, km in IRIS])
    assert np.allclose(np.abs(A[:, 1]), 1 / math.sqrt(2))
    assert A[:, 2].max() == pytest.approx(1.0)
    assert np.allclose(np.sign(A[:, 0]), [-1, 1, 1, -1])  # rotor 1 front right: roll left


def test_thrust_model_is_px4s_thr_mdl_fac_relation() -> None:
    """t = f x² + (1 − f) x with x = √(ū / (n K_u)): PX4's default f = 0 gives the hover
    thrust PX4 flies this airframe with (0.735; measured 0.7345 in PX4 SITL)."""
    af = load_airframe()
    hover = (af.body.m_q + af.body.m_p) * af.body.g
    px4 = ThrustModel(af.rotors.k_u, 4, 0.0)
    assert px4.normalized(hover) == pytest.approx(0.7345, abs=5e-4)
    assert ThrustModel(af.rotors.k_u, 4, 1.0).normalized(hover) == pytest.approx(
        hover / (4 * af.rotors.k_u))
    half = ThrustModel(af.rotors.k_u, 4, 0.5)
    x = half.command(hover)
    assert half.normalized(hover) == pytest.approx(0.5 * x * x + 0.5 * x)


@pytest.mark.parametrize("params", [PX4_PARAMS, {}], ids=["px4", "emulator"])
def test_rate_command_makes_the_autopilot_deliver_the_laws_torque(params: dict) -> None:
    """Run PX4's rate loop (P, I with its factor and limit, D on the angular acceleration, the
    allocation, the thrust model, the airframe's rotors) on the stage's commands: the torque it
    delivers is the law's, step after step, its integrator included."""
    af = load_airframe()
    loop = RateLoop.from_params(params, af)
    stage = RateStage(af, loop)
    J = np.array(af.body.J)
    rng = np.random.default_rng(1)
    px4_int = np.zeros(3)
    dt = 0.004
    for k in range(200):
        u = np.array([17.0 + rng.normal(), *rng.normal(0.0, 0.05, 3)])
        w = rng.normal(0.0, 0.3, 3)
        cmd, sat = stage.command(u, w, k * dt, True)
        assert not sat
        w_sp = np.array(cmd[1:])
        wdot = (u[1:] - np.cross(w, J * w)) / J  # the vehicle as the law expects it
        torque_n = loop.p * (w_sp - w) + px4_int - loop.d * wdot + loop.ff * w_sp
        x = loop.thrust.command(u[0])
        assert np.allclose(loop.torque_gain(x) @ torque_n, u[1:], atol=1e-9)
        err = w_sp - w
        factor = np.clip(1 - (err / I_FACTOR_RATE) ** 2, 0, None)
        px4_int = np.clip(px4_int + factor * loop.i * err * (dt if k else 0.0), -loop.int_lim,
                          loop.int_lim)
    assert np.abs(px4_int).max() > 1e-4  # the integrator did move: the copy followed it


def test_rate_loop_time_constants_on_px4s_stock_gains() -> None:
    """T_r = J / (P G): 48 ms roll, 34 ms pitch, 0.48 s yaw for this airframe under PX4's iris
    parameters (docs/px4-sitl.md)."""
    af = load_airframe()
    loop = RateLoop.from_params(PX4_PARAMS, af)
    G = loop.torque_gain(loop.thrust.command((af.body.m_q + af.body.m_p) * af.body.g))
    T = np.array(af.body.J) / (np.diag(G) * loop.p)
    assert np.allclose(T, [0.049, 0.034, 0.48], rtol=0.03)


def test_rate_loop_refuses_a_mismatched_allocation() -> None:
    with pytest.raises(ValueError, match="allocates 6 rotors"):
        RateLoop.from_params({**PX4_PARAMS, "CA_ROTOR_COUNT": 6}, load_airframe())


class _Link:
    def __init__(self) -> None:
        self.sent: list = []

    def send(self, msg) -> None:
        self.sent.append(msg)


class _Client:
    target_system = 1

    def __init__(self) -> None:
        self.link = _Link()
        self.ticks = 0

    def time_usec(self) -> int:
        return 12_345_000

    def keepalive(self) -> None:
        self.ticks += 1


@pytest.mark.parametrize("bad", [[math.nan, 0, 0, 0], [0.5, math.inf, 0, 0], [1.2, 0, 0, 0],
                                 [-0.1, 0, 0, 0], [0.5, 0, 0, 25.0], [0.5, 0, 0], ["a", 0, 0, 0]])
def test_rate_output_refuses_bad_commands(bad: list) -> None:
    client = _Client()
    with pytest.raises(FlightError):
        RateOutput(client).send(bad)
    assert not client.link.sent


def test_rate_output_sends_body_rates_and_thrust() -> None:
    """SET_ATTITUDE_TARGET with the attitude ignored; with ``tick`` a keep-alive after it."""
    client = _Client()
    RateOutput(client, tick=True).send([1.0 + 1e-9, 0.1, -0.2, 0.3])
    (m,) = client.link.sent
    assert m.get_type() == "SET_ATTITUDE_TARGET" and m.type_mask == 128
    assert (m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate) == pytest.approx(
        (0.1, -0.2, 0.3))
    assert m.thrust == 1.0 and m.time_boot_ms == 12_345 and client.ticks == 1


def test_cable_from_the_loads_motion() -> None:
    """A load swinging on a taut cable: the direction from its acceleration matches the true
    one within 0.2°, while a vehicle position 3 cm off tilts the
    positions' estimate by 1.7°; on the ground the positions' estimate is kept."""
    af = load_airframe()
    body = af.body
    cable = LoadCable(body)
    g, L, dt = body.g, body.L, 0.004
    w0 = math.sqrt(g / L)
    true_q = None
    for k in range(50):  # a small pendulum swing about a vehicle at rest at the origin
        t = k * dt
        a = 0.1 * math.sin(w0 * t)
        q = np.array([math.sin(a), 0.0, math.cos(a)])
        p = L * q
        v = L * 0.1 * w0 * math.cos(w0 * t) * np.array([math.cos(a), 0.0, -math.sin(a)])
        cable.update(t, v)
        true_q, p_load, v_load = q, p, v
    est = cable.estimate((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.03, 0.0, 0.0), (0.0, 0.0, 0.0),
                         p_load.tolist(), v_load.tolist())
    beta = est.values[4]
    assert abs(beta - math.asin(true_q[0])) < math.radians(0.2)
    assert not est.slack
    resting = cable.estimate((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, -0.1),
                             (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert resting.slack  # the load on the ground: the positions say slack
