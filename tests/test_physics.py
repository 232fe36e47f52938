"""The simulator's slung-load plant: conservation, constraint, hybrid cable, ground, robustness."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from airframe import Airframe, load_airframe
from sim_bridge.physics import SlungLoadPlant, clamp_motor_commands, clamp_motor_list
from sim_bridge.rigid_body import compiled_taut_function

AF = load_airframe()
M_Q, M_P, L, G = AF.body.m_q, AF.body.m_p, AF.body.L, AF.body.g
J = np.array(AF.body.J)


def airframe(**body: float) -> Airframe:
    return dataclasses.replace(AF, body=dataclasses.replace(AF.body, **body))


def energy(p: SlungLoadPlant, g: float) -> float:
    """Kinetic + potential energy (J); NED, so the height is -z."""
    s = p.state
    vq, vp, w = s.vehicle_velocity, s.load_velocity, s.body_rates
    ke = 0.5 * (M_Q * vq @ vq + M_P * vp @ vp + w @ (J * w))
    return ke - g * (M_Q * s.vehicle_position[2] + M_P * s.load_position[2])


def momentum(p: SlungLoadPlant) -> np.ndarray:
    s = p.state
    return M_Q * s.vehicle_velocity + M_P * s.load_velocity


def cable_length(p: SlungLoadPlant) -> float:
    return float(np.linalg.norm(p.load_position() - p.vehicle_position()))


def random_thesis_state(rng: np.random.Generator) -> np.ndarray:
    x = np.zeros(16)
    x[0:3] = rng.uniform(-3, 3, 3)
    x[3:7] = rng.uniform(-1.2, 1.2, 4)  # alpha, beta, phi, theta
    x[7] = rng.uniform(-3, 3)
    x[8:16] = rng.uniform(-2, 2, 8)
    return x


@pytest.mark.parametrize("g", [0.0, G])
def test_unforced_motion_keeps_length_energy_and_momentum(g: float) -> None:
    plant = SlungLoadPlant(airframe(g=g) if g == 0.0 else AF, ground_z=None)
    plant.set_thesis_state(random_thesis_state(np.random.default_rng(1)))
    e0, m0 = energy(plant, g), momentum(plant)
    worst_len = 0.0
    for _ in range(500):
        plant.step(0.004, wrench=[0.0, 0.0, 0.0, 0.0])
        assert plant.state.cable_taut
        worst_len = max(worst_len, abs(cable_length(plant) - L))
    t = plant.t
    assert worst_len < 1e-12
    assert abs(energy(plant, g) - e0) < 1e-9 * max(1.0, abs(e0))
    np.testing.assert_allclose(momentum(plant), m0 + (M_Q + M_P) * g * t * np.array([0, 0, 1]),
                               atol=1e-9)  # fmt: skip


def test_hover_trim_is_an_equilibrium() -> None:
    plant = SlungLoadPlant(ground_z=None)
    plant.reset_hover((1.0, -2.0, -5.0), yaw=0.7)
    x0 = plant.thesis_state()
    assert x0[7] == pytest.approx(0.7)
    for _ in range(1250):
        plant.step(0.004)
    np.testing.assert_allclose(plant.thesis_state(), x0, atol=1e-9)
    assert plant.cable_tension() == pytest.approx(M_P * G, rel=1e-12)
    np.testing.assert_allclose(plant.specific_force(), [0.0, 0.0, -G], atol=1e-9)


def test_constraint_and_unit_quaternion_kept_under_aggressive_input() -> None:
    rng = np.random.default_rng(2)
    plant = SlungLoadPlant(ground_z=None)
    plant.reset_hover((0.0, 0.0, 0.0))
    for _ in range(500):
        u = [rng.uniform(5.0, 30.0), *rng.uniform(-0.3, 0.3, 3)]
        plant.step(0.004, wrench=u, d_q=rng.uniform(-2, 2, 3))
        if plant.state.cable_taut:
            assert abs(cable_length(plant) - L) < 1e-12
            r = (plant.load_position() - plant.vehicle_position()) / L
            assert abs(r @ (plant.load_velocity() - plant.vehicle_velocity())) < 1e-12
        else:
            assert cable_length(plant) <= L
        assert abs(np.linalg.norm(plant.quaternion()) - 1.0) < 1e-14
    assert np.all(np.isfinite(plant.thesis_state()))


def test_tightening_jerk_conserves_momentum_and_loses_energy() -> None:
    plant = SlungLoadPlant(airframe(g=0.0), ground_z=None)
    state = dataclasses.replace(
        plant.state,
        vehicle_position=np.zeros(3), vehicle_velocity=np.array([0.0, 0.1, -1.0]),
        load_position=np.array([0.0, 0.0, 0.5 * L]), load_velocity=np.array([0.2, 0.0, 1.0]),
        body_rates=np.zeros(3), cable_taut=False,
    )  # fmt: skip
    plant.set_state(state)
    assert not plant.state.cable_taut
    e0, m0 = energy(plant, 0.0), momentum(plant)
    mu = M_Q * M_P / (M_Q + M_P)
    while not plant.state.cable_taut:
        n = (plant.load_position() - plant.vehicle_position()) / cable_length(plant)
        v_sep = n @ (plant.load_velocity() - plant.vehicle_velocity())
        plant.step(0.001, wrench=[0.0, 0.0, 0.0, 0.0])
        assert plant.t < 1.0
    np.testing.assert_allclose(momentum(plant), m0, atol=1e-12)
    loss = e0 - energy(plant, 0.0)
    assert loss == pytest.approx(0.5 * mu * v_sep**2, rel=0.02)
    n = (plant.load_position() - plant.vehicle_position()) / L
    assert abs(n @ (plant.load_velocity() - plant.vehicle_velocity())) < 1e-12
    assert cable_length(plant) == pytest.approx(L, abs=1e-12)


def test_cable_goes_slack_when_it_would_have_to_push() -> None:
    plant = SlungLoadPlant(ground_z=None)
    plant.reset_hover((0.0, 0.0, 0.0))
    plant.step(0.004, wrench=[0.0, 0.0, 0.0, 0.0], d_q=[0.0, 0.0, 20.0])  # vehicle pushed down
    assert not plant.state.cable_taut
    assert plant.cable_tension() == 0.0
    for _ in range(50):
        plant.step(0.004)
    assert cable_length(plant) < L - 0.01


def test_landed_vehicle_stays_put_without_thrust() -> None:
    plant = SlungLoadPlant()
    s0 = plant.state
    assert s0.vehicle_landed and s0.load_grounded and not s0.cable_taut
    assert s0.vehicle_position[2] == pytest.approx(-plant.leg_height)
    for _ in range(250):
        plant.step(0.004, motors=[0.0, 0.0, 0.0, 0.0], d_q=[0.5, -0.5, 0.0])
    s = plant.state
    np.testing.assert_array_equal(s.vehicle_position, s0.vehicle_position)
    np.testing.assert_array_equal(s.load_position, s0.load_position)
    np.testing.assert_array_equal(s.vehicle_velocity, np.zeros(3))
    assert s.vehicle_landed and s.load_grounded
    np.testing.assert_allclose(plant.specific_force(), [0.0, 0.0, -G], atol=1e-12)


def test_take_off_lifts_the_load_and_landing_puts_both_down() -> None:
    plant = SlungLoadPlant()
    W = math.sqrt(1.25 * (M_Q + M_P) * G / (4 * AF.rotors.k_u))  # 25 % more than total weight
    lifted_at = None
    for k in range(500):
        plant.step(0.004, motors=[W] * 4)
        s = plant.state
        assert s.vehicle_position[2] <= -plant.leg_height + 1e-12
        assert s.load_position[2] <= 0.0
        if lifted_at is None and not s.load_grounded:
            lifted_at = k
            assert s.cable_taut
    assert not plant.state.vehicle_landed
    assert lifted_at is not None and plant.load_position()[2] < -1.0
    for _ in range(2000):  # motors off: both fall back, nothing goes through the ground
        plant.step(0.004, motors=[0.0] * 4)
        assert plant.vehicle_position()[2] <= -plant.leg_height + 1e-12
        assert plant.load_position()[2] <= 0.0
    s = plant.state
    assert s.vehicle_landed and s.load_grounded
    np.testing.assert_allclose(s.vehicle_velocity, 0.0, atol=1e-12)
    np.testing.assert_allclose(s.load_velocity, 0.0, atol=0.02)


def test_bad_motor_commands_are_clamped_never_integrated() -> None:
    for bad in ([math.nan, math.inf, -math.inf, 1.5], (math.nan, math.inf, -math.inf, 1.5)):
        safe, changed = clamp_motor_commands(bad)  # lists, and tuples as decoded records hold
        np.testing.assert_array_equal(safe, [0.0, 1.0, 0.0, 1.0])
        assert changed == 4
    assert clamp_motor_list((0.25, 0.5, 0.75, 1.0)) == ([0.25, 0.5, 0.75, 1.0], 0)
    plant = SlungLoadPlant(ground_z=None)
    plant.reset_hover((0.0, 0.0, 0.0))
    for k in range(250):
        bad = [math.nan, math.inf, -1e9, 0.5] if k % 2 else [1e300, math.nan, 0.4, -math.inf]
        plant.step(0.004, motors=bad)
    assert plant.motor_commands_clamped == 250 * 3
    assert np.all(np.isfinite(plant.thesis_state()))
    assert np.all((plant.state.motors >= 0.0) & (plant.state.motors <= 1.0))
    with pytest.raises(ValueError, match="wrench"):
        plant.step(0.004, wrench=[math.nan, 0.0, 0.0, 0.0])


def test_motor_lag_is_first_order() -> None:
    tau = 0.05
    af = dataclasses.replace(AF, rotors=dataclasses.replace(AF.rotors, time_constant=tau))
    plant = SlungLoadPlant(af)
    plant.step(0.001, motors=[0.2, 0.4, 0.6, 0.8])
    for _ in range(int(round(tau / 0.001)) - 1):
        plant.step(0.001)  # the command is held and keeps going through the lag
    expected = np.array([0.2, 0.4, 0.6, 0.8]) * (1 - math.exp(-1))
    np.testing.assert_allclose(plant.state.motors, expected, rtol=1e-9)


def test_thesis_state_round_trip_and_derivative_matches_integration() -> None:
    rng = np.random.default_rng(3)
    plant = SlungLoadPlant(ground_z=None)
    compared = 0
    for _ in range(40):
        x = random_thesis_state(rng)
        plant.set_thesis_state(x)
        np.testing.assert_allclose(plant.thesis_state(), x, atol=1e-12)
        u = [rng.uniform(5, 30), *rng.uniform(-0.5, 0.5, 3)]
        d = rng.uniform(-2, 2, 3)
        xdot = plant.thesis_xdot(x, u, d)
        h = 1e-6
        plant.step(h, wrench=u, d_q=d)
        if not plant.state.cable_taut:  # the tension there would be compressive: released
            continue
        compared += 1
        fd = (plant.thesis_state() - x) / h
        np.testing.assert_allclose(fd, xdot, atol=1e-4 * (1 + np.abs(xdot).max()))
    assert compared >= 20


def test_bad_setup_is_refused() -> None:
    with pytest.raises(ValueError, match="physics_rate_hz"):
        SlungLoadPlant(physics_rate_hz=500.0)
    plant = SlungLoadPlant()
    with pytest.raises(ValueError, match="below the ground"):
        plant.reset_hover((0.0, 0.0, 1.0))
    with pytest.raises(ValueError, match="beyond the cable"):
        plant.reset_landed(load_offset=(2.0, 0.0))


def plant_vector(p: SlungLoadPlant) -> np.ndarray:
    s = p.state
    return np.concatenate([s.vehicle_position, s.vehicle_velocity, s.quaternion, s.body_rates,
                           s.load_position, s.load_velocity, [s.tension]])


@pytest.mark.skipif(compiled_taut_function() is None, reason="symengine without LLVM")
def test_compiled_taut_step_equals_the_python_equations() -> None:
    """Random taut states and inputs, 4 substeps each: the compiled path and the plain-Python
    equations agree to round-off (both stay taut and airborne, so every substep is compiled)."""
    rng = np.random.default_rng(5)
    fast = SlungLoadPlant(ground_z=None, physics_rate_hz=1000.0)
    slow = SlungLoadPlant(ground_z=None, physics_rate_hz=1000.0, compiled=False)
    assert fast._compiled and not slow._compiled
    worst, compared = 0.0, 0
    for _ in range(300):
        x = random_thesis_state(rng)
        u = [rng.uniform(10.0, 30.0), *rng.uniform(-0.3, 0.3, 3)]
        d = rng.uniform(-2.0, 2.0, 3)
        for p in (fast, slow):
            p.set_thesis_state(x)
            p.step(0.004, wrench=u, d_q=d)
        a, b = plant_vector(fast), plant_vector(slow)
        assert fast.state.cable_taut == slow.state.cable_taut
        if slow.state.cable_taut:
            compared += 1
            worst = max(worst, float(np.max(np.abs(a - b) / (1.0 + np.abs(b)))))
    assert compared > 200
    assert worst < 1e-12


@pytest.mark.skipif(compiled_taut_function() is None, reason="symengine without LLVM")
def test_compiled_path_hands_events_to_the_general_path() -> None:
    """A flight with events (take-off, cable slack and jerk, load lift-off; with and without
    motor lag) gives the same history with and without the compiled step."""
    lagged = dataclasses.replace(AF, rotors=dataclasses.replace(AF.rotors, time_constant=0.02))
    for af in (AF, lagged):
        plants = [SlungLoadPlant(af), SlungLoadPlant(af, compiled=False)]
        W_up = math.sqrt(1.25 * (M_Q + M_P) * G / (4 * AF.rotors.k_u))
        events = set()
        for k in range(1500):
            W = [W_up] * 4 if k < 400 else [W_up * 0.97] * 4
            push = 25.0 if 400 <= k < 410 else 0.0  # a gust pushes the vehicle down: slack
            for p in plants:
                p.step(0.004, motors=W, d_q=[0.3, -0.2, push])
            a, b = plants[0].state, plants[1].state
            assert (a.cable_taut, a.vehicle_landed, a.load_grounded) == (
                b.cable_taut, b.vehicle_landed, b.load_grounded)
            events.add((a.cable_taut, a.vehicle_landed, a.load_grounded))
            np.testing.assert_allclose(plant_vector(plants[0]), plant_vector(plants[1]),
                                       rtol=0, atol=1e-9)
        # (taut, landed, grounded) seen: take-off with slack cable, taut flight, slack after the
        # gust (the jerk tightens it again)
        assert {(False, False, True), (True, False, False), (False, False, False)} <= events


def test_motor_commands_act_through_the_mixers_forward_map() -> None:
    """The plant's wrench of motor commands is the mixer's forward map (eq. 2.4), clipping
    included."""
    from mixer.mixer import forward

    plant = SlungLoadPlant()
    rng = np.random.default_rng(2)
    for _ in range(200):
        W = rng.uniform(-0.2, 1.2, 4)
        np.testing.assert_allclose(plant._wrench_of(W), forward(W, AF.rotors), rtol=0,
                                   atol=1e-12)


def test_observed_substeps_are_the_single_steps_and_change_nothing() -> None:
    """``step(dt, on_substep=...)`` ends exactly where ``step(dt)`` does, and reports the state
    after each substep but the last as steps of one substep each give it (take-off from the
    ground and taut flight, with and without motor lag: general and compiled paths). Those
    agree to round-off only: in taut flight a whole step is one compiled call of four chained
    substeps, which orders its floating-point operations otherwise than four calls of one."""
    lagged = dataclasses.replace(AF, rotors=dataclasses.replace(AF.rotors, time_constant=0.02))
    W_up = math.sqrt(1.25 * (M_Q + M_P) * G / (4 * AF.rotors.k_u))
    dt = 0.004
    for af in (AF, lagged):
        observed, whole, single = SlungLoadPlant(af), SlungLoadPlant(af), SlungLoadPlant(af)
        h = observed.substep(dt)
        assert h == dt / 4
        seen: list[tuple[float, list[float]]] = []

        def note(p: SlungLoadPlant = observed, out: list = seen) -> None:
            out.append((p.t, p.raw_state()))

        for _ in range(300):
            t0 = observed.t
            seen.clear()
            observed.step(dt, motors=[W_up] * 4, d_q=(0.3, -0.2, 0.0), on_substep=note)
            whole.step(dt, motors=[W_up] * 4, d_q=(0.3, -0.2, 0.0))
            assert [t for t, _ in seen] == pytest.approx([t0 + k * h for k in (1, 2, 3)],
                                                         abs=1e-12)
            for _, s in seen:
                single.step(h, motors=[W_up] * 4, d_q=(0.3, -0.2, 0.0))
                np.testing.assert_allclose(s, single.raw_state(), rtol=1e-13, atol=1e-13)
            single.step(h, motors=[W_up] * 4, d_q=(0.3, -0.2, 0.0))
            assert observed.raw_state() == whole.raw_state()
            np.testing.assert_allclose(whole.raw_state(), single.raw_state(), rtol=1e-13,
                                       atol=1e-13)
            assert observed.t == whole.t
        assert not whole.vehicle_landed and whole.state.cable_taut  # flew, load lifted
