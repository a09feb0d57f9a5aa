"""Typed models of a declarative study protocol, validated when a protocol file is loaded.

A protocol says which conditions exist (each a label for a guidance law of
``controller.vocabulary.LAWS`` and, optionally, other parameters for it), what one
block of trials looks like (trial kinds and lane widths), how condition and width orders
are counterbalanced, which questionnaires follow which trials, the breaks, and the stop
rules. From that it derives the fixed list of :attr:`Protocol.sequences` and, for one
sequence, the running order of trials (:meth:`Protocol.schedule`).

Sequence order (documented, fixed): sequence index = condition-order index × number of
width orders + width-order index. Condition orders come from
:func:`protocols.counterbalance.condition_orders` (``full`` = itertools.permutations of the
conditions in the order the protocol lists them); width orders in the order the protocol
lists them. For the paper (MAN, REF, TLC; widths 3 m→5 m then 5 m→3 m): sequence 0 is
MAN-REF-TLC with 3 m first, 1 is MAN-REF-TLC with 5 m first, 2 is MAN-TLC-REF with 3 m first, …,
11 is TLC-REF-MAN with 5 m first.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated, Literal

from pydantic import (
    AliasChoices,
    BaseModel,
    ConfigDict,
    Field,
    field_validator,
    model_validator,
)

from controller.drive import DriveSpec, law_params
from controller.vocabulary import QUESTIONNAIRE_NAMES, Law, QuestionnaireName, TrialKind
from protocols.counterbalance import condition_orders

__all__ = [
    "QUESTIONNAIRE_NAMES",
    "BlockSpec",
    "BreakSpec",
    "ConditionSpec",
    "CounterbalanceSpec",
    "PlannedTrial",
    "Protocol",
    "QuestionnaireRule",
    "SequenceSpec",
    "StopRule",
    "TrialSettings",
    "TrialSlot",
]


MAX_LIST = 64
"""Longest list (trials of a block, width orders, rules) a protocol may hold (bounded
input: a protocol can be uploaded)."""
MAX_CONDITIONS = 8
MAX_SEQUENCES = 5040
"""Most counterbalanced sequences (condition orders × width orders) a protocol may make."""
Name = Annotated[str, Field(max_length=32)]


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class ConditionSpec(_Frozen):
    """One experimental condition and the controller setting that realises it."""

    name: str = Field(pattern=r"^[A-Z][A-Z0-9_]{0,15}$")
    """The condition's label, used everywhere (e.g. "MAN", "REF", "TLC", "TLC2"); never
    shown to participants."""
    law: Law = Field(validation_alias=AliasChoices("law", "guidance"))
    """Guidance law the rig runs: man (no guidance torque), ref, tlc (``guidance:`` is
    read too, the key of the first protocol files)."""
    label: str = Field(default="", max_length=200)
    """Human-readable description for the experimenter."""
    parameters: dict[str, float] = Field(default_factory=dict, max_length=32)
    """Overrides of the law's parameters (field names of the controller's params dataclass,
    e.g. ``gain`` = K_cbg of tlc); checked at load."""

    @model_validator(mode="after")
    def _known_parameters(self) -> ConditionSpec:
        law_params(self.law, self.parameters)
        return self

    @property
    def has_guidance(self) -> bool:
        return self.law != "man"


class TrialSlot(_Frozen):
    """One trial position inside a block: its kind and which lane width it drives.

    Exactly one of ``lane_width`` (a named width of :attr:`Protocol.lane_widths`, fixed for
    every sequence) or ``width_order_position`` (the n-th width of the sequence's width order)
    is given.
    """

    kind: TrialKind
    lane_width: str | None = Field(default=None, max_length=32)
    width_order_position: int | None = Field(default=None, ge=0, le=64)

    @model_validator(mode="after")
    def _one_width_source(self) -> TrialSlot:
        if (self.lane_width is None) == (self.width_order_position is None):
            raise ValueError("a trial slot needs exactly one of lane_width or width_order_position")
        return self


class BlockSpec(_Frozen):
    """A block: the trials one condition is driven in, in running order."""

    trials: list[TrialSlot] = Field(min_length=1, max_length=MAX_LIST)


class CounterbalanceSpec(_Frozen):
    """How orders vary across participants."""

    condition_order: Literal["full", "williams", "latin", "fixed"] = "full"
    width_orders: list[Annotated[list[Name], Field(max_length=MAX_LIST)]] = Field(
        min_length=1, max_length=MAX_LIST
    )
    """Each entry is an order of named lane widths; the same order is used in every block."""


class QuestionnaireRule(_Frozen):
    """A questionnaire and the trials it follows (rules apply in the order listed)."""

    name: QuestionnaireName
    after: Literal["every_trial", "guidance_trial"] = "every_trial"
    """every_trial, or guidance_trial = only after trials whose condition has guidance."""
    kinds: list[TrialKind] = Field(default_factory=lambda: ["training", "test"], max_length=2)
    """Trial kinds the rule applies to."""


class BreakSpec(_Frozen):
    """Rest between blocks."""

    after_each_block: bool = True
    """A break after every block except the last."""
    duration: float = Field(default=300.0, ge=0.0)
    """Break length [s]."""


class StopRule(_Frozen):
    """Stop the session's remaining trials when an answer reaches a level."""

    questionnaire: QuestionnaireName
    item: str = Field(max_length=64)
    at_or_above: float


class TrialSettings(_Frozen):
    """What the rig is told for every trial."""

    road: str = Field(default="oudshoorn2018", max_length=100)
    """Road definition name (data/roads/<road>.yaml): ``^[a-z0-9_-]+$``, never a path."""
    duration: float | None = Field(default=None, gt=0.0)
    """Trial length [s]; None = drive the whole road."""
    speed: float = Field(default=130.0 / 3.6, gt=0.0)
    """Target speed [m/s]."""

    @field_validator("road")
    @classmethod
    def _road_is_a_name(cls, road: str) -> str:
        from controller.vocabulary import is_road_name

        if not is_road_name(road):
            raise ValueError("a road is named by a-z, 0-9, '_' and '-' (not a path)")
        return road


class SequenceSpec(_Frozen):
    """One counterbalanced sequence: a condition order and a width order."""

    index: int
    condition_order: tuple[str, ...]
    width_order: tuple[float, ...]
    """Lane widths [m] in order."""

    @property
    def label(self) -> str:
        widths = "→".join(f"{w:g} m" for w in self.width_order)
        return f"{'-'.join(self.condition_order)} / {widths}"


@dataclass(frozen=True)
class PlannedTrial:
    """One trial of a participant's schedule, in running order."""

    index: int
    """0-based position in the whole session."""
    block: int
    """0-based block number."""
    condition: str
    """Condition code (MAN/REF/TLC for the paper)."""
    kind: str
    """"training" or "test"."""
    lane_width: float
    """Lane width [m]."""
    questionnaires: tuple[str, ...]
    """Names of the questionnaires that follow this trial, in order."""
    position_in_block: int = 0
    """0-based position inside its block."""


class Protocol(_Frozen):
    """A validated study protocol."""

    name: str = Field(pattern=r"^[a-z0-9_\-]+$", max_length=100)
    title: str = Field(default="", max_length=300)
    reference: str = Field(default="", max_length=2000)
    conditions: list[ConditionSpec] = Field(min_length=1, max_length=MAX_CONDITIONS)
    lane_widths: dict[Name, float] = Field(max_length=MAX_LIST)
    """Named lane widths [m], e.g. normal: 3.0, wide: 5.0."""
    block: BlockSpec
    counterbalancing: CounterbalanceSpec
    questionnaires: list[QuestionnaireRule] = Field(default_factory=list, max_length=MAX_LIST)
    tlx_weighted: bool = False
    """NASA-TLX with the 15 pairwise comparisons (weighted TLX) instead of raw TLX only."""
    breaks: BreakSpec = Field(default_factory=BreakSpec)
    stop_rules: list[StopRule] = Field(default_factory=list, max_length=MAX_LIST)
    trial: TrialSettings = Field(default_factory=TrialSettings)
    target_participants: int | None = Field(default=None, ge=1)

    @field_validator("lane_widths")
    @classmethod
    def _positive_widths(cls, widths: dict[str, float]) -> dict[str, float]:
        if not widths:
            raise ValueError("lane_widths is empty")
        for name, width in widths.items():
            if not width > 0.0:
                raise ValueError(f"lane width {name!r} must be > 0 m, got {width}")
        return widths

    @model_validator(mode="after")
    def _consistent(self) -> Protocol:
        names = [c.name for c in self.conditions]
        if len(set(names)) != len(names):
            raise ValueError(f"condition names must be unique, got {names}")
        for order in self.counterbalancing.width_orders:
            for width in order:
                if width not in self.lane_widths:
                    raise ValueError(f"width order names unknown lane width {width!r}")
        n_orders = {"full": math.factorial(len(names)), "williams": 2 * len(names)}.get(
            self.counterbalancing.condition_order, len(names)
        )
        if n_orders * len(self.counterbalancing.width_orders) > MAX_SEQUENCES:
            raise ValueError(
                f"the counterbalancing makes more than {MAX_SEQUENCES} sequences; "
                "use williams or latin orders for many conditions"
            )
        lengths = {len(order) for order in self.counterbalancing.width_orders}
        if len(lengths) != 1:
            raise ValueError("all width orders must have the same length")
        (order_length,) = lengths
        for slot in self.block.trials:
            if slot.lane_width is not None and slot.lane_width not in self.lane_widths:
                raise ValueError(f"trial slot names unknown lane width {slot.lane_width!r}")
            if slot.width_order_position is not None and slot.width_order_position >= order_length:
                raise ValueError(
                    f"width_order_position {slot.width_order_position} beyond the width "
                    f"orders' length {order_length}"
                )
        for rule in self.stop_rules:
            if rule.questionnaire not in {q.name for q in self.questionnaires}:
                raise ValueError(f"stop rule on {rule.questionnaire!r}, which is never asked")
        return self

    def drive(
        self, condition: str, kind: str, lane_width: float, *, seed: int, run_token: str = ""
    ) -> DriveSpec:
        """The drive of one trial of ``condition`` (its law and parameters) on this road at
        this speed: the one value the rig, the simulation and the analysis all get."""
        spec = self.condition(condition)
        return DriveSpec(
            law=spec.law,
            parameters=spec.parameters,
            lane_width=float(lane_width),
            kind=kind,
            road=self.trial.road,
            speed=self.trial.speed,
            seed=seed,
            run_token=run_token,
        )

    @property
    def laws(self) -> dict[str, str]:
        """Condition label → law, in the protocol's order."""
        return {c.name: c.law for c in self.conditions}

    def condition(self, name: str) -> ConditionSpec:
        """The condition called ``name``."""
        for condition in self.conditions:
            if condition.name == name:
                return condition
        raise ValueError(f"protocol {self.name!r} has no condition {name!r}")

    @property
    def sequences(self) -> list[SequenceSpec]:
        """All counterbalanced sequences in the fixed order documented in the module."""
        orders = condition_orders(
            [c.name for c in self.conditions], self.counterbalancing.condition_order
        )
        sequences = []
        for order in orders:
            for widths in self.counterbalancing.width_orders:
                sequences.append(
                    SequenceSpec(
                        index=len(sequences),
                        condition_order=order,
                        width_order=tuple(self.lane_widths[w] for w in widths),
                    )
                )
        return sequences

    @property
    def trials_per_session(self) -> int:
        return len(self.conditions) * len(self.block.trials)

    def questionnaires_after(self, condition: str, kind: str) -> tuple[str, ...]:
        """Questionnaires that follow a trial of this condition and kind, in order."""
        spec = self.condition(condition)
        return tuple(
            rule.name
            for rule in self.questionnaires
            if kind in rule.kinds and (rule.after == "every_trial" or spec.has_guidance)
        )

    def schedule(self, sequence_index: int) -> list[PlannedTrial]:
        """The running order of trials for a sequence (one block per condition)."""
        sequences = self.sequences
        if not isinstance(sequence_index, int) or not 0 <= sequence_index < len(sequences):
            raise ValueError(
                f"sequence_index must be in 0..{len(sequences) - 1}, got {sequence_index!r}"
            )
        sequence = sequences[sequence_index]
        trials: list[PlannedTrial] = []
        for block, condition in enumerate(sequence.condition_order):
            for position, slot in enumerate(self.block.trials):
                if slot.lane_width is not None:
                    width = self.lane_widths[slot.lane_width]
                else:
                    width = sequence.width_order[slot.width_order_position]
                trials.append(
                    PlannedTrial(
                        index=len(trials),
                        block=block,
                        condition=condition,
                        kind=slot.kind,
                        lane_width=width,
                        questionnaires=self.questionnaires_after(condition, slot.kind),
                        position_in_block=position,
                    )
                )
        return trials
