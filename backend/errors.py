"""Domain errors of the server and the HTTP status each one maps to (see backend.main)."""

from __future__ import annotations

__all__ = ["ConflictError", "ForbiddenError", "InputError", "NotFoundError"]


class ConflictError(ValueError):
    """The request does not fit the current state (HTTP 409), e.g. a trial not due now."""


class NotFoundError(LookupError):
    """No such object (HTTP 404)."""


class ForbiddenError(PermissionError):
    """Authenticated, but not allowed to do this (HTTP 403)."""


class InputError(ValueError):
    """The request breaks a rule (HTTP 422). The text names the field and the rule and is
    sent to the client, so it must never repeat the input; any other ``ValueError`` reaches
    the client as a generic message only."""
