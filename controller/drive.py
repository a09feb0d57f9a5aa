"""The drive spec: one trial's drive, resolved once from the protocol and passed whole.

A :class:`DriveSpec` says everything the rig and the simulation need to drive one trial:
the guidance law and its parameters, the lane width, the road, the speed, the trial kind,
the driver-noise seed and the run token. The protocol makes it (``Protocol.drive``); it
travels unchanged in the trial command (``controller.messages.TrialCommand``) to the
controller (which computes that law with those parameters on that width) and the sim node
(which drives that road at that speed and checks which law answered), into the telemetry
file's metadata and the database, and into ``steerlab simulate`` and the analysis.

It carries the *law*, never the protocol's condition label (``controller.vocabulary``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from controller.guidance import (
    PAPER_SPEED,
    REFERENCE_PARAMS,
    TLC_PARAMS,
    ReferenceGuidanceParams,
    TlcGuidanceParams,
)
from controller.vocabulary import check_kind, check_law, is_road_name

__all__ = ["DriveSpec", "law_parameter_names", "law_params"]

_DEFAULT_PARAMS = {"ref": REFERENCE_PARAMS, "tlc": TLC_PARAMS}


def law_parameter_names(law: str) -> tuple[str, ...]:
    """The parameters a law takes (field names of its params dataclass; none for man)."""
    defaults = _DEFAULT_PARAMS.get(check_law(law))
    return tuple(f.name for f in dataclasses.fields(defaults)) if defaults else ()


def law_params(
    law: str, parameters: Mapping[str, float]
) -> ReferenceGuidanceParams | TlcGuidanceParams | None:
    """The law's params dataclass with ``parameters`` over its defaults (None for man).

    Raises ValueError on a parameter the law does not have or a non-finite value.
    """
    law = check_law(law)
    names = law_parameter_names(law)
    unknown = sorted(set(parameters) - set(names))
    if unknown:
        raise ValueError(
            f"law {law!r} has no parameter {', '.join(map(repr, unknown))} "
            f"(it has: {', '.join(names) or 'none'})"
        )
    for name, value in parameters.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"parameter {name!r} must be a number, got {value!r}")
        if not math.isfinite(value):
            raise ValueError(f"parameter {name!r} must be finite, got {value!r}")
    defaults = _DEFAULT_PARAMS.get(law)
    if defaults is None:
        return None
    return dataclasses.replace(defaults, **{k: float(v) for k, v in parameters.items()})


@dataclass(frozen=True)
class DriveSpec:
    """One trial's drive (SI units)."""

    law: str
    """Guidance law: "man", "ref" or "tlc" (``controller.vocabulary.LAWS``)."""
    lane_width: float
    """Lane width [m]."""
    kind: str
    """"training" or "test"."""
    road: str = "oudshoorn2018"
    """Road name (``data/roads/<road>.yaml``; ``controller.vocabulary.is_road_name``, never
    a path)."""
    speed: float = PAPER_SPEED
    """Cruise speed [m/s]."""
    seed: int = 0
    """Seed of the simulated driver's noise [-]."""
    parameters: Mapping[str, float] = field(default_factory=dict)
    """Overrides of the law's parameters (field names of its params dataclass)."""
    run_token: str = ""
    """The run this drive belongs to ("" in silico)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "law", check_law(self.law))
        object.__setattr__(self, "kind", check_kind(self.kind))
        for name in ("lane_width", "speed"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"{name} must be a number, got {value!r}")
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
            object.__setattr__(self, name, float(value))
        if not is_road_name(self.road):  # never echoed: it may be a probe for a file
            raise ValueError("road must be a road name (a-z, 0-9, '_', '-'), not a path")
        seed = self.seed
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**63:
            raise ValueError(f"seed must be an integer in [0, 2**63), got {seed!r}")
        if not isinstance(self.parameters, Mapping):
            raise ValueError(f"parameters must be a mapping, got {self.parameters!r}")
        law_params(self.law, self.parameters)  # validates names and values
        object.__setattr__(
            self, "parameters", {k: float(v) for k, v in sorted(self.parameters.items())}
        )
        if not isinstance(self.run_token, str):
            raise ValueError(f"run_token must be a string, got {self.run_token!r}")

    def __hash__(self) -> int:
        return hash(
            (
                self.law,
                self.lane_width,
                self.kind,
                self.road,
                self.speed,
                self.seed,
                tuple(self.parameters.items()),
                self.run_token,
            )
        )

    @property
    def guided(self) -> bool:
        """Whether the law applies a guidance torque (so the controller must answer)."""
        return self.law != "man"

    @property
    def law_key(self) -> tuple[str, tuple[tuple[str, float], ...]]:
        """(law, parameters): drives with the same key get the same torque from a state."""
        return self.law, tuple(self.parameters.items())

    @property
    def reference_params(self) -> ReferenceGuidanceParams:
        """Parameters of reference-based guidance (its defaults unless the law is ref)."""
        return law_params("ref", self.parameters) if self.law == "ref" else REFERENCE_PARAMS

    @property
    def tlc_params(self) -> TlcGuidanceParams:
        """Parameters of TLC-based guidance (its defaults unless the law is tlc)."""
        return law_params("tlc", self.parameters) if self.law == "tlc" else TLC_PARAMS

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields (the wire, telemetry metadata and the database store this)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)} | {
            "parameters": dict(self.parameters)
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> DriveSpec:
        """The inverse of :meth:`to_dict`; ValueError on missing or unknown fields."""
        if not isinstance(data, Mapping):
            raise ValueError(f"a drive spec must be a mapping, got {type(data).__name__}")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"drive spec has unknown fields {unknown}")
        missing = [n for n in ("law", "lane_width", "kind") if n not in data]
        if missing:
            raise ValueError(f"drive spec lacks {', '.join(missing)}")
        return cls(**dict(data))
