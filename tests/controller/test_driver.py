"""The simulated driver: satisficing, two-point intent, arms, noise and the cohort."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from controller.driver import (
    COHORT_DISTRIBUTIONS,
    CROSSOVER_LIMIT,
    N_MEMORY,
    PARAM_NAMES,
    DriverParams,
    adapt_to_delay,
    aimed_lateral_offset,
    delay_steps,
    draw_cohort,
    driver_for_drive,
    driver_row,
    effective_delay,
    heading_gain,
    intended_wheel_angle,
    limb_torque,
    noise_advance,
    noise_coefficients,
    perceived_tlc,
    update_memory,
)
from controller.guidance import PAPER_SPEED
from controller.road import load_road
from controller.tlc import time_to_lane_crossing
from controller.vehicle import VehicleParams

ROAD = load_road("test_short")
VEHICLE = VehicleParams()


def _row(driver, lane_width=3.0):
    return driver_row(driver, lane_width, VEHICLE.front_track)


def _intent(s, lateral, heading, speed=PAPER_SPEED, driver=None, memory=None):
    driver = driver or DriverParams()
    memory = np.zeros(N_MEMORY) if memory is None else memory
    return intended_wheel_angle(
        s, lateral, heading, speed, _row(driver), ROAD.kernel_arrays, VEHICLE.as_tuple(),
        memory, 0.0,
    )  # fmt: skip


def test_perceived_tlc_is_the_straight_road_tlc():
    """First-order TLC = margin / lateral speed is the exact TLC of a straight path on a
    straight road (controller.tlc, an independent computation)."""
    for lateral, course in ((0.1, 0.01), (-0.2, 0.02), (0.3, -0.015)):
        exact = time_to_lane_crossing(lateral, course, PAPER_SPEED, 0.0, 0.0, 3.0,
                                      VEHICLE.front_track)  # fmt: skip
        # equal for a straight path but for the wheels' small turn with the course
        # (their lateral reach is w/2·cos χ, the driver's w/2)
        assert perceived_tlc(lateral, course, PAPER_SPEED, 3.0, VEHICLE.front_track) == (
            pytest.approx(float(exact), rel=1e-3)
        )
    assert perceived_tlc(0.1, 0.0, PAPER_SPEED, 3.0, VEHICLE.front_track) == math.inf


def test_band_shrinks_with_perceived_tlc():
    """At the same position the driver corrects when it is heading out (short TLC) and
    keeps its position when parallel (TLC = inf)."""
    driver = DriverParams(tolerance=0.3, satisficing_tlc=2.0, near_weight=0.0)
    parallel = _intent(100.0, 0.25, 0.0, driver=driver)
    assert parallel == pytest.approx(0.0, abs=1e-12)
    # heading out at 0.02 rad: TLC ≈ 0.44/0.72 s, band ≈ 0.07 m < 0.25 m: aims back
    no_band = DriverParams(tolerance=0.0, near_weight=0.0)
    out = _intent(100.0, 0.25, 0.02, driver=driver)
    assert _intent(100.0, 0.25, 0.02, driver=no_band) < out < _intent(100.0, 0.0, 0.02,
                                                                      driver=no_band)  # fmt: skip


def test_curve_cutting_aims_inside():
    """In the left curve a cutting driver on the centre line steers further left than the
    steady-state steer (it aims at a line c_cut inside), one without cutting does not."""
    s_mid = 400.0 + 109.0 - 30.0
    steady = VEHICLE.steering_ratio * VEHICLE.steady_state_steer(PAPER_SPEED, 500.0)
    base = dict(far_time=1.5, near_weight=0.2, tolerance=0.0)
    assert _intent(s_mid, 0.0, 0.0, driver=DriverParams(**base)) == pytest.approx(steady)
    cutting = _intent(s_mid, 0.0, 0.0, driver=DriverParams(curve_cut=0.3, **base))
    assert cutting > steady
    # on the cut line it is content again
    assert _intent(s_mid, 0.3, 0.0, driver=DriverParams(curve_cut=0.3, **base)) == (
        pytest.approx(steady, rel=1e-3)
    )


def test_yielding_to_the_felt_torque():
    """The line shifts towards compliance × T/(|T| + T_cue) of the felt torque T with the
    compliance time constant."""
    row = _row(DriverParams(compliance=0.2, cue_torque=0.1, compliance_time=2.0, remnant=0.0))
    memory = np.zeros(N_MEMORY)
    for _ in range(2000):  # 20 s of frames
        update_memory(memory, -1.0, 0.0, row, 0.01)
    intent = _intent(100.0, 0.0, 0.0, driver=DriverParams(tolerance=0.0), memory=memory)
    assert intent < 0.0  # the line moved right, the driver follows it
    memory = np.zeros(N_MEMORY)
    for _ in range(200):  # 2 s: 1 − 1/e of the way
        update_memory(memory, -1.0, 0.0, row, 0.01)
    from controller.driver import AIM_SHIFT

    assert memory[AIM_SHIFT] == pytest.approx(-0.2 / 1.1 * (1 - math.exp(-1.0)), rel=1e-6)


def test_a_clearly_felt_cue_moves_the_line_about_as_far_whatever_its_strength():
    """The cue is information: at T = T_cue the driver yields half its compliance, and a
    torque three times larger moves its line only a little further (not three times)."""
    from controller.driver import AIM_SHIFT

    def settled(torque):
        row = _row(DriverParams(compliance=0.3, cue_torque=0.05, compliance_time=1.0))
        memory = np.zeros(N_MEMORY)
        for _ in range(3000):
            update_memory(memory, torque, 0.0, row, 0.01)
        return memory[AIM_SHIFT]

    assert settled(0.05) == pytest.approx(0.15, rel=1e-6)
    weak, strong = settled(0.2), settled(0.6)
    assert strong / weak == pytest.approx((0.6 / 0.65) / (0.2 / 0.25), rel=1e-6)
    assert 1.0 < strong / weak < 1.2
    assert settled(-0.2) == pytest.approx(-weak)


def test_integral_trims_a_standing_error():
    """Outside its band the driver integrates the error to its target: frame after frame
    the intent moves further towards the target, up to the anti-windup limit."""
    from controller.driver import INTEGRAL, INTEGRAL_LIMIT

    driver = DriverParams(tolerance=0.0, integral_gain=0.2, near_weight=0.0)
    row = _row(driver)
    memory = np.zeros(N_MEMORY)
    args = (50.0, 0.3, 0.0, PAPER_SPEED, row, ROAD.kernel_arrays, VEHICLE.as_tuple(), memory)
    intents = [intended_wheel_angle(*args, 0.01) for _ in range(300)]  # 3 s
    assert intents[0] < 0.0  # left of its target: steer right ...
    assert np.all(np.diff(intents) < 0.0)  # ... ever more, as the error stands
    assert memory[INTEGRAL] == pytest.approx(-0.3 * 3.0, rel=1e-9)
    for _ in range(10_000):
        intended_wheel_angle(*args, 0.01)
    assert driver.integral_gain * abs(memory[INTEGRAL]) == pytest.approx(INTEGRAL_LIMIT)


def test_drive_to_drive_variation_and_practice():
    driver = draw_cohort(1, seed=3)[0]
    first = driver_for_drive(driver, 0, seed=10)
    assert first == driver_for_drive(driver, 0, seed=10)
    assert first != driver_for_drive(driver, 0, seed=11)
    # practice: the same drive-to-drive draw later in the session is less noisy
    late = driver_for_drive(driver, 8, seed=10)
    assert late.motor_noise < first.motor_noise and late.remnant < first.remnant
    assert late.limb_stiffness == first.limb_stiffness == driver.limb_stiffness


def test_satisficing_band():
    assert aimed_lateral_offset(0.2, 0.0, 0.3) == 0.2  # inside: keep the position
    assert aimed_lateral_offset(-0.25, 0.0, 0.3) == -0.25
    assert aimed_lateral_offset(0.5, 0.0, 0.3) == pytest.approx(0.3)  # outside: band edge
    assert aimed_lateral_offset(-0.5, 0.1, 0.3) == pytest.approx(-0.2)


def test_intent_on_a_curve_is_the_steady_state_steer():
    """On the centre of the 500 m left curve, aligned: pure pursuit of points on the same
    circle asks exactly for κ, so the intent is i_s·(L + K_us·u²)/R (model gain 1)."""
    s_mid = 400.0 + 109.0 - 30.0  # in the left arc, far point (≈58 m) still on it
    driver = DriverParams(far_time=1.5, near_weight=0.2, preferred_offset=0.0)
    intent = _intent(s_mid, 0.0, 0.0, driver=driver)
    expected = VEHICLE.steering_ratio * VEHICLE.steady_state_steer(PAPER_SPEED, 500.0)
    assert intent == pytest.approx(expected, rel=1e-9)


def test_intent_on_a_straight():
    driver = DriverParams(tolerance=0.3, preferred_offset=0.0)
    # inside the band and aligned: no correction
    assert _intent(100.0, 0.2, 0.0, driver=driver) == pytest.approx(0.0, abs=1e-12)
    # outside the band to the left: steer right (negative)
    assert _intent(100.0, 0.6, 0.0, driver=driver) < 0.0
    assert _intent(100.0, -0.6, 0.0, driver=driver) > 0.0
    # heading to the left: steer right, whatever the position in the band
    assert _intent(100.0, 0.0, 0.01, driver=driver) < 0.0


def test_intent_matches_small_angle_pursuit():
    """Straight road: 2·sinθ/ℓ with θ = atan2(−e, D) − ψ gives κ ≈ −2e/D² − 2ψ/D (brute)."""
    driver = DriverParams(tolerance=0.0, near_weight=0.0, far_time=1.5, model_gain=1.0)
    e, psi = 0.05, 0.001
    distance = PAPER_SPEED * 1.5
    angle = math.atan2(-e, distance) - psi
    kappa = 2.0 * math.sin(angle) / math.hypot(distance, e)
    gain = VEHICLE.steering_ratio * (
        VEHICLE.wheelbase + VEHICLE.understeer_gradient * PAPER_SPEED**2
    )
    assert _intent(50.0, e, psi, driver=driver) == pytest.approx(gain * kappa, rel=1e-6)


def test_model_gain_scales_intent():
    base = _intent(100.0, 0.0, 0.01, driver=DriverParams(model_gain=1.0))
    more = _intent(100.0, 0.0, 0.01, driver=DriverParams(model_gain=1.1))
    assert more == pytest.approx(1.1 * base)


def test_limb_resists_displacement_and_stiffens():
    driver = DriverParams(
        limb_stiffness=10.0, limb_damping=1.0, co_contraction=1.0, signal_noise=0.5
    ).as_array()
    assert limb_torque(0.1, 0.0, 0.0, 0.0, 0.0, 0.0, driver) == pytest.approx(1.0)
    assert limb_torque(0.0, 0.0, 2.0, 0.0, 0.0, 0.0, driver) == pytest.approx(-2.0)
    # pushing with 1 N·m of its own doubles the stiffness (c_cc = 1 /N·m) ...
    assert limb_torque(0.1, 0.0, 0.0, 0.0, 0.0, -1.0, driver) == pytest.approx(2.0)
    assert limb_torque(0.0, 0.0, 0.0, 0.3, 0.2, 0.0, driver) == pytest.approx(0.5)
    # ... and makes the motor noise 1.5 times larger (signal-dependent noise)
    assert limb_torque(0.0, 0.0, 0.0, 0.0, 0.2, 1.0, driver) == pytest.approx(0.3)
    # the effort saturates: stiffening is bounded
    assert limb_torque(0.1, 0.0, 0.0, 0.0, 0.0, 100.0, driver) == pytest.approx(4.0)


def test_motor_noise_is_ornstein_uhlenbeck():
    """Stationary SD σ_n and lag-τ autocorrelation e^{-1} (seeded sample)."""
    driver = DriverParams(motor_noise=0.4, motor_noise_time=0.2)
    row = driver.as_array()
    dt = 0.001
    rng = np.random.default_rng(11)
    normals = rng.standard_normal(400_000)
    values = np.empty(normals.size)
    decay, scale = noise_coefficients(row, dt)  # once per driver, as the kernel takes them
    noise = 0.0
    for k, z in enumerate(normals):
        noise = noise_advance(noise, z, decay, scale)
        values[k] = noise
    values = values[5000:]
    assert values.std() == pytest.approx(0.4, rel=0.05)
    lag = int(0.2 / dt)
    correlation = np.corrcoef(values[:-lag], values[lag:])[0, 1]
    assert correlation == pytest.approx(math.exp(-1.0), abs=0.05)


def test_cohort_is_reproducible_and_nested():
    a = draw_cohort(12, seed=4)
    b = draw_cohort(12, seed=4)
    c = draw_cohort(24, seed=4)
    d = draw_cohort(12, seed=5)
    assert a == b
    assert a == c[:12]
    assert a != d
    assert len({p.limb_stiffness for p in a}) == 12


@pytest.mark.parametrize("source", ["priors", "calibration file"])
def test_cohort_follows_its_distributions(source):
    from controller.driver import PRIOR_COHORT, PULSE_FREE_VERSION, PULSE_PARAMETERS, load_cohort

    distributions = load_cohort() if source == "calibration file" else PRIOR_COHORT
    pulse_free = distributions.model_version == PULSE_FREE_VERSION
    expected = set(COHORT_DISTRIBUTIONS) - (set(PULSE_PARAMETERS) if pulse_free else set())
    assert set(distributions.distributions) == expected
    cohort = draw_cohort(1000, seed=1, cohort=distributions)
    adapted = {"far_time", "near_weight", "correction_gain"}  # adapt_to_delay, adapt_pulses
    for name, dist in distributions.distributions.items():
        values = np.array([getattr(p, name) for p in cohort])
        if name == "far_time":
            assert values.min() >= dist.low  # only ever lengthened
        elif name in ("near_weight", "correction_gain"):
            assert values.max() <= dist.high  # only ever lowered
        else:
            assert values.min() >= dist.low and values.max() <= dist.high
        if name not in adapted:
            centre = np.median(values)
            tolerance = 0.15 * dist.scale + 0.1 * dist.location
            assert centre == pytest.approx(dist.location, abs=tolerance)


def test_cohort_drivers_respect_the_crossover_limit():
    """Every drawn driver keeps heading gain × effective delay within the limit; the slow
    ones were adapted (longer preview, less near point), the others left as drawn."""
    for driver in draw_cohort(300, seed=2):
        product = heading_gain(driver) * effective_delay(driver)
        assert product <= CROSSOVER_LIMIT + 1e-12
    slow = DriverParams(perception_delay=0.3, far_time=1.0, near_weight=0.2, limb_stiffness=7.0)
    fast = DriverParams(perception_delay=0.12, far_time=1.6, limb_stiffness=30.0)
    adapted_slow = adapt_to_delay(slow)
    assert adapted_slow.far_time > slow.far_time and adapted_slow.near_weight < slow.near_weight
    product = heading_gain(adapted_slow) * effective_delay(adapted_slow)
    assert product == pytest.approx(CROSSOVER_LIMIT, rel=1e-12)
    assert adapt_to_delay(fast) == fast


@pytest.mark.parametrize("steering_gain", [1.0, 1.6])
def test_heading_gain_matches_linearised_intent(steering_gain):
    """heading_gain = −u·∂κ_cmd/∂ψ, by finite differences of the intent on a straight."""
    driver = DriverParams(tolerance=1.0, steering_gain=steering_gain)
    gain = VEHICLE.steering_ratio * (
        VEHICLE.wheelbase + VEHICLE.understeer_gradient * PAPER_SPEED**2
    )
    h = 1e-6
    slope = (_intent(50.0, 0.0, h, driver=driver) - _intent(50.0, 0.0, -h, driver=driver)) / (2 * h)
    assert -PAPER_SPEED * slope / gain == pytest.approx(heading_gain(driver), rel=1e-4)


def test_steering_gain_scales_the_feedback_not_the_bend():
    """k_s scales what the road's bend does not explain: on the centre line of the curve,
    parallel to it, the intent is the steady-state steer of the curve (the vehicle's own
    formula) whatever k_s; the answer to a course error is k_s times larger."""
    s_mid = 400.0 + 109.0 - 30.0
    steady = VEHICLE.steering_ratio * VEHICLE.steady_state_steer(PAPER_SPEED, 500.0)
    base = dict(far_time=1.5, near_weight=0.2, tolerance=0.0)
    answers = {}
    for k in (0.6, 1.0, 1.8):
        driver = DriverParams(steering_gain=k, **base)
        assert _intent(s_mid, 0.0, 0.0, driver=driver) == pytest.approx(steady, rel=1e-9)
        answers[k] = _intent(s_mid, 0.0, 0.01, driver=driver) - steady
    assert answers[1.0] < 0.0
    for k in (0.6, 1.8):
        assert answers[k] == pytest.approx(k * answers[1.0], rel=1e-6)


def test_an_active_driver_adapts_to_its_delay():
    """A driver with a high steering gain keeps heading gain × effective delay within the
    limit by looking further ahead (adapt_to_delay)."""
    active = DriverParams(steering_gain=2.0, perception_delay=0.25)
    assert heading_gain(active) * effective_delay(active) > CROSSOVER_LIMIT
    adapted = adapt_to_delay(active)
    assert adapted.far_time > active.far_time
    assert heading_gain(adapted) * effective_delay(adapted) == pytest.approx(CROSSOVER_LIMIT)


def test_params_table_order():
    row = DriverParams(limb_stiffness=13.0).as_array()
    assert row[PARAM_NAMES.index("limb_stiffness")] == 13.0
    assert len(row) == len(PARAM_NAMES)
    assert delay_steps(DriverParams(perception_delay=0.2), 0.001) == 200


@pytest.mark.parametrize(
    "kwargs",
    [
        {"far_time": 0.0},
        {"near_weight": 1.5},
        {"limb_stiffness": -1.0},
        {"perception_delay": -0.1},
        {"motor_noise": float("nan")},
    ],
)
def test_bad_driver_params_rejected(kwargs):
    with pytest.raises(ValueError):
        DriverParams(**kwargs)


def test_bad_cohort_size_rejected():
    with pytest.raises(ValueError, match="positive"):
        draw_cohort(0, seed=1)


def _pulse_row(**kwargs):
    base = dict(correction_gain=0.8, correction_tlc=1.0, correction_time=0.6,
                perception_delay=0.2, cue_torque=0.1)  # fmt: skip
    return _row(DriverParams(**(base | kwargs)))


def test_corrective_pulse_turns_the_course_by_its_gain():
    """A pulse triggered at TLC_p < TLC_c commands a raised-cosine path curvature whose
    integral over the pulse, ∫κ·u dt summed frame by frame, is −k_c × the perceived course
    error at its start (closed form ∫(1 − cos 2πt/T)dt = T); its peak, at the middle, is
    2·k_c·χ/(u·T_c); no new pulse starts until two delays after it ended."""
    from controller.driver import corrective_pulse

    row = _pulse_row()
    memory = np.zeros(N_MEMORY)
    course, speed, period = 0.01, PAPER_SPEED, 0.01
    samples = [corrective_pulse(memory, 0.5, course, speed, 0.0, row, period)]
    for _ in range(200):  # 2 s of frames, still heading out at TLC 0.5 s
        samples.append(corrective_pulse(memory, 0.5, course, speed, 0.0, row, period))
    samples = np.array(samples)
    active = np.flatnonzero(samples[:100])
    # the pulse covers 0.6 s of frames (its first sample is 0: the raised cosine's start)
    assert active[0] == 1 and active[-1] == 59
    assert samples[:60].sum() * speed * period == pytest.approx(-0.8 * course, rel=1e-9)
    assert samples[30] == pytest.approx(-2 * 0.8 * course / (speed * 0.6), rel=1e-9)
    # the next starts 0.6 s + 2 × 0.2 s after the first: frame 100
    assert np.all(samples[60:100] == 0.0) and samples[101] != 0.0


def test_no_pulse_above_the_trigger_tlc_and_a_felt_correcting_torque_shrinks_it():
    """Above TLC_c nothing starts; a guidance torque that already turns the car back
    (here to the right, T < 0, for a car heading left) leaves T_cue/(|T| + T_cue) of the
    pulse; a torque pushing the other way does not shrink it."""
    from controller.driver import corrective_pulse

    row = _pulse_row(cue_torque=0.1)

    def peak(tlc, torque):
        memory = np.zeros(N_MEMORY)
        values = [corrective_pulse(memory, tlc, 0.01, PAPER_SPEED, torque, row, 0.01)
                  for _ in range(40)]  # fmt: skip
        return min(values)

    assert peak(1.2, 0.0) == 0.0
    full = peak(0.8, 0.0)
    assert full < 0.0
    assert peak(0.8, -0.3) == pytest.approx(full * 0.1 / 0.4, rel=1e-9)
    assert peak(0.8, 0.3) == pytest.approx(full, rel=1e-12)


def test_the_pulse_takes_over_the_course_correction():
    """pulse_share follows the pulse's own shape, (1 − cos 2πt/T_c)/2: 1 at its middle,
    0 before it, after it and in the pause that follows."""
    from controller.driver import corrective_pulse, pulse_share

    row = _pulse_row()
    memory = np.zeros(N_MEMORY)
    assert pulse_share(memory, row) == 0.0
    shares = []
    for _ in range(100):
        corrective_pulse(memory, 0.5, 0.01, PAPER_SPEED, 0.0, row, 0.01)
        shares.append(pulse_share(memory, row))
    t = np.arange(100) * 0.01
    expected = np.where(t < 0.6, 0.5 * (1 - np.cos(2 * np.pi * t / 0.6)), 0.0)
    np.testing.assert_allclose(shares, expected, atol=1e-9)


# Drivers at the cohort's limits whose hard pulses (k_c at its cap) with a long delay and a
# short preview weave without the stability rule; the arms, noise and yielding of a fitted
# cohort's median driver.
_HARD_PULSES = dict(
    perception_delay=0.3, far_time=1.0, correction_gain=1.1, correction_time=0.6,
    limb_stiffness=32.0, limb_damping=0.7, co_contraction=1.0, motor_noise=0.6,
    signal_noise=0.3, remnant=0.0035, compliance=0.6, cue_torque=0.12, curve_cut=0.09,
    integral_gain=0.1, tolerance=0.2,
)  # fmt: skip


def _paper_road_drives(drivers, law="man", seed=1):
    """Steering-wheel-angle SD [deg] and max |lateral offset| [m] of 10-150 s of drives
    on the paper's road in the full simulation kernel (vehicle, wheel, arms, noise)."""
    from controller.drive import DriveSpec
    from controller.simulation import TrialSpec, simulate_batch

    road = load_road("oudshoorn2018")
    drive = DriveSpec(law=law, lane_width=3.0, kind="test", seed=seed, road="oudshoorn2018")
    specs = [TrialSpec("P01", drive, driver=d) for d in drivers]
    frames = simulate_batch(specs, road, dt=0.002, duration=150.0, telemetry=False)
    out = []
    for frame in frames:
        window = frame[frame["t"] >= 10.0]
        out.append((math.degrees(window["steering_wheel_angle"].std()),
                    window["lateral_offset"].abs().max()))  # fmt: skip
    return out


