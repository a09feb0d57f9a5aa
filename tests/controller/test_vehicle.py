"""Single-track model, steering wheel and speed profile: closed forms, energy, stability."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.guidance import DEFAULT_VEHICLE_WIDTH, PAPER_SPEED
from controller.vehicle import (
    SpeedProfile,
    SteeringWheelParams,
    VehicleParams,
    VehicleState,
    kinetic_energy,
    single_track_rates,
    speed_rate,
    step_vehicle,
    step_wheel,
)

PARAMS = VehicleParams()


def _linear_steady_state(params: VehicleParams, speed: float, radius: float):
    """Solve the steady state of (1)-(3) as a 2x2 linear system in (v_y, δ) with r = u/R."""
    m, a, b = params.mass, params.front_axle_distance, params.rear_axle_distance
    cf, cr = params.front_cornering_stiffness, params.rear_cornering_stiffness
    r = speed / radius
    # forces: Ff = cf·(δ − (vy + a r)/u), Fr = cr·(−(vy − b r)/u)
    # (Ff + Fr) = m·u·r ; a·Ff − b·Fr = 0
    matrix = np.array(
        [
            [-(cf + cr) / speed, cf],
            [-(a * cf - b * cr) / speed, a * cf],
        ]
    )
    rhs = np.array(
        [
            m * speed * r + (cf * a - cr * b) * r / speed,
            (a * a * cf + b * b * cr) * r / speed,
        ]
    )
    vy, delta = np.linalg.solve(matrix, rhs)
    return vy, r, delta


def test_parameters_are_a_heavy_sedan():
    assert 1800.0 <= PARAMS.mass <= 2300.0
    assert 2.9 <= PARAMS.wheelbase <= 3.2
    # Front track (tyre centre lines), not body width: the paper measures from the wheels.
    assert 1.55 <= PARAMS.front_track == DEFAULT_VEHICLE_WIDTH <= 1.65
    understeer_deg_per_g = math.degrees(PARAMS.understeer_gradient) * 9.81
    assert 1.0 < understeer_deg_per_g < 4.0


@pytest.mark.parametrize("radius", [500.0, -500.0])
def test_steady_state_cornering_matches_closed_form(radius):
    """Integrated to steady state, the car holds R = 500 m with δ = L/R + K_us·u²/R (4)."""
    delta = PARAMS.steady_state_steer(PAPER_SPEED, radius)
    vy_expected, r_expected, delta_expected = _linear_steady_state(PARAMS, PAPER_SPEED, radius)
    assert delta == pytest.approx(delta_expected, rel=1e-12)
    state = VehicleState(speed=PAPER_SPEED)
    for _ in range(30_000):  # 30 s at 1 kHz
        state = step_vehicle(state, delta, 0.001)
    assert PAPER_SPEED / state.yaw_rate == pytest.approx(radius, rel=1e-9)
    assert state.yaw_rate == pytest.approx(r_expected, rel=1e-9)
    assert state.lateral_velocity == pytest.approx(vy_expected, rel=1e-9)
    # understeer: more steering than the kinematic L/R
    assert abs(delta) > PARAMS.wheelbase / abs(radius)


def test_unforced_coasting_energy_never_grows():
    """δ = 0 and no drive force: ½m(u² + v_y²) + ½I_z r² only drops (tyres dissipate)."""
    state = VehicleState(lateral_velocity=0.8, yaw_rate=-0.15, speed=PAPER_SPEED)
    energy = [kinetic_energy(state)]
    for _ in range(5000):
        state = step_vehicle(state, 0.0, 0.001, longitudinal_force=0.0)
        energy.append(kinetic_energy(state))
    steps = np.diff(energy)
    assert np.all(steps <= 1e-9 * energy[0])
    assert energy[-1] < energy[0]
    assert abs(state.yaw_rate) < 1e-3 and abs(state.lateral_velocity) < 1e-3


@pytest.mark.parametrize("speed", [0.5, 1.0, 2.0, 5.0, 20.0, PAPER_SPEED, 50.0])
def test_stable_at_1khz_at_every_speed(speed):
    """A disturbed car at fixed speed settles (no blow-up of the explicit step)."""
    state = VehicleState(lateral_velocity=0.3, yaw_rate=0.1, speed=speed)
    for _ in range(10_000):
        state = step_vehicle(state, 0.0, 0.001)
    assert abs(state.yaw_rate) < 1e-4
    assert abs(state.lateral_velocity) < 1e-4


def test_kinematic_at_low_speed():
    """Below the kinematic speed the car turns as the kinematic model says, r = u·δ/L."""
    state = VehicleState(speed=0.8)
    for _ in range(2000):
        state = step_vehicle(state, 0.1, 0.001)
    assert state.yaw_rate == pytest.approx(0.8 * 0.1 / PARAMS.wheelbase, rel=1e-6)


def test_single_track_rates_linear_in_steer():
    vehicle = PARAMS.as_tuple()
    base = np.array(single_track_rates(0.0, 0.0, PAPER_SPEED, 0.0, vehicle))
    one = np.array(single_track_rates(0.0, 0.0, PAPER_SPEED, 0.01, vehicle))
    two = np.array(single_track_rates(0.0, 0.0, PAPER_SPEED, 0.02, vehicle))
    np.testing.assert_allclose(two - base, 2 * (one - base), rtol=1e-12)
    # (2)-(3) at zero states: m·v̇y = C_f δ, I_z ṙ = a·C_f δ
    assert one[0] == pytest.approx(PARAMS.front_cornering_stiffness * 0.01 / PARAMS.mass)
    assert one[1] == pytest.approx(
        PARAMS.front_axle_distance * PARAMS.front_cornering_stiffness * 0.01 / PARAMS.yaw_inertia
    )


def test_unforced_wheel_energy_never_grows():
    wheel = SteeringWheelParams()
    angle, rate = 1.2, -3.0
    energy = [0.5 * wheel.inertia * rate**2 + float(wheel.potential_energy(angle))]
    for _ in range(20_000):
        angle, rate = step_wheel(angle, rate, 0.0, 0.001, wheel)
        energy.append(0.5 * wheel.inertia * rate**2 + float(wheel.potential_energy(angle)))
    assert np.all(np.diff(energy) <= 1e-12)
    assert abs(angle) < 0.05


def test_wheel_without_damping_conserves_energy():
    """Undamped, the RK4 step neither creates energy nor loses more than a trace."""
    wheel = SteeringWheelParams(damping=0.0)
    angle, rate = 0.3, 0.0
    start = float(wheel.potential_energy(angle))
    for _ in range(10_000):
        angle, rate = step_wheel(angle, rate, 0.0, 0.001, wheel)
    energy = 0.5 * wheel.inertia * rate**2 + float(wheel.potential_energy(angle))
    assert energy <= start
    assert energy == pytest.approx(start, rel=1e-6)


def test_centring_torque_light_and_saturating():
    wheel = SteeringWheelParams()
    small = 0.01
    assert float(wheel.centring_torque(small)) == pytest.approx(
        -wheel.centring_stiffness * small, rel=1e-3
    )
    big = float(wheel.centring_torque(10.0))
    assert big == pytest.approx(-wheel.centring_stiffness * wheel.centring_saturation_angle)
    # T_c = −dV/dθ (numerical derivative of the potential)
    h = 1e-6
    for angle in (-0.7, 0.2, 1.5):
        derivative = (wheel.potential_energy(angle + h) - wheel.potential_energy(angle - h)) / (
            2 * h
        )
        assert float(wheel.centring_torque(angle)) == pytest.approx(-derivative, rel=1e-6)


def test_wheel_steady_deflection_under_torque():
    wheel = SteeringWheelParams()
    angle, rate = 0.0, 0.0
    for _ in range(60_000):
        angle, rate = step_wheel(angle, rate, 0.5, 0.001, wheel)
    # k_c·θ_s·tanh(θ/θ_s) = 0.5
    expected = wheel.centring_saturation_angle * math.atanh(
        0.5 / (wheel.centring_stiffness * wheel.centring_saturation_angle)
    )
    assert angle == pytest.approx(expected, rel=1e-6)


def test_speed_profile_start_cruise_stop():
    profile = SpeedProfile()
    numbers = profile.as_tuple(1000.0)
    assert speed_rate(0.0, 0.0, numbers) == pytest.approx(profile.acceleration)
    assert speed_rate(100.0, profile.cruise_speed, numbers) == pytest.approx(0.0)
    assert speed_rate(900.0, profile.cruise_speed, numbers) < -profile.deceleration
    # drive it: s'' = rate, reaches cruise, stops before the end
    s, u, t, top = 0.0, 0.0, 0.0, 0.0
    while t < 200.0:
        u += 0.01 * speed_rate(s, u, numbers)
        s += 0.01 * u
        t += 0.01
        top = max(top, u)
    assert top == pytest.approx(profile.cruise_speed, rel=1e-3)
    assert u < profile.stopped_speed
    assert 1000.0 - profile.stop_margin - 5.0 < s < 1000.0


@pytest.mark.parametrize(
    "kwargs",
    [{"mass": 0.0}, {"steering_ratio": -1.0}, {"dynamic_speed": 0.5}],
)
def test_bad_vehicle_params_rejected(kwargs):
    with pytest.raises(ValueError):
        VehicleParams(**kwargs)


def test_bad_wheel_and_profile_rejected():
    with pytest.raises(ValueError):
        SteeringWheelParams(inertia=0.0)
    with pytest.raises(ValueError):
        SpeedProfile(acceleration=0.0)
    with pytest.raises(ValueError, match="shorter"):
        SpeedProfile().as_tuple(10.0)
    with pytest.raises(ValueError, match="dt"):
        step_vehicle(VehicleState(), 0.0, 0.0)
