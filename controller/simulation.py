"""Trials in silico: the car, its wheel and a simulated driver on a road, stepped at 1 kHz.

Two ways to run the same model:

- :class:`TrialRun` steps ONE trial a tick at a time with an externally computed guidance
  torque (zero-order hold) and, optionally, a measured hardware wheel angle that replaces
  the wheel model: this is what the real-time sim node runs.
- :func:`simulate_batch` runs many trials with the guidance computed inside the kernel by
  the compiled laws of ``controller.guidance`` (``reference_torque_jit``,
  ``tlc_torque_jit``: the code behind ``guidance_torque``, the function the real-time
  controller calls), and returns each trial's 100 Hz telemetry.

Both call one numba kernel, :func:`_run_trials`, which runs many steps per call (a block of
noise normals, :data:`NOISE_BLOCK` steps) and is built from the pure rate functions of
``controller.vehicle`` and ``controller.driver``. Integration is in lane (Frenet)
coordinates of the front-axle centre — s, lateral offset y, heading error ψ_e — with the
body states v_y, r, the wheel angle θ and rate θ̇, and the speed u, by classic RK4 with the
guidance torque, the driver's (delayed) intent and its motor noise held over a step. The
world pose (x, y, yaw) is computed from the road only for telemetry.

What a trial drives — law and its parameters, lane width, road, speed, kind, seed — is its
``controller.drive.DriveSpec`` (``TrialSpec.drive``), the value the rig's trial command
carries too.

The guidance, the simulated driver and the recorded ``tlc`` all see the front-axle
centre's course (course_error = ψ_e + atan2(v_y + a·r, u), its speed and its path
curvature, ``controller.vehicle.front_axle_velocity``), never the body heading.

Randomness: each trial has its own generator seeded by its drive's ``seed`` and draws its
motor-noise and remnant normals in blocks of :data:`NOISE_BLOCK` steps, so a trial gives
identical results alone (TrialRun), in any batch, in any process.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from numba import njit
from numba.np.unsafe.ndarray import to_fixed_tuple

import controller.driver as driver_module
import controller.guidance as guidance_module
import controller.road as road_module
import controller.tlc as tlc_module
import controller.vehicle as vehicle_module
from controller.drive import DriveSpec
from controller.driver import (
    N_DRIVER_COLUMNS,
    N_MEMORY,
    VISUAL_PERIOD,
    DriverParams,
    delay_steps,
    driver_row,
    intended_wheel_angle,
    limb_torque,
    noise_advance,
    noise_coefficients,
    update_memory,
)
from controller.guidance import reference_torque_jit, tlc_torque_jit
from controller.kernels import drop_stale_numba_cache
from controller.road import (
    SECTIONS,
    Road,
    centre_pose,
    load_road,
    segment_curvature,
    segment_near,
)
from controller.telemetry_schema import TELEMETRY_COLUMNS, subset
from controller.tlc import SIDES, time_to_lane_crossing, tlc_jit
from controller.vehicle import (
    SpeedProfile,
    SteeringWheelParams,
    VehicleParams,
    centring_torque,
    front_axle_motion,
    front_axle_sideslip,
    front_axle_speed,
    lane_rates,
    single_track_rates,
    speed_rate,
    wheel_rates,
)
from controller.vehicle import path_curvature as point_path_curvature

# The kernels below call compiled code of the road, vehicle and driver modules.
drop_stale_numba_cache(
    __file__,
    (
        road_module.__file__,
        vehicle_module.__file__,
        driver_module.__file__,
        guidance_module.__file__,
        tlc_module.__file__,
    ),
)

NOISE_BLOCK = 1000
"""Noise normals are drawn per trial in blocks of this many steps: the motor noise's
stream, then the perceptual remnant's (one normal per step each)."""
TELEMETRY_RATE = 100.0
"""Telemetry rows per second [Hz]."""

# Columns of the kernel's state table.
S, LAT, HEAD, VY, YAW_RATE, WHEEL, WHEEL_RATE, SPEED, NOISE, TIME = range(10)
MEMORY = 10
"""First column of the driver's memory (``controller.driver.MEMORY_NAMES``)."""
N_STATE = MEMORY + N_MEMORY
# Columns of the kernel's per-step outputs (course, speed and path curvature are those of
# the front-axle centre).
(
    OUT_DRIVER,
    OUT_ROAD_CURVATURE,
    OUT_PATH_CURVATURE,
    OUT_SEGMENT,
    OUT_COURSE,
    OUT_AXLE_SPEED,
    OUT_HELD_INTENT,
    OUT_HOLD,
) = range(8)
"""OUT_HELD_INTENT and OUT_HOLD keep the delayed intent the arms act on and the centring
torque they hold for it (it changes once per visual frame, so is computed once per frame)."""
N_OUT = 8
# Columns of the recorded rows (100 Hz).
REC_COLUMNS = subset(
    "t",
    "s",
    "lateral_offset",
    "heading_error",
    "speed",
    "yaw_rate",
    "road_curvature",
    "steering_wheel_angle",
    "steering_wheel_rate",
    "driver_torque",
    "guidance_torque",
    "segment",
    "lateral_velocity",
    "course_error",
)
N_REC = len(REC_COLUMNS)
# Guidance law codes of the kernel and the width of its law-parameter table.
LAW_HELD, LAW_REF, LAW_TLC = 0, 1, 2
N_LAW_PARAMS = 5


