"""Declarative study protocols, validated into typed models at load.

``load_protocol("oudshoorn2018")`` reads ``protocols/oudshoorn2018.yaml`` (the paper's);
any other argument that names an existing file (or ends in .yaml/.yml) is read as a path.

Protocol text is untrusted (a study can be created from an uploaded file): it may have at
most :data:`MAX_PROTOCOL_BYTES`, is parsed by :class:`NoAliasLoader` (a safe loader that
refuses YAML anchors and aliases, so a few KB cannot expand into gigabytes), and the
models bound every list and string.
"""

from __future__ import annotations

from pathlib import Path

import yaml
from pydantic import ValidationError

from protocols.models import PlannedTrial, Protocol, SequenceSpec

__all__ = [
    "MAX_PROTOCOL_BYTES",
    "PROTOCOL_DIR",
    "NoAliasLoader",
    "PlannedTrial",
    "Protocol",
    "ProtocolError",
    "SequenceSpec",
    "available_protocols",
    "load_protocol",
    "protocol_from_text",
]

PROTOCOL_DIR = Path(__file__).resolve().parent
"""Where the shipped protocol files live."""
MAX_PROTOCOL_BYTES = 262_144
"""Longest protocol text accepted [bytes] (the paper's is under 3 KB)."""


class NoAliasLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` without anchors and aliases (no "billion laughs" expansion)."""

    def compose_node(self, parent, index):
        if self.check_event(yaml.events.AliasEvent):
            event = self.peek_event()
            raise yaml.composer.ComposerError(
                None, None, "YAML aliases (*name) are not allowed in a protocol", event.start_mark
            )
        event = self.peek_event()
        if getattr(event, "anchor", None) is not None:
            raise yaml.composer.ComposerError(
                None, None, "YAML anchors (&name) are not allowed in a protocol", event.start_mark
            )
        return super().compose_node(parent, index)


def available_protocols() -> list[str]:
    """Names of the protocols shipped in :data:`PROTOCOL_DIR`."""
    return sorted(p.stem for p in PROTOCOL_DIR.glob("*.yaml"))


def load_protocol(name_or_path: str | Path) -> Protocol:
    """Load and validate a protocol by shipped name or by path to a YAML file."""
    text = str(name_or_path)
    path = Path(text)
    if not (path.suffix in {".yaml", ".yml"} or path.is_file()):
        if not text.replace("_", "").replace("-", "").isalnum():
            raise ValueError(f"protocol name {text!r} is neither a shipped name nor a file")
        path = PROTOCOL_DIR / f"{text}.yaml"
    if not path.is_file():
        raise ValueError(
            f"no protocol {text!r}: {path} does not exist (shipped: {available_protocols()})"
        )
    return protocol_from_text(path.read_text(encoding="utf-8"), source=str(path))


class ProtocolError(ValueError):
    """A protocol text breaks a rule; the message names where and which (never the input)."""


def protocol_from_text(text: str, source: str = "protocol text") -> Protocol:
    """Validate a protocol given as YAML text (``ProtocolError`` naming the broken rule)."""
    size = len(text.encode("utf-8", errors="replace"))
    if size > MAX_PROTOCOL_BYTES:
        raise ProtocolError(f"{source} has {size} bytes; a protocol may have {MAX_PROTOCOL_BYTES}")
    try:
        raw = yaml.load(text, Loader=NoAliasLoader)
    except yaml.MarkedYAMLError as exc:
        where = f" (line {exc.problem_mark.line + 1})" if exc.problem_mark else ""
        raise ProtocolError(f"{source} is not valid YAML{where}: {exc.problem}") from exc
    except yaml.YAMLError as exc:
        raise ProtocolError(f"{source} is not valid YAML") from exc
    if not isinstance(raw, dict):
        raise ProtocolError(f"{source} must hold a mapping at the top level")
    try:
        return Protocol.model_validate(raw)
    except ValidationError as exc:
        problems = "\n".join(
            f"  {'.'.join(str(part) for part in error['loc']) or '(top)'}: {error['msg']}"
            for error in exc.errors(include_input=False, include_url=False)
        )
        raise ProtocolError(f"{source} is invalid:\n{problems}") from exc