def test_the_pulse_rule_keeps_extreme_drivers_in_their_lane():
    """The stability rule checked against an independent brute force: drivers at the
    limits (hard pulses, long delay, short preview, an early or a very early trigger) weave
    without bound in the full simulation kernel as drawn (wheel-angle SD of hundreds of
    degrees, off the road) and keep their lane once adapt_pulses has bounded k_c, in
    manual and in guided drives; noise, curves, vehicle and arms are all in the kernel
    and none in the rule's linearised straight-road loop."""
    from controller.driver import adapt_pulses

    drawn = [adapt_to_delay(DriverParams(**_HARD_PULSES, correction_tlc=tlc))
             for tlc in (1.0, 3.0)]  # fmt: skip
    ruled = [adapt_pulses(d) for d in drawn]
    assert all(r.correction_gain < d.correction_gain for r, d in zip(ruled, drawn, strict=True))
    for wheel_sd, worst in _paper_road_drives(drawn):
        assert wheel_sd > 100.0 and worst > 3.0  # the rule has something to prevent
    for law in ("man", "ref"):
        for wheel_sd, worst in _paper_road_drives(ruled, law=law, seed=2):
            assert wheel_sd < 20.0 and worst < 1.0


def test_adapt_pulses_takes_the_largest_gain_that_settles_with_margin():
    """adapt_pulses leaves a driver whose pulses settle as drawn and shrinks the others by
    steps of PULSE_SHRINK to the first gain that settles with PULSE_GAIN_MARGIN × it."""
    from controller.driver import (
        PULSE_GAIN_MARGIN,
        PULSE_SHRINK,
        adapt_pulses,
        pulses_settle,
    )

    gentle = DriverParams(**(_HARD_PULSES | {"correction_gain": 0.3}))
    assert adapt_pulses(gentle) == gentle
    hard = adapt_to_delay(DriverParams(**_HARD_PULSES))
    ruled = adapt_pulses(hard)
    gain = ruled.correction_gain
    assert ruled == replace(hard, correction_gain=gain)
    assert pulses_settle(replace(hard, correction_gain=gain * PULSE_GAIN_MARGIN))
    assert not pulses_settle(replace(hard, correction_gain=gain / PULSE_SHRINK * PULSE_GAIN_MARGIN))
    assert not pulses_settle(hard)