def law_code_and_params(drive: DriveSpec) -> tuple[int, np.ndarray]:
    """The kernel's law code and parameter row of a drive: REF (t_lha, P, D, K_pbg, 0),
    TLC (φ, θ, γ, λ, K_cbg), manual driving :data:`LAW_HELD` (its torque stays 0)."""
    params = np.zeros(N_LAW_PARAMS)
    if drive.law == "ref":
        p = drive.reference_params
        params[:4] = (p.look_ahead_time, p.lateral_gain, p.heading_gain, p.gain)
        return LAW_REF, params
    if drive.law == "tlc":
        p = drive.tlc_params
        params[:] = (p.phi, p.theta, p.gamma, p.curvature_uncertainty, p.gain)
        return LAW_TLC, params
    return LAW_HELD, params


@dataclass(frozen=True)
class TrialSpec:
    """What to simulate: one trial of one (simulated) participant."""

    participant: str
    """Pseudonymous code, e.g. "P01"."""
    drive: DriveSpec
    """What to drive: law and parameters, lane width, road, speed, kind, seed."""
    condition: str = ""
    """The protocol's label of the trial's condition (e.g. "TLC2"); only recorded."""
    driver: DriverParams | None = None
    """The simulated driver; None = the median driver ``DriverParams()``."""

    def __post_init__(self) -> None:
        if not isinstance(self.condition, str):
            raise ValueError(f"condition must be a label, got {self.condition!r}")
        if not isinstance(self.drive, DriveSpec):
            raise ValueError(f"drive must be a DriveSpec, got {type(self.drive).__name__}")

    @property
    def lane_width(self) -> float:
        """[m]"""
        return self.drive.lane_width

    @property
    def driver_params(self) -> DriverParams:
        return self.driver if self.driver is not None else DriverParams()


@dataclass(frozen=True)
class ModelParams:
    """The car, its wheel and its speed profile, shared by every trial of a batch."""

    vehicle: VehicleParams = field(default_factory=VehicleParams)
    wheel: SteeringWheelParams = field(default_factory=SteeringWheelParams)
    speed: SpeedProfile = field(default_factory=SpeedProfile)


def model_for(specs: Sequence[TrialSpec], model: ModelParams | None = None) -> ModelParams:
    """``model`` (default ``ModelParams()``) cruising at the speed the drives share [m/s]."""
    model = model or ModelParams()
    speeds = {spec.drive.speed for spec in specs}
    if len(speeds) > 1:
        raise ValueError(f"trials of one batch must share a speed, got {sorted(speeds)} m/s")
    if not speeds:
        return model
    speed = dataclasses.replace(model.speed, cruise_speed=speeds.pop())
    return dataclasses.replace(model, speed=speed)


# --- the kernel -------------------------------------------------------------------------


@njit(cache=True)
def _rates(
    x,
    intent,
    hold,
    noise,
    effort,
    guidance,
    driver,
    starts,
    curvatures,
    vehicle,
    wheel,
    profile,
    measured,
    segment,
):
    """Time derivatives of (s, y, ψ_e, v_y, r, θ, θ̇, u) for one trial (``starts`` and
    ``curvatures``: the road's first two kernel arrays)."""
    s, y, psi, vy, r, angle, rate, u = x
    kappa = segment_curvature(s, segment_near(s, segment, starts), starts, curvatures)
    ds, dy, dpsi = lane_rates(y, psi, u, vy, r, vehicle[2], kappa)
    dvy, dr = single_track_rates(vy, r, u, angle / vehicle[6], vehicle)
    if measured:
        dangle, drate = 0.0, 0.0  # a hardware wheel: its angle is held over the step
    else:
        torque = limb_torque(intent, angle, rate, hold, noise, effort, driver) + guidance
        dangle, drate = wheel_rates(angle, rate, torque, wheel)
    du = speed_rate(s, u, profile)
    return (ds, dy, dpsi, dvy, dr, dangle, drate, du)


