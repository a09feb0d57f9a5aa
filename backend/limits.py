"""A cap on request bodies, as plain ASGI middleware in front of everything else.

A declared ``Content-Length`` above the cap is answered 413 before a byte of the body is
read; a body without one (chunked) is counted while it arrives and cut off at the cap
with 413. The cap is ``default`` unless ``paths`` names a smaller (or larger) one for a
(method, path) pair, e.g. the protocol upload.
"""

from __future__ import annotations

import json

from starlette.exceptions import HTTPException

__all__ = ["BodyLimit", "BodyTooLarge"]


class BodyTooLarge(HTTPException):
    """The body passed the cap while it was being received (answered 413 by the app)."""

    def __init__(self, limit: int) -> None:
        super().__init__(413, f"the request body may have at most {limit} bytes")


class BodyLimit:
    def __init__(self, app, default: int, paths: dict[tuple[str, str], int] | None = None):
        self.app = app
        self.default = default
        self.paths = dict(paths or {})

    def limit_for(self, method: str, path: str) -> int:
        return self.paths.get((method, path.rstrip("/") or "/"), self.default)

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        limit = self.limit_for(scope["method"], scope["path"])
        for name, value in scope.get("headers", ()):
            if name == b"content-length":
                try:
                    declared = int(value)
                except ValueError:
                    await _too_large(send, limit, "a Content-Length that is not a number")
                    return
                if declared > limit:
                    await _too_large(send, limit)
                    return
        received = 0
        started = False

        async def counted_receive():
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > limit:
                    raise BodyTooLarge(limit)
            return message

        async def tracked_send(message):
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, counted_receive, tracked_send)
        except BodyTooLarge:
            if not started:
                await _too_large(send, limit)


async def _too_large(send, limit: int, why: str = "") -> None:
    detail = f"the request body may have at most {limit} bytes"
    if why:
        detail = f"{detail} (got {why})"
    body = json.dumps({"detail": detail}).encode()
    await send(
        {
            "type": "http.response.start",
            "status": 413,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(body)).encode()),
                (b"connection", b"close"),
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})
