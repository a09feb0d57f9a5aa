"""The FastAPI app of the experiment server: ``create_app(settings)``.

At start-up (the app's lifespan) the database is upgraded to the newest migration, the
``admin`` account is created on first start, half-written telemetry is recovered, and the
server joins the rig's zenoh network. Every route lives under ``/api``; ``GET /api/health``
is the only one open without a login.
"""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI, Request, status
from fastapi.responses import JSONResponse

from backend.core.config import Settings, get_settings
from backend.errors import ConflictError, ForbiddenError, NotFoundError
from backend.questionnaires import AnswerError

__all__ = ["create_app"]

log = logging.getLogger(__name__)


def create_app(settings: Settings | None = None) -> FastAPI:
    """The app for ``settings`` (default: from the environment)."""
    settings = settings or get_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        from backend import auth
        from backend.db import make_engine, make_session_factory, session_scope, upgrade_database
        from backend.lab import Lab

        settings.data_dir.mkdir(parents=True, exist_ok=True)
        engine = make_engine(settings.resolved_database_url)
        upgrade_database(engine)
        factory = make_session_factory(engine)
        with session_scope(factory) as db:
            auth.ensure_admin(db, settings.admin_password)
        lab = Lab(settings, factory, connect_rig=settings.server.rig_link)
        lab.start()
        from backend.demo import start_demo

        start_demo(settings, factory)
        app.state.settings = settings
        app.state.engine = engine
        app.state.session_factory = factory
        app.state.lab = lab
        app.state.limiter = auth.AttemptLimiter()
        from backend.power_jobs import PowerJobs

        app.state.power_jobs = PowerJobs(settings.data_dir / "power")
        try:
            yield
        finally:
            app.state.power_jobs.close()
            lab.close()
            engine.dispose()

    app = FastAPI(
        title="steerlab experiment server",
        summary="Studies, counterbalanced protocol, questionnaires, trial recording.",
        lifespan=lifespan,
        docs_url="/api/docs",
        openapi_url="/api/openapi.json",
        redoc_url=None,
    )

    from backend.api.routes import ROUTERS

    for router in ROUTERS:
        app.include_router(router, prefix="/api")
    from backend.web import router as pages_router  # the browser pages (frontend/)

    app.include_router(pages_router)
    _install_error_handlers(app)

    @app.middleware("http")
    async def security_headers(request: Request, call_next):
        response = await call_next(request)
        response.headers.setdefault("X-Content-Type-Options", "nosniff")
        response.headers.setdefault("X-Frame-Options", "DENY")
        response.headers.setdefault("Referrer-Policy", "same-origin")
        if request.url.path.startswith("/api/"):
            response.headers.setdefault("Cache-Control", "no-store")
        return response

    return app


def _install_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(AnswerError)
    async def answer_error(request: Request, exc: AnswerError) -> JSONResponse:
        detail = [
            {
                "loc": ["body", "answers", p.item],
                "msg": f"{p.item}: {p.reason}",
                "type": "answer_invalid",
            }
            for p in exc.problems
        ]
        return JSONResponse({"detail": detail}, status_code=status.HTTP_422_UNPROCESSABLE_CONTENT)

    @app.exception_handler(ConflictError)
    async def conflict(request: Request, exc: ConflictError) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=status.HTTP_409_CONFLICT)

    @app.exception_handler(NotFoundError)
    async def not_found(request: Request, exc: NotFoundError) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=status.HTTP_404_NOT_FOUND)

    @app.exception_handler(ForbiddenError)
    async def forbidden(request: Request, exc: ForbiddenError) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=status.HTTP_403_FORBIDDEN)

    @app.exception_handler(OverflowError)
    async def out_of_range(request: Request, exc: OverflowError) -> JSONResponse:
        # e.g. an id beyond SQLite's 64-bit integers in the path: no such thing can exist
        return JSONResponse(
            {"detail": f"a number in the request is out of range (64-bit integers): {exc}"},
            status_code=status.HTTP_422_UNPROCESSABLE_CONTENT,
        )

    @app.exception_handler(ValueError)
    async def bad_value(request: Request, exc: ValueError) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=status.HTTP_422_UNPROCESSABLE_CONTENT)