@njit(cache=True)
def _rk4(
    x,
    dt,
    intent,
    hold,
    noise,
    effort,
    guidance,
    driver,
    starts,
    curvatures,
    vehicle,
    wheel,
    profile,
    measured,
    segment,
):
    k1 = _rates(
        x, intent, hold, noise, effort, guidance, driver, starts, curvatures, vehicle, wheel,
        profile, measured, segment,
    )  # fmt: skip
    x2 = (
        x[0] + 0.5 * dt * k1[0],
        x[1] + 0.5 * dt * k1[1],
        x[2] + 0.5 * dt * k1[2],
        x[3] + 0.5 * dt * k1[3],
        x[4] + 0.5 * dt * k1[4],
        x[5] + 0.5 * dt * k1[5],
        x[6] + 0.5 * dt * k1[6],
        x[7] + 0.5 * dt * k1[7],
    )
    k2 = _rates(
        x2, intent, hold, noise, effort, guidance, driver, starts, curvatures, vehicle, wheel,
        profile, measured, segment,
    )  # fmt: skip
    x3 = (
        x[0] + 0.5 * dt * k2[0],
        x[1] + 0.5 * dt * k2[1],
        x[2] + 0.5 * dt * k2[2],
        x[3] + 0.5 * dt * k2[3],
        x[4] + 0.5 * dt * k2[4],
        x[5] + 0.5 * dt * k2[5],
        x[6] + 0.5 * dt * k2[6],
        x[7] + 0.5 * dt * k2[7],
    )
    k3 = _rates(
        x3, intent, hold, noise, effort, guidance, driver, starts, curvatures, vehicle, wheel,
        profile, measured, segment,
    )  # fmt: skip
    x4 = (
        x[0] + dt * k3[0],
        x[1] + dt * k3[1],
        x[2] + dt * k3[2],
        x[3] + dt * k3[3],
        x[4] + dt * k3[4],
        x[5] + dt * k3[5],
        x[6] + dt * k3[6],
        x[7] + dt * k3[7],
    )
    k4 = _rates(
        x4, intent, hold, noise, effort, guidance, driver, starts, curvatures, vehicle, wheel,
        profile, measured, segment,
    )  # fmt: skip
    h = dt / 6.0
    return (
        x[0] + h * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
        x[1] + h * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
        x[2] + h * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]),
        x[3] + h * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3]),
        x[4] + h * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4]),
        x[5] + h * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5]),
        x[6] + h * (k1[6] + 2.0 * k2[6] + 2.0 * k3[6] + k4[6]),
        x[7] + h * (k1[7] + 2.0 * k2[7] + 2.0 * k3[7] + k4[7]),
    )


@njit(cache=True)
def _update_outputs(state, out, i, road, vehicle):
    """Road curvature, segment, and the front-axle centre's course error, speed and path
    curvature at the current state of trial i."""
    starts, curvatures = road[0], road[1]
    segment = segment_near(state[i, S], int(out[i, OUT_SEGMENT]), starts)
    out[i, OUT_ROAD_CURVATURE] = segment_curvature(state[i, S], segment, starts, curvatures)
    out[i, OUT_SEGMENT] = segment
    sideslip = front_axle_sideslip(state[i, SPEED], state[i, VY], state[i, YAW_RATE], vehicle[2])
    course = state[i, HEAD] + sideslip
    out[i, OUT_COURSE] = course
    # Speed and path curvature from the recorded quantities (u, both angles, r), as
    # controller.vehicle.front_axle_motion gives them to the controller and the analysis.
    axle_speed = front_axle_speed(state[i, SPEED], course - state[i, HEAD])
    out[i, OUT_AXLE_SPEED] = axle_speed
    out[i, OUT_PATH_CURVATURE] = point_path_curvature(state[i, YAW_RATE], axle_speed)


@njit(cache=True, inline="always")
def _law_torque(
    law, params, course, axle_speed, curvature, lateral, heading, road_curvature, width,
    vehicle_width,
):  # fmt: skip
    """The guidance torque of law code ``law`` (:data:`LAW_REF` | :data:`LAW_TLC`) with its
    parameter row ``params`` at a trial's current state, as
    ``controller.guidance.guidance_torque`` gives it from that state (the front-axle centre's
    course, speed and path curvature, as ``controller.vehicle.front_axle_motion`` computes
    them)."""
    if law == LAW_REF:
        return reference_torque_jit(
            lateral, course, axle_speed, curvature, road_curvature,
            params[0], params[1], params[2], params[3],
        )  # fmt: skip
    return tlc_torque_jit(
        lateral, course, axle_speed, curvature, road_curvature, width, vehicle_width,
        course - heading, params[0], params[1], params[2], params[3], params[4],
    )  # fmt: skip


