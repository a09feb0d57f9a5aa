"""The audit log (read-only)."""

from __future__ import annotations

import datetime as dt
from typing import Annotated, Any

from fastapi import APIRouter, Query
from sqlalchemy import select

from backend.api.deps import AdminDep, SessionDep
from backend.models import AuditEntry

router = APIRouter(prefix="/audit", tags=["audit"])


@router.get("")
def list_audit(
    who: AdminDep,
    db: SessionDep,
    limit: int = Query(default=200, ge=1, le=5000),
    actor: str | None = Query(default=None, max_length=96, description="part of the actor"),
    action: str | None = Query(
        default=None, max_length=64, description="action or its prefix, e.g. trial."
    ),
    target: str | None = Query(default=None, max_length=128, description="e.g. session:3"),
    since: Annotated[dt.datetime | None, Query(description="from this time (ISO 8601)")] = None,
    until: Annotated[dt.datetime | None, Query(description="until this time (ISO 8601)")] = None,
) -> list[dict[str, Any]]:
    """The latest audit entries matching the filters, newest first."""
    query = select(AuditEntry)
    if actor:
        query = query.where(AuditEntry.actor.contains(actor, autoescape=True))
    if action:
        query = query.where(AuditEntry.action.startswith(action, autoescape=True))
    if target:
        query = query.where(AuditEntry.target == target)
    if since is not None:
        query = query.where(AuditEntry.at >= _utc(since))
    if until is not None:
        query = query.where(AuditEntry.at <= _utc(until))
    rows = db.scalars(query.order_by(AuditEntry.id.desc()).limit(limit))
    return [
        {
            "id": e.id,
            "at": e.at.isoformat(),
            "actor": e.actor,
            "action": e.action,
            "target": e.target,
            "detail": e.detail,
        }
        for e in rows
    ]


def _utc(moment: dt.datetime) -> dt.datetime:
    """A filter time without a zone is taken as UTC (the log's own)."""
    return moment if moment.tzinfo is not None else moment.replace(tzinfo=dt.UTC)
