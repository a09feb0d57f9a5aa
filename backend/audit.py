"""The audit log: one append-only row per action of an account, a tablet, the CLI or the system.

Entries name the actor, the action and its target; details hold identifiers and outcomes,
never passwords, tokens or pairing codes. Control characters in actors and targets are
escaped (``\\u000a``), so a crafted username cannot forge a line of a printed log.

The log is hash-chained: every row holds the hash of the row before it
(``previous_hash``) and its own (``entry_hash``, SHA-256 over the previous hash and the
row's content); the one-row ``audit_chain`` table holds the length and the newest hash.
:func:`verify_chain` (``steerlab audit verify``) finds an edited, inserted or deleted row.
Writing the chain head first serialises writers, so concurrent transactions cannot fork it.

Refused requests (403, 429) are not written one by one: :class:`RefusalCounter` counts them
per (status, client address, path) and :meth:`RefusalCounter.flush` writes one
``http.refused`` row per key and minute with the count.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import threading
import unicodedata
from dataclasses import dataclass
from typing import Any

from sqlalchemy import select, update
from sqlalchemy.orm import Session

from backend.db import utcnow
from backend.models import AuditChain, AuditEntry

__all__ = ["ChainReport", "RefusalCounter", "audit", "clean_text", "entry_hash", "verify_chain"]

_SECRET_WORDS = ("password", "token", "code_plain", "secret")
ACTOR_LENGTH = 96
TARGET_LENGTH = 128


def clean_text(text: str, limit: int) -> str:
    """``text`` with control and format characters escaped, cut to ``limit`` characters."""
    out = "".join(
        f"\\u{ord(ch):04x}" if unicodedata.category(ch).startswith("C") else ch for ch in text
    )
    return out[:limit]


def _timestamp(at: dt.datetime) -> str:
    return at.astimezone(dt.UTC).isoformat(timespec="microseconds")


def entry_hash(
    previous_hash: str, at: dt.datetime, actor: str, action: str, target: str, detail: Any
) -> str:
    """SHA-256 (hex) of a row's content chained to the hash of the row before it."""
    payload = json.dumps(
        [previous_hash, _timestamp(at), actor, action, target, detail],
        sort_keys=True,
        separators=(",", ":"),
        ensure_ascii=True,
    )
    return hashlib.sha256(payload.encode()).hexdigest()


def audit(db: Session, actor: str, action: str, target: str = "", **detail: Any) -> None:
    """Add an audit entry to the current transaction (it commits with the action itself)."""
    for key in detail:
        if any(word in key for word in _SECRET_WORDS):
            raise ValueError(f"audit detail {key!r} looks like a secret; never log secrets")
    actor = clean_text(actor, ACTOR_LENGTH)
    target = clean_text(target, TARGET_LENGTH)
    detail = json.loads(json.dumps(detail, default=str))  # exactly what the JSON column reads
    # the head row first: its lock orders every writer of the chain until this commits
    db.execute(update(AuditChain).where(AuditChain.id == 1).values(length=AuditChain.length + 1))
    previous = db.scalar(select(AuditChain.last_hash).where(AuditChain.id == 1))
    if previous is None:
        raise RuntimeError("the audit chain head is missing (database not migrated?)")
    at = utcnow()
    digest = entry_hash(previous, at, actor, action, target, detail)
    db.add(
        AuditEntry(
            at=at,
            actor=actor,
            action=action,
            target=target,
            detail=detail,
            previous_hash=previous,
            entry_hash=digest,
        )
    )
    db.execute(update(AuditChain).where(AuditChain.id == 1).values(last_hash=digest))


@dataclass(frozen=True)
class ChainReport:
    """What :func:`verify_chain` found: ``ok`` and, if not, the first problem."""

    entries: int
    ok: bool
    problem: str = ""
    head_hash: str = ""


def verify_chain(db: Session) -> ChainReport:
    """Recompute the chain in id order; the first row that does not fit is reported."""
    previous = ""
    count = 0
    for entry in db.scalars(select(AuditEntry).order_by(AuditEntry.id)).yield_per(1000):
        count += 1
        if entry.previous_hash != previous:
            return ChainReport(
                count, False, f"entry {entry.id}: a row before it was deleted, inserted or edited"
            )
        digest = entry_hash(
            previous, entry.at, entry.actor, entry.action, entry.target, entry.detail
        )
        if digest != entry.entry_hash:
            return ChainReport(count, False, f"entry {entry.id}: its content was edited")
        previous = digest
    head = db.get(AuditChain, 1)
    if head is None:
        return ChainReport(count, False, "the chain head (audit_chain) is missing")
    if head.length != count or head.last_hash != previous:
        return ChainReport(
            count,
            False,
            f"the chain head counts {head.length} entries, the log holds {count}: "
            "rows at the end were deleted or added",
        )
    return ChainReport(count, True, head_hash=previous)


class RefusalCounter:
    """Counts refused requests per (status, client, path) and writes them once a minute."""

    def __init__(self, window: float = 60.0, max_keys: int = 1000) -> None:
        self.window = window
        self.max_keys = max_keys
        self._counts: dict[tuple[int, str, str], int] = {}
        self._started: dt.datetime | None = None
        self._lock = threading.Lock()

    def note(self, status: int, client: str, path: str) -> None:
        key = (status, clean_text(client, 64), clean_text(path, 96))
        with self._lock:
            if self._started is None:
                self._started = utcnow()
            if key not in self._counts and len(self._counts) >= self.max_keys:
                key = (status, "(many)", "(many)")
            self._counts[key] = self._counts.get(key, 0) + 1

    def due(self) -> bool:
        with self._lock:
            started = self._started
        return started is not None and (utcnow() - started).total_seconds() >= self.window

    def flush(self, db: Session) -> int:
        """Write one ``http.refused`` entry per key counted since the last flush."""
        with self._lock:
            counts, self._counts = self._counts, {}
            started, self._started = self._started, None
        for (status, client, path), count in sorted(counts.items()):
            audit(
                db,
                f"client:{client}",
                "http.refused",
                path,
                status=status,
                count=count,
                since=started.isoformat() if started else None,
            )
        return len(counts)