@njit(cache=True)
def _advance_trial(
    i,
    k_start,
    k_stop,
    law,
    params,
    lane_width,
    vehicle_width,
    state,
    out,
    finished,
    intents,
    delays,
    intent_every,
    normals,
    guidance,
    measured_angle,
    record,
    n_rows,
    record_every,
    driver,
    noise_coefficients,
    road,
    vehicle,
    wheel,
    profile,
    dt,
):
    """Advance trial i through steps ``k_start .. k_stop - 1`` (or until it finishes).

    Each step: a trial whose law code is :data:`LAW_REF` or :data:`LAW_TLC` gets its
    guidance torque from its current state (``params``, its lane width, the vehicle
    width); :data:`LAW_HELD` keeps ``guidance[i]`` as given. Then, with the torque
    ``guidance[i]`` held over the step: form the driver's intent from the current state
    and store it in the ring buffer ``intents[i]``; take the intent of ``delays[i]`` steps
    ago; step the motor noise; record a telemetry row every ``record_every`` steps;
    integrate one RK4 step; mark the trial finished once it has braked to a stop.
    ``measured_angle[i]`` (nan = none) replaces the wheel model by a hardware angle.

    The step loop is here, in the function that takes the arrays: a compiled helper
    called per step with array arguments costs two atomic reference-count updates per
    array and call, more than the step's arithmetic.
    """
    buffer_length = intents.shape[1]
    wheel_k, wheel_sat = wheel[2], wheel[3]
    stopped_speed, stop_at = profile[5], profile[4]
    for k in range(k_start, k_stop):
        if finished[i]:
            return 0
        if law != LAW_HELD:
            guidance[i] = _law_torque(
                law, params, out[i, OUT_COURSE], out[i, OUT_AXLE_SPEED],
                out[i, OUT_PATH_CURVATURE], state[i, LAT], state[i, HEAD],
                out[i, OUT_ROAD_CURVATURE], lane_width, vehicle_width,
            )  # fmt: skip
        s, y, psi, u = state[i, S], state[i, LAT], state[i, HEAD], state[i, SPEED]
        if k % intent_every == 0:
            memory = state[i, MEMORY:]
            period = intent_every * dt
            remnant_normal = normals[i, NOISE_BLOCK + k % NOISE_BLOCK]
            update_memory(memory, guidance[i], remnant_normal, driver, period)
            intents[i, k % buffer_length] = intended_wheel_angle(
                s, y, out[i, OUT_COURSE], u, driver, road, vehicle, memory, period
            )
        else:
            intents[i, k % buffer_length] = intents[i, (k - 1) % buffer_length]
        intent = intents[i, (k - delays[i]) % buffer_length]
        if intent != out[i, OUT_HELD_INTENT]:
            out[i, OUT_HELD_INTENT] = intent
            out[i, OUT_HOLD] = -centring_torque(intent, wheel_k, wheel_sat)
        hold = out[i, OUT_HOLD]
        decay, scale = noise_coefficients[i, 0], noise_coefficients[i, 1]
        noise = noise_advance(state[i, NOISE], normals[i, k % NOISE_BLOCK], decay, scale)
        state[i, NOISE] = noise
        effort = out[i, OUT_DRIVER]  # the driver's torque of the previous step
        if math.isnan(effort):
            effort = 0.0
        measured = not math.isnan(measured_angle[i])
        if measured:
            previous = state[i, WHEEL]
            state[i, WHEEL] = measured_angle[i]
            state[i, WHEEL_RATE] = (measured_angle[i] - previous) / dt
            out[i, OUT_DRIVER] = math.nan
        else:
            angle, rate = state[i, WHEEL], state[i, WHEEL_RATE]
            out[i, OUT_DRIVER] = limb_torque(intent, angle, rate, hold, noise, effort, driver)
        if k % record_every == 0:
            row = n_rows[i]
            if row < record.shape[1]:
                rec = record[i, row]
                rec[0] = state[i, TIME]
                rec[1] = s
                rec[2] = y
                rec[3] = psi
                rec[4] = u
                rec[5] = state[i, YAW_RATE]
                rec[6] = out[i, OUT_ROAD_CURVATURE]
                rec[7] = state[i, WHEEL]
                rec[8] = state[i, WHEEL_RATE]
                rec[9] = out[i, OUT_DRIVER]
                rec[10] = guidance[i]
                rec[11] = out[i, OUT_SEGMENT]
                rec[12] = state[i, VY]
                rec[13] = out[i, OUT_COURSE]
                n_rows[i] = row + 1
        x = (s, y, psi, state[i, VY], state[i, YAW_RATE], state[i, WHEEL], state[i, WHEEL_RATE], u)
        segment = int(out[i, OUT_SEGMENT])
        x = _rk4(
            x, dt, intent, hold, noise, effort, guidance[i], driver, road[0], road[1], vehicle,
            wheel, profile, measured, segment,
        )  # fmt: skip
        for j in range(8):
            state[i, j] = x[j]
        state[i, TIME] = (k + 1) * dt  # not a running sum: no drift in t
        _update_outputs(state, out, i, road, vehicle)
        if state[i, SPEED] < stopped_speed and state[i, S] > 0.5 * stop_at:
            finished[i] = True
    return 0 if finished[i] else 1


