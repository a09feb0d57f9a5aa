"""Simulated drivers: a two-point visual steering model that applies torque to the wheel.

The driver shares the steering wheel with the guidance motor (haptic shared control,
Abbink, Mulder & Boer 2012), so it outputs a torque, not an angle:

1. Perception (two-point model, Salvucci & Gray 2004; Land & Horwood 1995). The driver
   looks at a far point on the road ``far_time`` s ahead and a near point ``near_distance``
   m ahead, both at its aimed lateral position, and measures their visual angles θ_far,
   θ_near from the direction in which it travels: the course of the front-axle centre,
   its viewpoint (exact geometry of the road). Pure pursuit steers the path, so the
   angles are taken from the path's tangent, not from the body heading, which differs
   from it by the sideslip (ours, docs/science.md).
2. Satisficing (Summala 2007; Boer 1999). Inside a tolerance band of ±``tolerance`` m
   around its preferred lateral position the driver is content to keep its lateral
   position and only aligns with the road; outside, it aims back at the band's edge:

       e = y − y_pref;   y_aim = y − sign(e)·max(|e| − tolerance, 0)

3. Steering intent. Both points are pursued (pure pursuit, Coulter 1992): the path
   curvature that reaches a point at distance ℓ and visual angle θ is 2·sin θ/ℓ, blended

       κ_cmd = (1 − w_near)·2·sin θ_far/ℓ_far + w_near·2·sin θ_near/ℓ_near

   and turned into a wheel angle with the driver's internal model of the car's steady-state
   response (4) of ``controller.vehicle``, scaled by its individual accuracy g:

       θ_intent = g · i_s · (L + K_us·u²) · κ_cmd

4. Perception-action delay τ: the intent acts τ s after it was formed (ring buffer in the
   simulation).
5. Arms (neuromuscular impedance, e.g. Pick & Cole 2007; Abbink et al. 2011): the hands
   hold the wheel to the intent through a stiffness and a damping, plus the torque the
   driver has learned the centring spring needs at that angle, plus motor noise n(t), a
   first-order (Ornstein-Uhlenbeck) process of standard deviation σ_n and time constant τ_n:

       T_driver = K·(θ_intent − θ) − B_limb·θ̇ − T_c(θ_intent) + n,  K = K_limb·(1 + c·|T_g|)

   A stiff driver resists the guidance torque, a compliant one yields to it: in a steady
   state the guidance T_g turns the wheel by about T_g / (K + k_c). The arms stiffen with
   the torque they feel (c), as muscles do, so a strong pull is resisted more.

Individual differences: :func:`draw_cohort` draws N drivers reproducibly from the
distributions of :data:`COHORT_DISTRIBUTIONS` (documented, with the reasoning for each),
then lets each adapt its preview to its own delay (crossover model, :func:`adapt_to_delay`).
The distributions are set (ours) so that a cohort's manual driving on the 3 m road lands
near the paper's MAN column of Table 1 (mean |lateral position| 0.28 m, SD 0.31 m, median
TLC 1.9 s); the guided conditions are not tuned, they follow from the model.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

import numpy as np
from numba import njit

import controller.road as road_module
import controller.vehicle as vehicle_module
from controller.kernels import drop_stale_numba_cache
from controller.road import centre_pose
from controller.vehicle import PAPER_SPEED, SteeringWheelParams

# The kernels below call compiled code of controller/road.py and controller/vehicle.py.
drop_stale_numba_cache(__file__, (road_module.__file__, vehicle_module.__file__))


@dataclass(frozen=True)
class DriverParams:
    """One simulated driver (defaults: the cohort's median driver)."""

    perception_delay: float = 0.2
    """τ: perception-action delay [s] (lane keeping: 0.15-0.3 s)."""
    far_time: float = 1.4
    """Preview time of the far point [s] (the far point is ``speed·far_time`` m ahead)."""
    near_distance: float = 10.0
    """Distance of the near point [m] (Salvucci & Gray 2004: about 10 m)."""
    near_weight: float = 0.1
    """w_near: share of the near point in the commanded curvature [-]."""
    tolerance: float = 0.17
    """Half-width of the satisficing band around the preferred lateral position [m]."""
    preferred_offset: float = 0.0
    """y_pref: preferred lateral position of the front-axle centre [m], + left."""
    model_gain: float = 1.0
    """g: accuracy of the internal model of the car's steering response [-] (1 = exact)."""
    limb_stiffness: float = 15.0
    """K_limb: stiffness of the arms on the wheel [N·m/rad]."""
    limb_damping: float = 0.8
    """B_limb: damping of the arms on the wheel [N·m·s/rad]."""
    stiffening: float = 1.0
    """c: relative growth of the arm stiffness per N·m of felt guidance torque [1/(N·m)]
    (muscle stiffness rises with the torque carried; Hunter & Kearney 1982)."""
    motor_noise: float = 0.32
    """σ_n: standard deviation of the motor-noise torque [N·m]."""
    motor_noise_time: float = 0.8
    """τ_n: time constant of the motor noise [s]."""
    min_far_distance: float = 15.0
    """The far point is never nearer than this [m] (low speed at the start and the stop)."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not math.isfinite(value):
                raise ValueError(f"DriverParams.{f.name} must be finite, got {value}")
        for name in (
            "far_time",
            "near_distance",
            "limb_stiffness",
            "motor_noise_time",
            "min_far_distance",
            "model_gain",
        ):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"DriverParams.{name} must be > 0, got {getattr(self, name)}")
        for name in ("perception_delay", "tolerance", "limb_damping", "motor_noise", "stiffening"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"DriverParams.{name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.near_weight <= 1.0:
            raise ValueError(f"DriverParams.near_weight must be in [0, 1], got {self.near_weight}")

    def as_array(self) -> np.ndarray:
        """The numbers in :data:`PARAM_NAMES` order (one row of the kernels' driver table)."""
        return np.array([getattr(self, name) for name in PARAM_NAMES], dtype=float)

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


PARAM_NAMES = tuple(f.name for f in fields(DriverParams))
"""Column order of the driver table passed to the numba kernels."""
(
    _DELAY,
    _FAR_TIME,
    _NEAR_DISTANCE,
    _NEAR_WEIGHT,
    _TOLERANCE,
    _PREFERRED,
    _MODEL_GAIN,
    _LIMB_K,
    _LIMB_B,
    _STIFFENING,
    _NOISE,
    _NOISE_TIME,
    _MIN_FAR,
) = range(len(PARAM_NAMES))


@dataclass(frozen=True)
class Distribution:
    """A documented distribution of one driver parameter."""

    kind: str
    """"normal" (location = mean, scale = SD) or "lognormal" (location = median,
    scale = SD of the log)."""
    location: float
    scale: float
    low: float
    """Draws are clipped to [low, high] (physiological or geometric limits)."""
    high: float
    reason: str


# fmt: off
_COHORT_TABLE = (
    # name, kind, location, scale, low, high, reason
    ("perception_delay", "normal", 0.2, 0.03, 0.12, 0.3,
     "visual-motor delay of lane keeping, 0.15-0.3 s (McRuer et al. 1977)"),
    ("far_time", "lognormal", 1.4, 0.15, 1.0, 2.2,
     "far-point time headway of 1-2 s (Land & Horwood 1995; Salvucci & Gray 2004)"),
    ("near_weight", "normal", 0.1, 0.03, 0.03, 0.2,
     "the near point mainly damps heading: a small share of the command"),
    ("tolerance", "lognormal", 0.17, 0.3, 0.05, 0.45,
     "satisficing band (Summala 2007); sets MAN's SD of lateral position (paper 0.31 m)"),
    ("preferred_offset", "normal", 0.0, 0.18, -0.4, 0.4,
     "own preferred lateral position; sets MAN's mean |lateral position| (paper 0.28 m)"),
    ("model_gain", "normal", 1.0, 0.08, 0.8, 1.2,
     "internal-model error of the steering response: curve cutting (> 1) or lagging"),
    ("limb_stiffness", "lognormal", 15.0, 0.3, 7.0, 35.0,
     "relaxed to co-contracted arms on a wheel, 5-50 N·m/rad (Pick & Cole 2007)"),
    ("limb_damping", "lognormal", 0.8, 0.2, 0.4, 1.6,
     "arm damping on the wheel, about 1 N·m·s/rad (Pick & Cole 2007)"),
    ("motor_noise", "lognormal", 0.32, 0.25, 0.12, 0.65,
     "motor noise torque; with its time constant sets MAN's median TLC (paper 1.9 s)"),
    ("motor_noise_time", "lognormal", 0.8, 0.2, 0.4, 2.0,
     "slow wander of the motor output (drift rather than tremor)"),
)
# fmt: on
COHORT_DISTRIBUTIONS: dict[str, Distribution] = {
    row[0]: Distribution(*row[1:]) for row in _COHORT_TABLE
}
"""How the cohort's drivers differ (ours); parameters not listed keep their default."""


def draw_cohort(n: int, seed: int) -> list[DriverParams]:
    """``n`` drivers drawn reproducibly from :data:`COHORT_DISTRIBUTIONS` with ``seed``.

    Driver k depends only on (seed, k), so a cohort of 12 is the first 12 of a cohort of 24.
    """
    if not isinstance(n, int) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    drivers = []
    for k in range(n):
        rng = np.random.default_rng([int(seed), k])
        values = {}
        for name, dist in COHORT_DISTRIBUTIONS.items():
            z = rng.standard_normal()
            if dist.kind == "normal":
                value = dist.location + dist.scale * z
            elif dist.kind == "lognormal":
                value = dist.location * math.exp(dist.scale * z)
            else:
                raise ValueError(f"unknown distribution kind {dist.kind!r}")
            values[name] = float(min(max(value, dist.low), dist.high))
        drivers.append(adapt_to_delay(DriverParams(**values)))
    return drivers


CROSSOVER_LIMIT = 0.6
"""Largest heading-loop gain × effective delay a driver accepts [-] (see adapt_to_delay)."""


def heading_gain(driver: DriverParams, speed: float = PAPER_SPEED) -> float:
    """Small-angle gain from heading error to commanded path curvature × speed [1/s].

    Linearising step 3 on a straight road: κ_cmd ≈ −ψ·(2(1 − w)/(u·T_far) + 2w/D_near), so
    the heading loop closes with gain u·κ_cmd/ψ = 2(1 − w)/T_far + 2w·u/D_near.
    """
    w = driver.near_weight
    far = max(speed * driver.far_time, driver.min_far_distance)
    return speed * (2.0 * (1.0 - w) / far + 2.0 * w / driver.near_distance)


def effective_delay(driver: DriverParams, wheel: SteeringWheelParams | None = None) -> float:
    """Perception-action delay plus the lag of arms and wheel, (B_limb + B)/(K_limb + k_c) [s]."""
    wheel = wheel or SteeringWheelParams()
    lag = (driver.limb_damping + wheel.damping) / (driver.limb_stiffness + wheel.centring_stiffness)
    return driver.perception_delay + lag


def adapt_to_delay(driver: DriverParams, limit: float = CROSSOVER_LIMIT) -> DriverParams:
    """The driver a human with these parameters becomes: slower when it is slow.

    Crossover model (McRuer & Jex 1967): operators set their gain so that the loop keeps
    its phase margin, i.e. gain × effective delay stays bounded. A driver whose heading
    gain × effective delay exceeds ``limit`` uses the near point less (weight × f, with
    f = limit / (gain × delay)) and looks further ahead, just so far that the product is
    ``limit``. Without this, a few drawn drivers (long delay, compliant arms, short
    preview) weave without bound, which no licensed driver does.
    """
    delay = effective_delay(driver)
    product = heading_gain(driver) * delay
    if product <= limit:
        return driver
    near_weight = driver.near_weight * limit / product
    near_part = 2.0 * near_weight * PAPER_SPEED / driver.near_distance
    far_time = 2.0 * (1.0 - near_weight) / (limit / delay - near_part)
    return replace(driver, far_time=far_time, near_weight=near_weight)


# --- numba model functions -----------------------------------------------------------------


@njit(cache=True)
def aimed_lateral_offset(lateral_offset, preferred_offset, tolerance):
    """y_aim: the lateral position the driver steers for (satisficing band) [m]."""
    error = lateral_offset - preferred_offset
    excess = abs(error) - tolerance
    if excess <= 0.0:
        return lateral_offset
    return lateral_offset - math.copysign(excess, error)


@njit(cache=True)
def _pursuit_curvature(s_point, aim, vx, vy, course, starts, curvatures, x0, y0, h0):
    """2·sin θ / ℓ for the road point at (s_point, aim) seen from (vx, vy) travelling
    in the world direction ``course``."""
    px, py, _ = centre_pose(s_point, aim, starts, curvatures, x0, y0, h0)
    dx = px - vx
    dy = py - vy
    distance = math.hypot(dx, dy)
    if distance == 0.0:
        return 0.0
    angle = math.atan2(dy, dx) - course
    return 2.0 * math.sin(angle) / distance


@njit(cache=True)
def intended_wheel_angle(s, lateral_offset, course_error, speed, driver, road, vehicle):
    """θ_intent [rad]: the wheel angle the driver aims for now (steps 1-3 of the module).

    ``course_error`` [rad] is the front-axle centre's direction of travel − the road
    tangent (``controller.vehicle.front_axle_velocity``). ``driver`` is a
    :meth:`DriverParams.as_array` row, ``road`` the road's kernel arrays, ``vehicle``
    :meth:`controller.vehicle.VehicleParams.as_tuple`.
    """
    starts, curvatures, x0, y0, h0 = road
    vx, vy, road_heading = centre_pose(s, lateral_offset, starts, curvatures, x0, y0, h0)
    course = road_heading + course_error
    aim = aimed_lateral_offset(lateral_offset, driver[_PREFERRED], driver[_TOLERANCE])
    far = max(speed * driver[_FAR_TIME], driver[_MIN_FAR])
    near = driver[_NEAR_DISTANCE]
    w = driver[_NEAR_WEIGHT]
    curvature = (1.0 - w) * _pursuit_curvature(s + far, aim, vx, vy, course, *road) + (
        w * _pursuit_curvature(s + near, aim, vx, vy, course, *road)
    )
    mass, _inertia, a, b, cf, cr, ratio, _v_kin, _v_dyn, _tau_kin = vehicle
    wheelbase = a + b
    understeer = (mass / wheelbase) * (b / cf - a / cr)
    return driver[_MODEL_GAIN] * ratio * (wheelbase + understeer * speed * speed) * curvature


@njit(cache=True)
def limb_torque(intent, angle, angular_rate, hold_torque, noise, felt_torque, driver):
    """T_driver [N·m] = K·(θ_intent − θ) − B_limb·θ̇ + T_hold + n (step 5).

    K = K_limb·(1 + c·|T_felt|) stiffens with the external (guidance) torque the hands
    feel, ``felt_torque`` [N·m]: muscle stiffness grows with the torque the muscles carry.
    """
    stiffness = driver[_LIMB_K] * (1.0 + driver[_STIFFENING] * abs(felt_torque))
    return stiffness * (intent - angle) - driver[_LIMB_B] * angular_rate + hold_torque + noise


@njit(cache=True)
def noise_step(noise, standard_normal, driver, dt):
    """One exact step of the Ornstein-Uhlenbeck motor noise [N·m]."""
    decay = math.exp(-dt / driver[_NOISE_TIME])
    return decay * noise + driver[_NOISE] * math.sqrt(1.0 - decay * decay) * standard_normal


def delay_steps(driver: DriverParams, dt: float) -> int:
    """The perception-action delay in whole simulation steps."""
    return round(driver.perception_delay / dt)
