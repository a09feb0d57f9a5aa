"""Simulated drivers: a two-level visual steering model whose arms share the wheel with the
guidance motor.

The driver outputs a torque, not an angle (haptic shared control, Abbink, Mulder & Boer
2012). Every visual frame (:data:`VISUAL_PERIOD`) it forms an intended
wheel angle (steps 1-5); its arms turn the delayed intent into torque (step 6). Each
choice, its references and what is ours are in docs/science.md ("Simulated drivers").

1. **Perception with remnant.** The driver sees the road from the front-axle centre along
   its course (the direction of travel, docs/science.md), with a perceptual remnant r(t)
   on that direction: an Ornstein-Uhlenbeck process of SD ``remnant`` [rad] and time
   constant ``remnant_time`` (McRuer & Jex 1967: the remnant of a human operator is
   broadband noise injected at the perception).
2. **The line it wants (curve cutting, shared control).** Its aimed line is its own
   preferred lateral position plus an inward offset in curves proportional to the curvature
   of the road at its far point (curve cutting, Godthelp 1986; the tangent-point / inside
   line of Land & Lee 1994 and Boer 1996):

       y_line = y_pref + c_cut·κ(s + ℓ_far)·R_ref + y_shift,     R_ref = 500 m

   and y_shift, the part of that line it has yielded to the guidance: a first-order lag
   (``compliance_time``) towards ``compliance`` × the cue it takes from the guidance
   torque it feels, y_shift → c_T·T_g/(|T_g| + T_cue). The felt torque tells the driver
   which way the system wants the car, and once clearly felt a stronger torque adds little
   news (the cue saturates, half at ``cue_torque``); a compliant driver moves its line, a
   stubborn one keeps it and holds the torque
   (conflict, Mulder, Abbink & Boer 2008; the driver's trade-off between its own path and
   the force it must hold, Saleh et al. 2013).
3. **Satisficing on time to lane crossing** (Summala 2007; Boer 2016; Kolekar et al.): the
   driver is content anywhere within a band around its line whose half-width shrinks with
   the TLC it perceives (first-order: margin / lateral speed, Godthelp et al. 1984):

       b = tolerance · TLC_p / (TLC_p + TLC_sat),   y_target = y − sign(e)·max(|e| − b, 0)

   with e = y − y_line: with a long TLC a wide band, with a short one it corrects.
4. **Two-level steering** (Donges 1978; Salvucci & Gray 2004). Guidance level: pure
   pursuit of a far point ``far_time`` s ahead and a near point ``near_distance`` m ahead on
   the target line (Coulter 1992: path curvature 2·sin θ/ℓ for a point at distance ℓ and
   visual angle θ), blended by ``near_weight``. Stabilisation level: the near point's
   compensatory error c = 2·sin θ_near/ℓ_near − κ(s + ℓ_near) (what the road's own bend
   does not explain) with an integral term (gain ``integral_gain``, which nulls slow drift,
   Salvucci & Gray's k_I) and a rate term (time ``rate_time``, their θ̇ terms):

       κ_cmd = (1 − w)·κ_far + w·κ_near + k_I·∫c dt + T_R·ċ

   turned into a wheel angle by the driver's internal model of the car's steady-state
   response (4) of ``controller.vehicle``, scaled by its accuracy g:
   θ_intent = g·i_s·(L + K_us·u²)·κ_cmd. How actively the driver steers, k_s
   (``steering_gain``, 1 for every drawn driver: a diagnostic, docs/science.md "How actively
   people steer"), scales the feedback part of κ_cmd: κ_cmd → κ_bend + k_s·(κ_cmd − κ_bend),
   κ_bend the blend of both points' pursuit from the car's own offset along the road's
   tangent (what the bend alone asks).
5. **Intermittent corrections** (drivers-4; Gordon & Srinivasan 2014; Martínez-García,
   Zhang & Gordon 2016; Markkula et al. 2018; Johns & Cole 2015): when the perceived TLC
   falls below ``correction_tlc`` the driver starts an open-loop corrective pulse, a
   raised-cosine path curvature of duration ``correction_time`` that turns its course by
   −``correction_gain`` × the perceived course error χ_p at its start:

       κ_p(t) = a·(1 − cos 2π·t/T_c),   a = −k_c·χ_p·(1 − c_g) / (u·T_c)

   where c_g = T_a/(T_a + T_cue) is the cue of a guidance torque T_a that already turns
   the car back (the driver corrects what the system leaves). During the pulse the
   continuous loop hands the course over to it (it sees the course error scaled by
   1 − (1 − cos 2π·t/T_c)/2); the next pulse may start two perception delays after it ended.
   Stability rule (:func:`adapt_pulses`): a drawn driver's k_c is shrunk until its
   linearised straight-road loop settles after a pulse with 1.25 × that gain.
6. **Arms** (neuromuscular admittance, Pick & Cole 2007; Abbink et al. 2011; Katzourakis
   et al. 2012): the intent acts after the perception-action delay τ; the hands hold the
   wheel to it through a stiffness that rises with the driver's own effort (co-contraction:
   muscles that push harder are stiffer, Hunter & Kearney 1982), a damping, the torque
   learned for the centring spring at the intended angle, and motor noise n(t) (OU,
   ``motor_noise``, ``motor_noise_time``) whose size grows with the torque the muscles
   produce (signal-dependent noise, Harris & Wolpert 1998):

       T_driver = K·(θ_intent − θ) − B_limb·θ̇ − T_c(θ_intent) + n·(1 + k_sdn·|T_effort|),
       K = K_limb·(1 + c_cc·|T_effort|)

   with T_effort the driver's torque of the previous step. The guidance torque T_g acts on
   the wheel beside it (controller.simulation): a compliant arm lets it turn the wheel by
   about T_g / (K + k_c) before the visual loop answers.

Individual differences: :func:`draw_cohort` draws N drivers reproducibly from the cohort
distributions (literature priors in :data:`COHORT_DISTRIBUTIONS`, fitted locations and
scales from the calibration file ``data/calibration/drivers-v2.json``, see
``backend.analysis.calibration``) and lets each adapt its preview to its delay
(:func:`adapt_to_delay`) and its pulses to their stability (:func:`adapt_pulses`).
:func:`driver_for_drive` makes the driver of one drive: its
drive-to-drive variation and its practice (a training effect) on top.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np
from numba import njit

import controller.road as road_module
import controller.vehicle as vehicle_module
from controller.kernels import drop_stale_numba_cache
from controller.road import centre_pose, segment_curvature, segment_of
from controller.vehicle import PAPER_SPEED, SteeringWheelParams, VehicleParams

# The kernels below call compiled code of controller/road.py and controller/vehicle.py.
drop_stale_numba_cache(__file__, (road_module.__file__, vehicle_module.__file__))

MODEL_VERSION = "drivers-4"
"""Version of the driver model (the calibration file names the version it was fitted to)."""
PULSE_FREE_VERSION = "drivers-3"
"""drivers-4 without corrective pulses (k_c = 0) is this version, number for number: its
calibration files are read as drivers-4 cohorts whose drivers make no pulses."""
PULSE_PARAMETERS = ("correction_tlc", "correction_gain", "correction_time")
"""The driver parameters of the corrective pulses (step 5), drawn only in drivers-4 cohorts."""
REFERENCE_RADIUS = 500.0
"""R_ref [m]: ``curve_cut`` is the inward offset on a curve of this radius (the paper's)."""


@dataclass(frozen=True)
class DriverParams:
    """One simulated driver in one drive (defaults: a median driver)."""

    perception_delay: float = 0.2
    """τ: perception-action delay [s] (lane keeping: 0.15-0.3 s)."""
    far_time: float = 1.4
    """Preview time of the far point [s] (the far point is ``speed·far_time`` m ahead)."""
    near_distance: float = 10.0
    """Distance of the near point [m] (Salvucci & Gray 2004: about 10 m)."""
    near_weight: float = 0.1
    """w_near: share of the near point in the commanded curvature [-]."""
    tolerance: float = 0.17
    """Half-width of the satisficing band at a long TLC [m]."""
    satisficing_tlc: float = 2.0
    """TLC_sat: perceived TLC at which the band is half its width [s]."""
    preferred_offset: float = 0.0
    """y_pref: preferred lateral position of the front-axle centre on straights [m], + left."""
    curve_cut: float = 0.0
    """c_cut: inward offset of the aimed line on a curve of radius R_ref [m] (curve cutting)."""
    integral_gain: float = 0.0
    """k_I = 1/T_I: integral gain on the lateral error to the target [1/s]."""
    model_gain: float = 1.0
    """g: accuracy of the internal model of the car's steering response [-] (1 = exact)."""
    steering_gain: float = 1.0
    """k_s: gain on the feedback part of the command (what the road's own bend does not
    explain), how actively the driver steers [-] (1 = drivers-3)."""
    limb_stiffness: float = 15.0
    """K_limb: stiffness of the relaxed arms on the wheel [N·m/rad]."""
    limb_damping: float = 0.8
    """B_limb: damping of the arms on the wheel [N·m·s/rad]."""
    co_contraction: float = 0.0
    """c_cc: relative growth of the arm stiffness per N·m of the driver's own torque [1/(N·m)]."""
    compliance: float = 0.0
    """c_T: how far the driver moves its line towards a clearly felt guidance cue [m]."""
    cue_torque: float = 0.1
    """T_cue: felt guidance torque at which the cue is half as clear as it gets [N·m]."""
    compliance_time: float = 2.0
    """Time constant of that yielding [s]."""
    motor_noise: float = 0.32
    """σ_n: standard deviation of the motor-noise torque at zero effort [N·m]."""
    motor_noise_time: float = 0.8
    """τ_n: time constant of the motor noise [s]."""
    signal_noise: float = 0.0
    """k_sdn: relative growth of the motor noise per N·m of the driver's torque [1/(N·m)]."""
    remnant: float = 0.0
    """σ_r: standard deviation of the perceptual remnant on the direction of travel [rad]."""
    remnant_time: float = 0.5
    """τ_r: time constant of the remnant [s]."""
    correction_tlc: float = 1.0
    """TLC_c: perceived TLC below which the driver starts a corrective pulse [s]."""
    correction_gain: float = 0.0
    """k_c: course change of a corrective pulse per rad of perceived course error [-]."""
    correction_time: float = 1.0
    """T_c: duration of one corrective pulse [s]."""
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
            "steering_gain",
            "satisficing_tlc",
            "compliance_time",
            "remnant_time",
            "cue_torque",
            "correction_tlc",
            "correction_time",
        ):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"DriverParams.{name} must be > 0, got {getattr(self, name)}")
        for name in (
            "perception_delay",
            "tolerance",
            "limb_damping",
            "motor_noise",
            "co_contraction",
            "compliance",
            "integral_gain",
            "signal_noise",
            "remnant",
            "correction_gain",
        ):
            if getattr(self, name) < 0.0:
                raise ValueError(f"DriverParams.{name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.near_weight <= 1.0:
            raise ValueError(f"DriverParams.near_weight must be in [0, 1], got {self.near_weight}")

    def as_array(self) -> np.ndarray:
        """The numbers in :data:`PARAM_NAMES` order."""
        return np.array([getattr(self, name) for name in PARAM_NAMES], dtype=float)

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


PARAM_NAMES = tuple(f.name for f in fields(DriverParams))
"""Column order of the driver's parameters in the kernels' driver table."""
(
    _DELAY,
    _FAR_TIME,
    _NEAR_DISTANCE,
    _NEAR_WEIGHT,
    _TOLERANCE,
    _SAT_TLC,
    _PREFERRED,
    _CUT,
    _INTEGRAL_GAIN,
    _MODEL_GAIN,
    _STEERING_GAIN,
    _LIMB_K,
    _LIMB_B,
    _CO_CONTRACTION,
    _COMPLIANCE,
    _CUE_TORQUE,
    _COMPLIANCE_TIME,
    _NOISE,
    _NOISE_TIME,
    _SIGNAL_NOISE,
    _REMNANT,
    _REMNANT_TIME,
    _CORRECTION_TLC,
    _CORRECTION_GAIN,
    _CORRECTION_TIME,
    _MIN_FAR,
) = range(len(PARAM_NAMES))
# After the parameters, a driver row carries what the driver sees of its drive.
_LANE_WIDTH = len(PARAM_NAMES)
_VEHICLE_WIDTH = _LANE_WIDTH + 1
N_DRIVER_COLUMNS = _VEHICLE_WIDTH + 1

# The driver's memory: per-trial states of its perception and its integrator.
MEMORY_NAMES = ("integral", "aim_shift", "remnant", "pulse_curvature", "pulse_left", "felt_torque")
INTEGRAL, AIM_SHIFT, REMNANT, PULSE_CURVATURE, PULSE_LEFT, FELT_TORQUE = range(len(MEMORY_NAMES))
N_MEMORY = len(MEMORY_NAMES)
INTEGRAL_LIMIT = 0.5
"""|k_I·∫e dt| never shifts the far point by more than this [m] (anti-windup, ours)."""
VISUAL_PERIOD = 0.01
"""The simulated driver renews its visual estimate (its intent) every this many s (ours:
100 Hz, far below its perception-action delay, and a tenth of the kernel's cost)."""
REFRACTORY_FACTOR = 2.0
"""A new corrective pulse may start only this many perception delays after the last ended:
the driver sees what its correction did before it decides again (ours)."""
EFFORT_LIMIT = 3.0
"""Stiffening and signal-dependent noise saturate at this own torque [N·m] (ours: muscles
cannot stiffen without bound; keeps the effort feedback stable)."""


def driver_row(driver: DriverParams, lane_width: float, vehicle_width: float) -> np.ndarray:
    """One row of the kernels' driver table: the parameters, then the lane width and the
    vehicle's front track [m] the driver judges its margins by."""
    return np.concatenate([driver.as_array(), [float(lane_width), float(vehicle_width)]])


@dataclass(frozen=True)
class Distribution:
    """A documented distribution of one driver parameter across the cohort."""

    kind: str
    """"normal" (location = mean, scale = SD) or "lognormal" (location = median,
    scale = SD of the log)."""
    location: float
    scale: float
    low: float
    """Draws are clipped to [low, high] (physiological or geometric limits)."""
    high: float
    reason: str

    def draw(self, z: float) -> float:
        if self.kind == "normal":
            value = self.location + self.scale * z
        elif self.kind == "lognormal":
            value = self.location * math.exp(self.scale * z)
        else:
            raise ValueError(f"unknown distribution kind {self.kind!r}")
        return float(min(max(value, self.low), self.high))


# fmt: off
_COHORT_TABLE = (
    # name, kind, location, scale, low, high, reason
    ("perception_delay", "normal", 0.2, 0.03, 0.12, 0.3,
     "visual-motor delay of lane keeping, 0.15-0.3 s (McRuer et al. 1977)"),
    ("far_time", "lognormal", 1.4, 0.15, 1.0, 2.2,
     "far-point time headway of 1-2 s (Land & Horwood 1995; Salvucci & Gray 2004)"),
    ("near_weight", "normal", 0.1, 0.03, 0.03, 0.2,
     "the near point mainly damps heading: a small share of the command"),
    ("tolerance", "lognormal", 0.2, 0.3, 0.05, 0.5,
     "satisficing band at long TLC (Summala 2007; Boer 2016)"),
    ("satisficing_tlc", "lognormal", 2.0, 0.25, 0.8, 5.0,
     "TLC below which drivers start correcting, 1-3 s (Godthelp 1986; Van Winsum 2000)"),
    ("preferred_offset", "normal", 0.0, 0.1, -0.4, 0.4,
     "own preferred lateral position on straights"),
    ("curve_cut", "normal", 0.35, 0.1, 0.0, 0.7,
     "inward offset in 500 m curves, 0.1-0.5 m (Godthelp 1986; Mulder et al. 2008)"),
    ("integral_gain", "lognormal", 0.1, 0.3, 0.03, 0.3,
     "slow trim that nulls drift, T_I ≈ 10 s (Salvucci & Gray 2004's k_I; below crossover)"),
    ("model_gain", "normal", 1.0, 0.05, 0.85, 1.15,
     "accuracy of the internal model of the steering response"),
    ("limb_stiffness", "lognormal", 15.0, 0.2, 10.0, 60.0,
     "relaxed to co-contracted arms on a wheel, 5-50 N·m/rad (Pick & Cole 2007)"),
    ("limb_damping", "lognormal", 0.7, 0.2, 0.4, 1.0,
     "arm damping on the wheel, about 1 N·m·s/rad (Pick & Cole 2007)"),
    ("co_contraction", "lognormal", 1.0, 0.3, 0.2, 3.0,
     "stiffness rising with own torque (Hunter & Kearney 1982; Abbink et al. 2011)"),
    ("compliance", "lognormal", 0.15, 0.4, 0.02, 0.6,
     "how far the line yields to a clearly felt cue (ours; shared control, Abbink et al. 2012)"),
    ("cue_torque", "lognormal", 0.1, 0.3, 0.03, 0.4,
     "felt torque at which the cue is half as clear as it gets (ours; JND about 15 %, "
     "Newberry et al. 2007)"),
    ("motor_noise", "lognormal", 0.25, 0.25, 0.08, 0.65,
     "motor noise torque at rest"),
    ("motor_noise_time", "lognormal", 0.8, 0.2, 0.4, 2.0,
     "slow wander of the motor output (drift rather than tremor)"),
    ("signal_noise", "lognormal", 0.3, 0.3, 0.05, 1.0,
     "noise growing with the motor command (Harris & Wolpert 1998)"),
    ("remnant", "lognormal", 0.003, 0.3, 0.0005, 0.01,
     "perceptual remnant on the direction of travel, about 0.2 deg (McRuer & Jex 1967)"),
    ("correction_tlc", "lognormal", 1.0, 0.25, 0.3, 3.0,
     "perceived TLC at which a corrective pulse starts, about 1 s (Godthelp et al. 1984; ours)"),
    ("correction_gain", "lognormal", 0.8, 0.4, 0.05, 1.1,
     "size of a corrective pulse: course change per perceived course error (ours)"),
    ("correction_time", "lognormal", 0.6, 0.2, 0.3, 1.5,
     "duration of a corrective pulse, whatever its size (Benderius & Markkula 2014; ours)"),
)
# fmt: on
COHORT_DISTRIBUTIONS: dict[str, Distribution] = {
    row[0]: Distribution(*row[1:]) for row in _COHORT_TABLE
}
"""The literature priors of how drivers differ (ours); parameters not listed keep their
default. The calibration file replaces locations and scales, never kinds and limits."""

DRIVE_VARIATION: dict[str, float] = {
    "tolerance": 0.15,
    "curve_cut": 0.15,
    "preferred_offset": 0.05,
    "compliance": 0.15,
    "motor_noise": 0.1,
    "remnant": 0.1,
}
"""Drive-to-drive variation of one driver: log-SD of a lognormal factor per drive, except
``preferred_offset`` (an SD in m added per drive); prior, replaced by the calibration."""
PRACTICE = {"gain": 0.3, "drives": 2.0}
"""Training effect: in the n-th drive of a session (n = 0, 1, ...) the motor noise, the
remnant and the band are (1 + gain·exp(−n/drives)) × the practised driver's (prior)."""

CALIBRATION_DIR = Path(__file__).resolve().parent.parent / "data" / "calibration"
DEFAULT_CALIBRATION = CALIBRATION_DIR / "drivers-v2.json"
"""The cohort the simulator uses by default (written by `steerlab calibrate`)."""


@dataclass(frozen=True)
class Cohort:
    """The distributions a simulated study draws its drivers from."""

    distributions: dict
    """name → :class:`Distribution`."""
    drive_variation: dict
    """name → log-SD (SD in m for ``preferred_offset``) of the drive-to-drive variation."""
    practice: dict
    """{"gain", "drives"}: the training effect."""
    source: str = "priors"
    """"priors" or the calibration file's path."""
    model_version: str = MODEL_VERSION
    """The driver-model version the cohort was fitted to (:data:`PULSE_FREE_VERSION`: its
    drivers make no corrective pulses)."""

    def fit_value(self, key: str) -> float:
        """The value of one key of :meth:`with_fit` in this cohort (ValueError for a key
        that names no cohort parameter)."""
        head, _, tail = key.partition(".")
        if head == "drive" and tail in self.drive_variation:
            return float(self.drive_variation[tail])
        if head == "practice" and tail in self.practice:
            return float(self.practice[tail])
        if head in self.distributions and tail in ("location", "scale"):
            return float(getattr(self.distributions[head], tail))
        raise ValueError(f"unknown cohort parameter {key!r}")

    def with_fit(self, fit: dict) -> Cohort:
        """This cohort with fitted values: ``"<name>.location"``, ``"<name>.scale"``,
        ``"drive.<name>"``, ``"practice.gain"`` → value."""
        distributions = dict(self.distributions)
        variation = dict(self.drive_variation)
        practice = dict(self.practice)
        for key, value in fit.items():
            head, _, tail = key.partition(".")
            if head == "drive":
                variation[tail] = float(value)
            elif head == "practice":
                practice[tail] = float(value)
            elif head in distributions and tail in ("location", "scale"):
                distributions[head] = replace(distributions[head], **{tail: float(value)})
            else:
                raise ValueError(f"unknown cohort parameter {key!r}")
        return replace(self, distributions=distributions, drive_variation=variation,
                       practice=practice)  # fmt: skip


PRIOR_COHORT = Cohort(dict(COHORT_DISTRIBUTIONS), dict(DRIVE_VARIATION), dict(PRACTICE))


def load_cohort(path: Path | str | None = DEFAULT_CALIBRATION) -> Cohort:
    """The cohort of a calibration file (``None``: the priors). A file fitted to another
    driver-model version is refused: its numbers mean something else; a file of
    :data:`PULSE_FREE_VERSION` is that model, a cohort without the pulse parameters."""
    if path is None:
        return PRIOR_COHORT
    path = Path(path)
    if not path.exists():
        if path == DEFAULT_CALIBRATION:
            return PRIOR_COHORT
        raise FileNotFoundError(f"no calibration file {path}")
    data = json.loads(path.read_text())
    version = data.get("model_version")
    if version not in (MODEL_VERSION, PULSE_FREE_VERSION):
        raise ValueError(
            f"{path} was fitted to driver model {version!r}, "
            f"this is {MODEL_VERSION!r}: run `steerlab calibrate`"
        )
    cohort = PRIOR_COHORT.with_fit(data["fit"])
    if version == PULSE_FREE_VERSION:
        kept = {n: d for n, d in cohort.distributions.items() if n not in PULSE_PARAMETERS}
        cohort = replace(cohort, distributions=kept)
    return replace(cohort, source=str(path), model_version=version)


def draw_cohort(n: int, seed: int, cohort: Cohort | None = None) -> list[DriverParams]:
    """``n`` drivers drawn reproducibly from ``cohort`` (default: the calibration file).

    Driver k depends only on (seed, k), so a cohort of 12 is the first 12 of a cohort of 24.
    """
    if not isinstance(n, int) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    cohort = cohort if cohort is not None else load_cohort()
    drivers = []
    for k in range(n):
        rng = np.random.default_rng([int(seed), k])
        values = {
            name: dist.draw(rng.standard_normal()) for name, dist in cohort.distributions.items()
        }
        drivers.append(adapt_pulses(adapt_to_delay(DriverParams(**values))))
    return drivers


def driver_for_drive(
    driver: DriverParams, drives_done: int, seed: int, cohort: Cohort | None = None
) -> DriverParams:
    """The participant ``driver`` in its drive after ``drives_done`` drives of its session:
    drive-to-drive variation drawn with ``seed``, and practice (the training effect)."""
    cohort = cohort if cohort is not None else load_cohort()
    rng = np.random.default_rng([int(seed), 7919])
    values = {}
    for name in sorted(cohort.drive_variation):
        spread = cohort.drive_variation[name]
        z = rng.standard_normal()
        current = getattr(driver, name)
        if name == "preferred_offset":
            values[name] = current + spread * z
        else:
            values[name] = current * math.exp(spread * z)
    novice = 1.0 + cohort.practice["gain"] * math.exp(-drives_done / cohort.practice["drives"])
    for name in ("motor_noise", "remnant", "tolerance"):
        values[name] = values.get(name, getattr(driver, name)) * novice
    dist = cohort.distributions
    for name, value in values.items():
        if name in dist:
            values[name] = float(min(max(value, dist[name].low), dist[name].high * 1.5))
    return replace(driver, **values)


CROSSOVER_LIMIT = 0.6
"""Largest heading-loop gain × effective delay a driver accepts [-] (see adapt_to_delay)."""


def heading_gain(driver: DriverParams, speed: float = PAPER_SPEED) -> float:
    """Small-angle gain from heading error to commanded path curvature × speed [1/s].

    Linearising step 4 on a straight road: κ_cmd ≈ −k_s·ψ·(2(1 − w)/(u·T_far) + 2w/D_near),
    so the heading loop closes with gain u·κ_cmd/ψ = k_s·(2(1 − w)/T_far + 2w·u/D_near).
    """
    w = driver.near_weight
    far = max(speed * driver.far_time, driver.min_far_distance)
    return driver.steering_gain * speed * (2.0 * (1.0 - w) / far + 2.0 * w / driver.near_distance)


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
    far_time = 2.0 * (1.0 - near_weight) / (limit / (driver.steering_gain * delay) - near_part)
    return replace(driver, far_time=far_time, near_weight=near_weight)


PULSE_TEST_DRIVE = 30.0
"""Length of the noise-free straight-road drive that tests a driver's pulses [s]."""
PULSE_TEST_STEP = 0.002
"""Step of that drive [s]."""
VEHICLE_LAG = 0.087
"""Lag of the front-axle course behind a steady turn of the car at 130 km/h [s]: measured
from a step steer of ``controller.vehicle.single_track_rates`` (the course's delay behind
the steady-state ramp), a first-order stand-in for the car in the test (ours)."""
PULSE_TEST_COURSES = (0.01, 0.02, 0.04, 0.06)
"""Course errors [rad] the test drive starts from, centred: from small errors on straights
to those of a curve's entry, where weaving drivers start to weave (ours)."""
PULSE_SHRINK = 0.9
""":func:`adapt_pulses` shrinks an unstable pulse gain by this factor at a time [-]."""
PULSE_GAIN_MARGIN = 1.25
"""A driver's pulses must settle with this many times its pulse gain (a gain margin, ours:
the noise-free straight-road test sees neither the remnant, the motor noise nor curves)."""


def pulses_settle(driver: DriverParams, speed: float = PAPER_SPEED, lane_width: float = 3.0,
                  vehicle_width: float = 1.62) -> bool:  # fmt: skip
    """Whether this driver's lane keeping settles after a corrective pulse (ours).

    The driver's linearised loop on a straight road (:func:`_straight_road_settles`), with
    no noise, starts centred on its line (the lane centre) heading out at each course error
    of :data:`PULSE_TEST_COURSES`, and must each time be back on a parallel course (course
    error below a tenth of the start's) with no new pulse in the second half of
    :data:`PULSE_TEST_DRIVE`. A driver whose pulses overturn the course so far that the
    next pulse is larger never settles. The vehicle width defaults to the front track of
    ``controller.vehicle.VehicleParams``.
    """
    row = driver_row(driver, lane_width, vehicle_width)
    lag = effective_delay(driver) - driver.perception_delay
    return all(
        _straight_road_settles(
            row, speed, lag, VEHICLE_LAG, course, PULSE_TEST_STEP, PULSE_TEST_DRIVE
        )
        for course in PULSE_TEST_COURSES
    )


def adapt_pulses(driver: DriverParams, speed: float = PAPER_SPEED) -> DriverParams:
    """The driver with the largest pulse gain k_c ≤ its own whose lane keeping settles
    with :data:`PULSE_GAIN_MARGIN` × that gain (:func:`pulses_settle`): k_c × 0.9 until it
    does (ours; the stability rule of the corrective pulses, as :func:`adapt_to_delay` is
    the continuous loop's). A driver who notices that its corrections overshoot makes
    smaller ones."""
    gain = driver.correction_gain
    for _ in range(60):
        margin = replace(driver, correction_gain=gain * PULSE_GAIN_MARGIN)
        if gain == 0.0 or pulses_settle(margin, speed):
            return replace(driver, correction_gain=gain)
        gain *= PULSE_SHRINK
    return replace(driver, correction_gain=0.0)


def internal_model_gain(vehicle: VehicleParams, speed: float) -> float:
    """i_s·(L + K_us·u²): wheel angle per path curvature of the steady state [rad·m]."""
    return vehicle.steering_ratio * (vehicle.wheelbase + vehicle.understeer_gradient * speed**2)


# --- numba model functions -----------------------------------------------------------------


@njit(cache=True)
def aimed_lateral_offset(lateral_offset, line, band):
    """y_target: the lateral position the driver steers for, within ``band`` [m] of its
    ``line`` it keeps its position (satisficing), outside it aims at the band's edge [m]."""
    error = lateral_offset - line
    excess = abs(error) - band
    if excess <= 0.0:
        return lateral_offset
    return lateral_offset - math.copysign(excess, error)


@njit(cache=True)
def perceived_tlc(lateral_offset, course_error, speed, lane_width, vehicle_width):
    """TLC_p [s] as the driver judges it: margin of the wheel on the side it drifts to over
    its lateral speed (first order, Godthelp et al. 1984); inf when parallel."""
    lateral_speed = speed * math.sin(course_error)
    half = 0.5 * (lane_width - vehicle_width)
    if lateral_speed > 0.0:
        margin = half - lateral_offset
    elif lateral_speed < 0.0:
        margin = half + lateral_offset
    else:
        return math.inf
    return max(margin, 0.0) / abs(lateral_speed)


@njit(cache=True)
def satisficing_band(tlc, driver):
    """b [m]: the band's half-width at perceived TLC ``tlc`` (full at TLC → inf)."""
    if tlc == math.inf:
        return driver[_TOLERANCE]
    return driver[_TOLERANCE] * tlc / (tlc + driver[_SAT_TLC])


@njit(cache=True)
def _road_curvature(s, starts, curvatures):
    return segment_curvature(s, segment_of(s, starts), starts, curvatures)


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
def update_memory(memory, felt_torque, remnant_normal, driver, period):
    """Advance the driver's remnant and its yielded line by one visual frame of ``period``
    [s] (exact OU and first-order steps); ``memory`` is the trial's row of memory states."""
    decay = math.exp(-period / driver[_REMNANT_TIME])
    memory[REMNANT] = decay * memory[REMNANT] + (
        driver[_REMNANT] * math.sqrt(1.0 - decay * decay) * remnant_normal
    )
    memory[FELT_TORQUE] = felt_torque
    follow = 1.0 - math.exp(-period / driver[_COMPLIANCE_TIME])
    cue = felt_torque / (abs(felt_torque) + driver[_CUE_TORQUE])
    memory[AIM_SHIFT] += (driver[_COMPLIANCE] * cue - memory[AIM_SHIFT]) * follow


@njit(cache=True)
def corrective_pulse(memory, tlc, seen_course, speed, felt_torque, driver, period):
    """κ_p [1/m]: the path curvature the driver's corrective pulse commands now.

    With ``period`` > 0 (a new visual frame, ``period`` s after the last) the running pulse
    advances, and when none is running and the perceived TLC ``tlc`` [s] is below
    ``correction_tlc`` a new one starts: an open-loop raised-cosine pulse of duration T_c
    whose path curvature over the pulse turns the course by −k_c × the perceived course
    error ``seen_course`` [rad] at its start, κ_p = a·(1 − cos 2π·t/T_c),
    a = −k_c·χ_seen / (u·T_c). ``memory`` holds its a and the time it has left.
    """
    duration = driver[_CORRECTION_TIME]
    if period > 0.0:
        left = max(memory[PULSE_LEFT] - period, 0.0)
        if left <= 0.0 and tlc < driver[_CORRECTION_TLC] and driver[_CORRECTION_GAIN] > 0.0:
            # a felt torque that already turns the car back tells the driver the system
            # is correcting: it corrects only what that cue leaves (the cue of update_memory)
            agreeing = max(-math.copysign(1.0, seen_course) * felt_torque, 0.0)
            left_to_do = 1.0 - agreeing / (agreeing + driver[_CUE_TORQUE])
            memory[PULSE_CURVATURE] = (
                -driver[_CORRECTION_GAIN] * left_to_do * seen_course
                / (max(speed, 1.0) * duration)
            )  # fmt: skip
            left = duration + REFRACTORY_FACTOR * driver[_DELAY]
        memory[PULSE_LEFT] = left
    phase = _pulse_phase(memory, driver)
    if phase < 0.0:
        return 0.0
    return memory[PULSE_CURVATURE] * (1.0 - math.cos(2.0 * math.pi * phase))


@njit(cache=True)
def _pulse_phase(memory, driver):
    """t/T_c of the running pulse; −1 when none runs (also in the pause after one)."""
    duration = driver[_CORRECTION_TIME]
    elapsed = duration + REFRACTORY_FACTOR * driver[_DELAY] - memory[PULSE_LEFT]
    if memory[PULSE_LEFT] <= 0.0 or elapsed >= duration:
        return -1.0
    return elapsed / duration


@njit(cache=True)
def pulse_share(memory, driver):
    """(1 − cos 2π·t/T_c)/2 of the running pulse (0 when none runs): how much of the
    correction of the course the pulse has taken over from the continuous loop."""
    phase = _pulse_phase(memory, driver)
    if phase < 0.0:
        return 0.0
    return 0.5 * (1.0 - math.cos(2.0 * math.pi * phase))


@njit(cache=True)
def integral_trim(memory, error, driver, period):
    """k_I·∫e dt [m]: the stabilisation level's shift of the far point, after adding the
    lateral ``error`` to the target [m] over ``period`` s (none when ``period`` is 0),
    limited to :data:`INTEGRAL_LIMIT` (anti-windup)."""
    if period > 0.0:
        limit = INTEGRAL_LIMIT / max(driver[_INTEGRAL_GAIN], 1e-9)
        memory[INTEGRAL] = min(max(memory[INTEGRAL] + error * period, -limit), limit)
    return driver[_INTEGRAL_GAIN] * memory[INTEGRAL]


@njit(cache=True)
def intended_wheel_angle(s, lateral_offset, course_error, speed, driver, road, vehicle, memory,
                         period):  # fmt: skip
    """θ_intent [rad]: the wheel angle the driver aims for now (steps 1-5 of the module).

    ``course_error`` [rad] is the front-axle centre's direction of travel − the road
    tangent (``controller.vehicle.front_axle_velocity``). ``driver`` is a :func:`driver_row`,
    ``road`` the road's kernel arrays, ``vehicle`` :meth:`VehicleParams.as_tuple`,
    ``memory`` the trial's memory states (remnant and yielded line as
    :func:`update_memory` left them); ``period`` [s] is the time since the last frame: the
    integrator and the rate term advance by it (0: look without updating them).
    """
    starts, curvatures, x0, y0, h0 = road
    vx, vy, road_heading = centre_pose(s, lateral_offset, starts, curvatures, x0, y0, h0)
    seen_course = course_error + memory[REMNANT]
    far = max(speed * driver[_FAR_TIME], driver[_MIN_FAR])
    near = driver[_NEAR_DISTANCE]
    line = (
        driver[_PREFERRED]
        + driver[_CUT] * _road_curvature(s + far, starts, curvatures) * REFERENCE_RADIUS
        + memory[AIM_SHIFT]
    )
    tlc = perceived_tlc(lateral_offset, seen_course, speed, driver[_LANE_WIDTH],
                        driver[_VEHICLE_WIDTH])  # fmt: skip
    pulse = corrective_pulse(memory, tlc, seen_course, speed, memory[FELT_TORQUE], driver,
                             period)  # fmt: skip
    # while a pulse corrects the course (open loop), the continuous loop hands it over: it
    # sees the course error by 1 − the pulse's own shape (0 at its middle)
    course = road_heading + seen_course * (1.0 - pulse_share(memory, driver))
    band = satisficing_band(tlc, driver)
    target = aimed_lateral_offset(lateral_offset, line, band)
    w = driver[_NEAR_WEIGHT]
    # the near point at the car's own lateral position: its angle is the course error
    # relative to the road, the rate of lateral position (the stabilising rate term)
    near_curvature = _pursuit_curvature(s + near, lateral_offset, vx, vy, course, *road)
    curvature = (1.0 - w) * _pursuit_curvature(s + far, target, vx, vy, course, *road) + (
        w * near_curvature
    )
    trim = integral_trim(memory, target - lateral_offset, driver, period)
    curvature += 2.0 * math.sin(trim / far) / far + pulse
    gain = driver[_STEERING_GAIN]
    if gain != 1.0:
        # the feedback part is what the road's bend does not explain: the command less the
        # pursuit of both points at the car's own offset seen along the road's tangent
        bend = (1.0 - w) * _pursuit_curvature(
            s + far, lateral_offset, vx, vy, road_heading, *road
        ) + w * _pursuit_curvature(s + near, lateral_offset, vx, vy, road_heading, *road)
        curvature = bend + gain * (curvature - bend)
    mass, _inertia, a, b, cf, cr, ratio, _v_kin, _v_dyn, _tau_kin = vehicle
    wheelbase = a + b
    understeer = (mass / wheelbase) * (b / cf - a / cr)
    return driver[_MODEL_GAIN] * ratio * (wheelbase + understeer * speed * speed) * curvature


@njit(cache=True)
def _straight_road_settles(driver, speed, lag, vehicle_lag, course0, dt, duration):
    """The noise-free linearised lane-keeping loop of :func:`pulses_settle`.

    Small angles on a straight road: lateral position y and course error χ with
    ẏ = u·χ, χ̇ = u·κ; the path curvature κ follows the delayed commanded curvature
    through the first-order lag of the arms and wheel ``lag`` [s] (that of
    :func:`effective_delay`) and the car's ``vehicle_lag`` [s], scaled by the internal
    model's accuracy g; it starts centred with course error ``course0``. The command is
    step 4 linearised: far-point pursuit 2·((y_target − y)/ℓ_far − χ_c)/ℓ_far, near-point
    pursuit −2·χ_c/D_near, the integral trim, and the pulse of :func:`corrective_pulse`
    with its hand-over χ_c = χ·(1 − share), at the visual frames of 10 ms.
    """
    u = speed
    y = 0.0
    course = course0
    curvature = 0.0
    path = 0.0
    memory = np.zeros(N_MEMORY)
    steps = int(duration / dt + 0.5)
    delay = max(int(driver[_DELAY] / dt + 0.5), 1)
    buffer = np.zeros(delay)
    frame = max(int(VISUAL_PERIOD / dt + 0.5), 1)
    far = max(u * driver[_FAR_TIME], driver[_MIN_FAR])
    w = driver[_NEAR_WEIGHT]
    command = 0.0
    for k in range(steps):
        if k % frame == 0:
            period = frame * dt if k > 0 else 0.0
            tlc = perceived_tlc(y, course, u, driver[_LANE_WIDTH], driver[_VEHICLE_WIDTH])
            before = memory[PULSE_LEFT]
            pulse = corrective_pulse(memory, tlc, course, u, 0.0, driver, period)
            if k >= steps // 2 and memory[PULSE_LEFT] > before:
                return False  # a new pulse in the second half: it does not settle
            seen = course * (1.0 - pulse_share(memory, driver))
            target = aimed_lateral_offset(y, 0.0, satisficing_band(tlc, driver))
            trim = integral_trim(memory, target - y, driver, period)
            command = (
                (1.0 - w) * 2.0 * ((target - y) / far - seen) / far
                - w * 2.0 * seen / driver[_NEAR_DISTANCE]
                + 2.0 * trim / (far * far)
                + pulse
            )  # fmt: skip
        delayed = buffer[k % delay]
        buffer[k % delay] = driver[_MODEL_GAIN] * driver[_STEERING_GAIN] * command
        if lag > 0.0:
            curvature += (delayed - curvature) * min(dt / lag, 1.0)
        else:
            curvature = delayed
        path += (curvature - path) * min(dt / vehicle_lag, 1.0)
        y += u * math.sin(course) * dt
        course += u * path * dt
        if abs(y) > 10.0 or abs(course) > 0.5:
            return False
    return abs(course) < 0.1 * course0


@njit(cache=True, inline="always")
def limb_torque(intent, angle, angular_rate, hold_torque, noise, effort, driver):
    """T_driver [N·m] = K·(θ_intent − θ) − B_limb·θ̇ + T_hold + n·(1 + k_sdn·|T_effort|)
    (step 6), K = K_limb·(1 + c_cc·|T_effort|): arms stiffen, and their noise grows, with
    the driver's own torque ``effort`` [N·m] (its torque of the previous step)."""
    load = min(abs(effort), EFFORT_LIMIT)
    stiffness = driver[_LIMB_K] * (1.0 + driver[_CO_CONTRACTION] * load)
    return (
        stiffness * (intent - angle)
        - driver[_LIMB_B] * angular_rate
        + hold_torque
        + noise * (1.0 + driver[_SIGNAL_NOISE] * load)
    )


@njit(cache=True)
def noise_coefficients(driver, dt):
    """(decay, scale) of one exact step of ``dt`` of the Ornstein-Uhlenbeck motor noise:
    constants of a driver, so a kernel takes them once per trial (:func:`noise_advance`)."""
    decay = math.exp(-dt / driver[_NOISE_TIME])
    return decay, driver[_NOISE] * math.sqrt(1.0 - decay * decay)


@njit(cache=True)
def noise_advance(noise, standard_normal, decay, scale):
    """One exact step of the motor noise [N·m] with its :func:`noise_coefficients`."""
    return decay * noise + scale * standard_normal


def delay_steps(driver: DriverParams, dt: float) -> int:
    """The perception-action delay in whole simulation steps."""
    return round(driver.perception_delay / dt)