@njit(cache=True)
def _run_trials(
    k_start,
    k_stop,
    state,
    out,
    finished,
    intents,
    delays,
    intent_every,
    normals,
    laws,
    law_params,
    lane_widths,
    vehicle_width,
    guidance,
    measured_angle,
    record,
    n_rows,
    record_every,
    drivers,
    noise_coefficients,
    road,
    vehicle,
    wheel,
    profile,
    dt,
):
    """Advance every unfinished trial through steps ``k_start .. k_stop - 1`` (all within
    one block of noise normals); returns how many trials are still running.

    Before each step, a trial whose law code is :data:`LAW_REF` or :data:`LAW_TLC` gets
    its guidance torque from its current state (``law_params[i]``, its lane width, the
    vehicle width); :data:`LAW_HELD` keeps ``guidance[i]`` as given (0 for manual
    driving; the torque of the rig's controller in a TrialRun). Trials are independent,
    so each runs its steps in one go.
    """
    running = 0
    for i in range(state.shape[0]):
        law = laws[i]
        # Per-trial constants as tuples: array views in the step would cost two atomic
        # reference-count updates at every use.
        driver = to_fixed_tuple(drivers[i], N_DRIVER_COLUMNS)
        params = to_fixed_tuple(law_params[i], N_LAW_PARAMS)
        running += _advance_trial(
            i, k_start, k_stop, law, params, lane_widths[i], vehicle_width, state, out,
            finished, intents, delays, intent_every, normals, guidance, measured_angle, record,
            n_rows, record_every, driver, noise_coefficients, road, vehicle, wheel, profile, dt,
        )  # fmt: skip
    return running


# --- shared set-up ------------------------------------------------------------------------


