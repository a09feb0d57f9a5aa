"""The words of steerlab's code, each declared once and imported everywhere else.

A *law* is the code's name of a guidance law (what the controller computes); a *condition*
is a protocol's label for one arm of a study (``MAN``, ``REF``, ``TLC``, ``TLC2`` …), which
names a law and, optionally, other parameters for it. Laws are lower case, condition labels
upper case (``protocols.models.ConditionSpec``), so the two never read as the same word.
"""

from __future__ import annotations

import re
from typing import Literal, get_args

Law = Literal["man", "ref", "tlc"]
LAWS: tuple[str, ...] = get_args(Law)
"""Guidance laws: ``man`` (no guidance torque), ``ref`` (reference-based, paper Eq. 20),
``tlc`` (TLC-based, paper Eqs. 21-24)."""
GUIDED_LAWS: tuple[str, ...] = tuple(law for law in LAWS if law != "man")
"""The laws that apply a guidance torque."""

TrialKind = Literal["training", "test"]
TRIAL_KINDS: tuple[str, ...] = get_args(TrialKind)
"""Kinds of trial in a block."""

Section = Literal["straight", "curve", "winding"]
SECTIONS: tuple[str, ...] = get_args(Section)
"""Kinds of road section (``data/roads/*.yaml``; the ``section`` telemetry column)."""
CURVED = "curved"
"""The analysis' name for curve and winding sections together."""

QuestionnaireName = Literal["nasa_tlx", "nausea", "van_der_laan"]
QUESTIONNAIRE_NAMES: tuple[str, ...] = get_args(QuestionnaireName)
"""Questionnaires the server knows (definitions and scoring in ``backend.questionnaires``)."""


ROAD_NAME = re.compile(r"[a-z0-9_-]{1,64}")
"""A road is named (a file stem of the roads directory, `controller.road.load_road`), never
given as a path."""


def is_road_name(name: object) -> bool:
    """Whether ``name`` is a road name: ``^[a-z0-9_-]+$``, at most 64 characters."""
    return isinstance(name, str) and ROAD_NAME.fullmatch(name) is not None


def check_law(value: object) -> str:
    """``value`` as a law of :data:`LAWS` (any case accepted); ValueError otherwise."""
    if isinstance(value, str) and value.lower() in LAWS:
        return value.lower()
    raise ValueError(f"law must be one of {LAWS}, got {value!r}")


def check_kind(value: object) -> str:
    """``value`` as a trial kind of :data:`TRIAL_KINDS`; ValueError otherwise."""
    if isinstance(value, str) and value in TRIAL_KINDS:
        return value
    raise ValueError(f"kind must be one of {TRIAL_KINDS}, got {value!r}")