def test_drawn_cohort_pulses_settle():
    """draw_cohort runs the rule: every driver of a cohort with pulses (the priors; the
    default calibration file is pulse-free, where this would hold for want of pulses)
    settles with the margin."""
    from controller.driver import PRIOR_COHORT, PULSE_GAIN_MARGIN, pulses_settle

    drivers = draw_cohort(100, seed=3, cohort=PRIOR_COHORT)
    assert all(driver.correction_gain > 0.0 for driver in drivers)
    for driver in drivers:
        margin = replace(driver, correction_gain=driver.correction_gain * PULSE_GAIN_MARGIN)
        assert pulses_settle(margin)


def test_a_drivers_3_file_is_drivers_4_without_pulses(tmp_path):
    """A calibration file of the pulse-free version draws the same drivers as the same
    fit read as drivers-4, except that none makes pulses (k_c = 0); a drivers-4 file draws
    pulses (the simulate and power commands name the cohort's version)."""
    import json

    from controller.driver import MODEL_VERSION, PULSE_FREE_VERSION, load_cohort

    fit = {"curve_cut.location": 0.2, "far_time.scale": 0.2}
    old, new = tmp_path / "old.json", tmp_path / "new.json"
    old.write_text(json.dumps({"model_version": PULSE_FREE_VERSION, "fit": fit}))
    new.write_text(json.dumps({"model_version": MODEL_VERSION, "fit": fit}))
    without, with_pulses = load_cohort(old), load_cohort(new)
    assert (without.model_version, with_pulses.model_version) == (PULSE_FREE_VERSION,
                                                                   MODEL_VERSION)  # fmt: skip
    for a, b in zip(draw_cohort(20, 7, without), draw_cohort(20, 7, with_pulses), strict=True):
        assert a.correction_gain == 0.0 and b.correction_gain > 0.0
        pulse_free = replace(b, correction_gain=0.0, correction_tlc=1.0, correction_time=1.0)
        assert a == pulse_free