class _Batch:
    """Arrays of a set of trials for the kernel (also used with one trial by TrialRun).

    With ``guided`` each trial's law (its drive's) is computed inside the kernel; without,
    every trial holds the torque set in :attr:`guidance` (TrialRun).
    """

    def __init__(
        self,
        specs: Sequence[TrialSpec],
        road: Road,
        dt: float,
        model: ModelParams,
        rows: int,
        *,
        guided: bool,
    ) -> None:
        if not dt > 0.0 or not math.isfinite(dt):
            raise ValueError(f"dt must be a positive number of seconds, got {dt}")
        n = len(specs)
        self.specs = list(specs)
        self.road = road
        self.dt = float(dt)
        self.model = model
        self.road_arrays = road.kernel_arrays
        self.vehicle = model.vehicle.as_tuple()
        self.wheel = model.wheel.as_tuple()
        self.profile = model.speed.as_tuple(road.length)
        width = model.vehicle.front_track
        self.drivers = np.array(
            [driver_row(spec.driver_params, spec.lane_width, width) for spec in specs]
        ).reshape(n, -1)
        self.noise_coefficients = np.array(
            [noise_coefficients(row, self.dt) for row in self.drivers], dtype=float
        ).reshape(n, 2)
        self.delays = np.array(
            [delay_steps(spec.driver_params, dt) for spec in specs], dtype=np.int64
        )
        self.state = np.zeros((n, N_STATE))
        self.out = np.zeros((n, N_OUT))
        self.out[:, OUT_HELD_INTENT] = math.nan  # no hold torque computed yet
        self.finished = np.zeros(n, dtype=np.bool_)
        self.guidance = np.zeros(n)
        self.laws = np.zeros(n, dtype=np.int64)
        self.law_params = np.zeros((n, N_LAW_PARAMS))
        if guided:
            for i, spec in enumerate(specs):
                self.laws[i], self.law_params[i] = law_code_and_params(spec.drive)
        self.vehicle_width = float(model.vehicle.front_track)
        self.measured = np.full(n, np.nan)
        self.lane_widths = np.array([spec.lane_width for spec in specs], dtype=float)
        self.generators = [np.random.default_rng(int(spec.drive.seed)) for spec in specs]
        self.normals = np.zeros((n, 2 * NOISE_BLOCK))
        self.record_every = max(1, round(1.0 / (TELEMETRY_RATE * dt)))
        self.intent_every = max(1, round(VISUAL_PERIOD / dt))
        self.record = np.zeros((n, rows, N_REC))
        self.n_rows = np.zeros(n, dtype=np.int64)
        self.k = 0
        # The ring buffer holds the intents of the last max(delay)+1 steps; it starts full
        # with the intent of the initial state (the driver has been looking already).
        self.intents = np.zeros((n, int(self.delays.max(initial=0)) + 1))
        for i in range(n):
            _update_outputs(self.state, self.out, i, self.road_arrays, self.vehicle)
            self.intents[i, :] = intended_wheel_angle(
                0.0, 0.0, 0.0, 0.0, self.drivers[i], self.road_arrays, self.vehicle,
                self.state[i, MEMORY:], 0.0,
            )  # fmt: skip

    def advance(self, steps: int) -> int:
        """Run ``steps`` >= 1 steps (fewer when all trials finish); returns how many trials
        are still running. Normals are drawn block by block, as the steps reach each block."""
        stop = self.k + steps
        while True:
            if self.k % NOISE_BLOCK == 0:
                for i, generator in enumerate(self.generators):
                    self.normals[i] = generator.standard_normal(2 * NOISE_BLOCK)
            k_stop = min(stop, (self.k // NOISE_BLOCK + 1) * NOISE_BLOCK)
            running = _run_trials(
                self.k,
                k_stop,
                self.state,
                self.out,
                self.finished,
                self.intents,
                self.delays,
                self.intent_every,
                self.normals,
                self.laws,
                self.law_params,
                self.lane_widths,
                self.vehicle_width,
                self.guidance,
                self.measured,
                self.record,
                self.n_rows,
                self.record_every,
                self.drivers,
                self.noise_coefficients,
                self.road_arrays,
                self.vehicle,
                self.wheel,
                self.profile,
                self.dt,
            )
            self.k = k_stop
            if self.k >= stop or not running:
                return running

    def recorded(self, i: int) -> pd.DataFrame:
        """The recorded 100 Hz rows of trial i (:data:`REC_COLUMNS`) and its lane width."""
        rows = self.record[i, : self.n_rows[i]]
        frame = pd.DataFrame({name: rows[:, j] for j, name in enumerate(REC_COLUMNS)})
        frame["segment"] = frame["segment"].astype(np.int32)
        frame["lane_width"] = self.specs[i].lane_width
        return frame

    def telemetry(self, i: int) -> pd.DataFrame:
        """The recorded 100 Hz rows of trial i with pose, TLC and section added."""
        rows = self.record[i, : self.n_rows[i]]
        return telemetry_frame(
            rows, self.specs[i].lane_width, self.road, self.model.vehicle.front_track
        )


def telemetry_frame(
    rows: np.ndarray, lane_width: float, road: Road, vehicle_width: float
) -> pd.DataFrame:
    """A telemetry DataFrame (:data:`TELEMETRY_COLUMNS`) from recorded kernel rows."""
    data = {name: rows[:, j] for j, name in enumerate(REC_COLUMNS)}
    s, lateral = data["s"], data["lateral_offset"]
    x, y, heading = road.pose(s, lateral) if len(s) else (s, s, s)
    speed = data["speed"]
    axle_speed, curvature, sideslip = front_axle_motion(
        speed, data["heading_error"], data["course_error"], data["yaw_rate"]
    )
    tlc = time_to_lane_crossing(
        lateral,
        data["course_error"],
        axle_speed,
        curvature,
        data["road_curvature"],
        lane_width,
        vehicle_width,
        sideslip=sideslip,
    )
    segment = data["segment"].astype(np.int32)
    n = len(s)
    data |= {
        "x": np.asarray(x, dtype=float),
        "y": np.asarray(y, dtype=float),
        "yaw": np.asarray(heading, dtype=float) + data["heading_error"],
        "lane_width": np.full(n, float(lane_width)),
        "safety_flags": np.zeros(n, dtype=np.int32),  # no rig safety layer here
        "tlc": np.asarray(tlc, dtype=float).reshape(n),
        "segment": segment,
        "section": np.asarray(SECTIONS, dtype=object)[road.section_codes[segment]],
    }
    return pd.DataFrame({name: data[name] for name in TELEMETRY_COLUMNS})


# --- many trials --------------------------------------------------------------------------


def simulate_batch(
    specs: Sequence[TrialSpec],
    road: Road | None = None,
    dt: float = 0.001,
    progress: Callable[[float], None] | None = None,
    *,
    model: ModelParams | None = None,
    duration: float | None = None,
    telemetry: bool = True,
) -> list[pd.DataFrame]:
    """Simulate ``specs`` together (vectorised) and return each trial's 100 Hz telemetry.

    The guidance torque of every trial is computed each step from its current state by its
    drive's law with its parameters (the compiled code of
    ``controller.guidance.guidance_torque``) and applied over the step (zero-order hold), as
    the real-time controller does. ``road`` defaults to
    the road of the specs (all must name the same road); all must share a speed.
    ``progress`` is called every :data:`NOISE_BLOCK` steps with the fraction of the work
    done (0..1: the mean over trials of the fraction of road driven).
    ``duration`` [s] ends every trial after that time (None: drive the road to the stop).
    ``telemetry=False`` returns only the recorded state (:data:`REC_COLUMNS` and
    ``lane_width``: what the measures need) without the world pose, TLC and section, for
    runs that keep only measures (power analysis).
    """
    specs = list(specs)
    if not specs:
        return []
    if road is None:
        names = {spec.drive.road for spec in specs}
        if len(names) != 1:
            raise ValueError(f"specs name several roads {sorted(names)}; pass one road")
        road = load_road(names.pop())
    model = model_for(specs, model)
    longest = model.speed.duration_estimate(road.length)
    if duration is not None:
        if not (math.isfinite(duration) and duration > 0.0):
            raise ValueError(f"duration must be > 0 s, got {duration}")
        longest = min(longest, float(duration))
    max_steps = round(longest / dt)
    rows = max_steps // max(1, round(1.0 / (TELEMETRY_RATE * dt))) + 2
    batch = _Batch(specs, road, dt, model, rows, guided=True)
    running = len(specs)
    while batch.k < max_steps and running:
        running = batch.advance(min(NOISE_BLOCK, max_steps - batch.k))
        if progress is not None:
            done = np.clip(batch.state[:, S] / road.length, 0.0, 1.0)
            done[batch.finished] = 1.0
            progress(float(done.mean()))
    if running and duration is None:
        raise RuntimeError(f"trials did not finish within {max_steps * dt:.0f} s")
    if progress is not None:
        progress(1.0)
    if not telemetry:
        return [batch.recorded(i) for i in range(len(specs))]
    return [batch.telemetry(i) for i in range(len(specs))]


# --- one trial, stepped from outside ----------------------------------------------------


@dataclass(frozen=True)
class TrialState:
    """Snapshot of a running trial (SI units, ISO 8855 signs)."""

    t: float
    """Time since the trial started [s]."""
    s: float
    """Distance along the lane centre [m]."""
    x: float
    """World x of the front-axle centre [m]."""
    y: float
    """World y of the front-axle centre [m]."""
    yaw: float
    """World heading of the car [rad]."""
    lateral_offset: float
    """Front-axle centre from the lane centre [m], + left."""
    heading_error: float
    """Car (body) heading − road tangent [rad], + left."""
    course_error: float
    """Direction of travel of the front-axle centre − road tangent [rad], + left."""
    lateral_velocity: float
    """v_y of the centre of gravity [m/s], + left."""
    speed: float
    """Forward speed u [m/s]."""
    yaw_rate: float
    """[rad/s], + left."""
    road_curvature: float
    """[1/m], + left."""
    path_curvature: float
    """Path curvature of the front-axle centre, yaw rate / its speed [1/m]."""
    lane_width: float
    """[m]"""
    steering_wheel_angle: float
    """[rad], + left."""
    steering_wheel_rate: float
    """[rad/s]"""
    driver_torque: float
    """Torque of the simulated driver at the start of the last step [N·m] (nan with a
    hardware wheel)."""
    guidance_torque: float
    """Guidance torque applied over the last step [N·m]."""
    segment: int
    """Road segment index."""
    section: str
    """"straight", "curve" or "winding"."""


class TrialRun:
    """One trial stepped one tick at a time (the real-time sim node's model).

    ``step(guidance_torque)`` advances ``dt`` with that torque on the wheel (zero-order
    hold); with ``wheel_angle`` (a hardware wheel's measured angle [rad]) the wheel model
    and the simulated driver are bypassed and the car steers by the measured angle.
    Same kernel and noise stream as :func:`simulate_batch`: a TrialRun fed the guidance
    torque of its own state reproduces the batch's telemetry.
    """

    def __init__(
        self,
        spec: TrialSpec,
        road: Road | None = None,
        dt: float = 0.001,
        *,
        model: ModelParams | None = None,
    ) -> None:
        self.spec = spec
        self.road = road if road is not None else load_road(spec.drive.road)
        self.model = model_for([spec], model)
        self._batch = _Batch([spec], self.road, dt, self.model, rows=1, guided=False)
        self._section_names = [SECTIONS[code] for code in self.road.section_codes]
        """The section of each road segment, by segment index."""
        self.dt = self._batch.dt

    @property
    def finished(self) -> bool:
        """True once the car has braked to a stop at the end of the road."""
        return bool(self._batch.finished[0])

    @property
    def t(self) -> float:
        return float(self._batch.state[0, TIME])

    @property
    def progress(self) -> float:
        """Fraction of the road driven [0..1]."""
        return min(max(float(self._batch.state[0, S]) / self.road.length, 0.0), 1.0)

    def step(self, guidance_torque: float, wheel_angle: float | None = None) -> None:
        """Advance one tick with ``guidance_torque`` [N·m] (+ CCW) held over the step."""
        if self.finished:
            return
        batch = self._batch
        torque = float(guidance_torque)
        if not math.isfinite(torque):
            raise ValueError(f"guidance_torque must be finite, got {guidance_torque!r}")
        batch.guidance[0] = torque
        if wheel_angle is None:
            batch.measured[0] = math.nan
        else:
            angle = float(wheel_angle)
            if not math.isfinite(angle):
                raise ValueError(f"wheel_angle must be finite, got {wheel_angle!r}")
            batch.measured[0] = angle
        batch.advance(1)

    @property
    def state(self) -> TrialState:
        row = self._batch.state[0]
        out = self._batch.out[0]
        s, lateral = float(row[S]), float(row[LAT])
        x, y, heading = centre_pose(s, lateral, *self.road.kernel_arrays)
        segment = int(out[OUT_SEGMENT])
        return TrialState(
            t=float(row[TIME]),
            s=s,
            x=x,
            y=y,
            yaw=heading + float(row[HEAD]),
            lateral_offset=lateral,
            heading_error=float(row[HEAD]),
            course_error=float(out[OUT_COURSE]),
            lateral_velocity=float(row[VY]),
            speed=float(row[SPEED]),
            yaw_rate=float(row[YAW_RATE]),
            road_curvature=float(out[OUT_ROAD_CURVATURE]),
            path_curvature=float(out[OUT_PATH_CURVATURE]),
            lane_width=self.spec.lane_width,
            steering_wheel_angle=float(row[WHEEL]),
            steering_wheel_rate=float(row[WHEEL_RATE]),
            driver_torque=float(out[OUT_DRIVER]),
            guidance_torque=float(self._batch.guidance[0]),
            segment=segment,
            section=self._section_names[segment],
        )

    def vehicle_state_values(self) -> tuple[float, ...]:
        """The current state as the fields of ``controller.messages.VehicleState`` after
        ``seq``, in their order (t, s, lateral_offset, heading_error, speed, yaw_rate,
        road_curvature, lane_width, steering_wheel_angle, lateral_velocity, course_error):
        what the sim node puts on the wire every step, read straight from the kernel's
        arrays (no :class:`TrialState`)."""
        row = self._batch.state[0].tolist()
        out = self._batch.out[0].tolist()
        return (
            row[TIME],
            row[S],
            row[LAT],
            row[HEAD],
            row[SPEED],
            row[YAW_RATE],
            out[OUT_ROAD_CURVATURE],
            self.spec.lane_width,
            row[WHEEL],
            row[VY],
            out[OUT_COURSE],
        )

    def telemetry_row(self) -> dict:
        """Every :data:`TELEMETRY_COLUMNS` entry for the current state (tlc computed here,
        by the compiled kernel of ``time_to_lane_crossing``: the sim node takes a row every
        10 ms)."""
        row = self._batch.state[0].tolist()
        out = self._batch.out[0].tolist()
        s, lateral, heading_error = row[S], row[LAT], row[HEAD]
        course_error, speed, yaw_rate = out[OUT_COURSE], row[SPEED], row[YAW_RATE]
        road_curvature, lane_width = out[OUT_ROAD_CURVATURE], self.spec.lane_width
        x, y, yaw, tlc = _pose_and_tlc(
            s,
            lateral,
            heading_error,
            course_error,
            speed,
            yaw_rate,
            road_curvature,
            lane_width,
            self.model.vehicle.front_track,
            *self.road.kernel_arrays,
        )
        segment = int(out[OUT_SEGMENT])
        values = {
            "t": row[TIME],
            "s": s,
            "x": x,
            "y": y,
            "yaw": yaw,
            "lateral_offset": lateral,
            "heading_error": heading_error,
            "course_error": course_error,
            "lateral_velocity": row[VY],
            "speed": speed,
            "yaw_rate": yaw_rate,
            "road_curvature": road_curvature,
            "lane_width": lane_width,
            "steering_wheel_angle": row[WHEEL],
            "steering_wheel_rate": row[WHEEL_RATE],
            "driver_torque": out[OUT_DRIVER],
            "guidance_torque": float(self._batch.guidance[0]),
            "safety_flags": 0,  # the sim node fills in what the rig's safety layer did
            "tlc": tlc,
            "segment": segment,
            "section": self._section_names[segment],
        }
        return {name: values[name] for name in TELEMETRY_COLUMNS}


_BOTH_SIDES = SIDES["both"]


@njit(cache=True)
def _pose_and_tlc(
    s,
    lateral,
    heading_error,
    course_error,
    speed,
    yaw_rate,
    road_curvature,
    lane_width,
    vehicle_width,
    starts,
    curvatures,
    x0,
    y0,
    h0,
):
    """World x, y and yaw of a state and the TLC of its path (both boundaries): what
    :func:`telemetry_frame` computes for recorded rows, for one state."""
    x, y, heading = centre_pose(s, lateral, starts, curvatures, x0, y0, h0)
    sideslip = course_error - heading_error
    axle_speed = front_axle_speed(speed, sideslip)
    curvature = point_path_curvature(yaw_rate, axle_speed)
    tlc = tlc_jit(
        lateral,
        course_error,
        axle_speed,
        curvature,
        road_curvature,
        lane_width,
        vehicle_width,
        sideslip,
        _BOTH_SIDES,
    )
    return x, y, heading + heading_error, tlc
