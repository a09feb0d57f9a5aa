"""Check a protocol's YAML text and say where it is wrong, line by line, or what it designs.

`check_protocol_text(text)` returns a `ProtocolCheck`: the validated `Protocol` and its
design summary when the text is a valid protocol, else every problem with the line it comes
from (YAML syntax errors carry their own line; a field that fails validation is found by
walking the YAML node tree along the error's location, and a missing field points at the
mapping that lacks it). The console shows these before a study is created from the text.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import yaml
from pydantic import ValidationError

from protocols.models import Protocol


@dataclass(frozen=True)
class Problem:
    """One reason the text is not a valid protocol."""

    line: int | None
    """1-based line of the text the problem comes from (None when unknown)."""
    field: str
    """Dotted path of the field, e.g. ``conditions.1.guidance`` ("" for the whole text)."""
    message: str


@dataclass(frozen=True)
class ProtocolCheck:
    protocol: Protocol | None
    problems: list[Problem] = field(default_factory=list)

    @property
    def valid(self) -> bool:
        return self.protocol is not None and not self.problems


def _line_of(node: yaml.Node | None, location: tuple) -> int | None:
    """The line of the node at ``location`` (or of the deepest existing parent)."""
    if node is None:
        return None
    for part in location:
        child = None
        if isinstance(node, yaml.MappingNode):
            child = next((v for k, v in node.value if getattr(k, "value", None) == part), None)
        elif isinstance(node, yaml.SequenceNode) and isinstance(part, int):
            child = node.value[part] if 0 <= part < len(node.value) else None
        if child is None:
            break
        node = child
    return node.start_mark.line + 1


def check_protocol_text(text: str) -> ProtocolCheck:
    """Validate ``text``; every problem comes with its line."""
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
        raw = yaml.safe_load(text)
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        line = mark.line + 1 if mark is not None else None
        problem = getattr(error, "problem", None) or str(error)
        return ProtocolCheck(None, [Problem(line, "", f"not valid YAML: {problem}")])
    if not isinstance(raw, dict):
        return ProtocolCheck(None, [Problem(1, "", "a protocol is a mapping at the top level")])
    try:
        protocol = Protocol.model_validate(raw)
    except ValidationError as error:
        problems = []
        for item in error.errors():
            location = tuple(item.get("loc", ()))
            # pydantic adds the validator's name to a location in a union or a model check
            location = tuple(p for p in location if not (isinstance(p, str) and "[" in p))
            message = str(item.get("msg", "invalid")).removeprefix("Value error, ")
            problems.append(
                Problem(_line_of(root, location), ".".join(str(p) for p in location), message)
            )
        return ProtocolCheck(None, problems)
    except ValueError as error:
        return ProtocolCheck(None, [Problem(None, "", str(error))])
    return ProtocolCheck(protocol)


def protocol_design(protocol: Protocol) -> dict[str, Any]:
    """What a study on ``protocol`` will do, for the console's "new study" form."""
    first = protocol.schedule(0)
    return {
        "name": protocol.name,
        "title": protocol.title,
        "reference": protocol.reference,
        "conditions": [
            {"name": c.name, "law": c.law, "label": c.label} for c in protocol.conditions
        ],
        "lane_widths": dict(protocol.lane_widths),
        "sequences": len(protocol.sequences),
        "trials_per_session": protocol.trials_per_session,
        "first_sequence": [
            {
                "drive": t.index + 1,
                "block": t.block + 1,
                "condition": t.condition,
                "kind": t.kind,
                "lane_width": t.lane_width,
                "questionnaires": list(t.questionnaires),
            }
            for t in first
        ],
        "breaks": {
            "after_each_block": protocol.breaks.after_each_block,
            "duration_s": protocol.breaks.duration,
        },
        "stop_rules": [
            f"{r.questionnaire} {r.item} ≥ {r.at_or_above:g}" for r in protocol.stop_rules
        ],
        "trial": {
            "road": protocol.trial.road,
            "duration_s": protocol.trial.duration,
            "speed_kmh": round(protocol.trial.speed * 3.6, 1),
        },
        "target_participants": protocol.target_participants,
    }
