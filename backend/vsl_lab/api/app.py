"""The FastAPI application: routers under /api/v1, error bodies a person can act on."""

from __future__ import annotations

import logging
import os
from collections.abc import AsyncIterator, Mapping
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException

import vsl_lab
from vsl_lab.api import openapi
from vsl_lab.api.body_limit import BodyLimit
from vsl_lab.api.routes import (
    audit,
    calibrations,
    campaigns,
    events,
    plan,
    queue,
    registry,
    rig,
    runs,
    sweeps,
    tokens,
    viewer,
)
from vsl_lab.errors import ErrorCode, LabError, code_for_status
from vsl_lab.lab import Lab, Role
from vsl_lab.schemas import ErrorBody, Health
from vsl_lab.services.budgets import RequestBudget, StreamSlots
from vsl_lab.settings import Settings, get_settings

log = logging.getLogger("vsl_lab")
API = "/api/v1"
ERRORS: dict[int | str, dict[str, object]] = {
    code: {"model": ErrorBody, "description": text} for code, text in (
        (401, "`unauthorized`: no or unknown token"),
        (403, "`forbidden`: the token's role is too low"),
        (404, "`not_found`: unknown id"),
        (409, "`conflict`: the item's state does not allow this"),
        (413, "`too_large`: request body too large"),
        (422, "`invalid`: invalid input, errors name the fields; `interlock_refused`: the "
              "safety interlock refused the spec"),
        (429, "`too_many_requests`: too many failed sign-ins; `budget_exceeded`: the token "
              "is past its budget of expensive requests or event streams; retry after "
              "Retry-After seconds"),
        (503, "`unavailable`: too many event streams open, retry after Retry-After seconds"
              "; `rig_unconfirmed`: the rig did not confirm an e-stop"))}
"""The error answers every route may give, each an :class:`ErrorBody` whose ``code`` is one of
those listed (``docs/api.md`` has them all)."""
STATIC = Path(os.environ.get("VSL_LAB_STATIC_DIR")
              or Path(__file__).resolve().parents[3] / "frontend_static")


def _validation_errors(exc: RequestValidationError) -> list[dict[str, str]]:
    out = []
    for err in exc.errors():
        loc = [str(p) for p in err.get("loc", ()) if p not in ("body", "query", "path")]
        # drop the discriminator's tag ('motion'/'impact') from the path
        loc = [p for p in loc if p not in ("motion", "excitation", "impact")]
        allowed = err.get("ctx") or {}
        msg = err.get("msg", "invalid")
        if allowed:
            msg = f"{msg} ({', '.join(f'{k}={v}' for k, v in allowed.items())})"
        out.append({"path": ".".join(loc) or "body", "message": msg})
    return out


def error_answer(status: int, code: ErrorCode, message: str, errors: list[dict[str, Any]],
                 headers: Mapping[str, str] | None = None) -> JSONResponse:
    """An error answer, shaped as :class:`~vsl_lab.schemas.ErrorBody`."""
    return JSONResponse(status_code=status, headers=headers,
                        content={"code": str(code), "message": message, "errors": errors})


def write_secret_file(path: Path, secret: str) -> None:
    """Write ``secret`` to ``path`` readable by its owner only (0600, even if it existed)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW, 0o600)
    try:
        os.fchmod(fd, 0o600)
        os.write(fd, (secret + "\n").encode())
    finally:
        os.close(fd)


def announce_admin_token(secret: str, settings: Settings) -> None:
    """Print the generated first admin token in a block of its own, and write it to a file."""
    path = settings.admin_token_path
    try:
        write_secret_file(path, secret)
        saved = f"It is also in {path.resolve()} (readable by you only)."
    except OSError as exc:
        saved = f"It could NOT be written to {path} ({exc.strerror}): copy it now."
    bar = "=" * 78
    print(f"\n{bar}\n  VSL Lab: the first ADMIN TOKEN (no tokens existed, so one was made):\n\n"
          f"      {secret}\n\n  {saved}\n  Sign in at http://{settings.host}:{settings.port}/ "
          "with it; make tokens for others with\n  'vsl-lab token create --role operator "
          "--name alice'. It is shown only this once.\n"
          f"{bar}\n", flush=True)


def create_app(settings: Settings | None = None, lab: Lab | None = None,
               role: Role = "serve") -> FastAPI:
    """The app; ``role`` ``serve`` runs a worker in the process, ``api`` does not."""
    settings = settings or get_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        the_lab = lab or Lab(settings, role)
        if the_lab.bootstrap_secret and not settings.bootstrap_token:
            announce_admin_token(the_lab.bootstrap_secret, settings)
        app.state.lab = the_lab
        the_lab.start()
        try:
            yield
        finally:
            the_lab.stop()

    app = FastAPI(title="VSL Lab", version=vsl_lab.__version__, lifespan=lifespan,
                  docs_url=None, redoc_url=None, openapi_url=f"{API}/openapi.json",
                  generate_unique_id_function=openapi.operation_id,
                  description="Experiments on a variable-stiffness-link arm: queue, runs, rig.")
    if lab is not None:  # available before the lifespan runs (e.g. to ASGI test clients)
        app.state.lab = lab
    app.state.streams = StreamSlots(settings.max_event_streams,
                                    settings.event_streams_per_token,
                                    settings.event_streams_reserved)
    app.state.budget = RequestBudget(settings.expensive_requests_per_token)
    app.add_middleware(BodyLimit, max_bytes=settings.max_request_bytes)
    if settings.cors_origins:  # outermost, so that its headers reach every answer
        app.add_middleware(CORSMiddleware, allow_origins=settings.cors_origins,
                           allow_methods=["*"], allow_headers=["Authorization", "Content-Type"])

    @app.exception_handler(LabError)
    async def lab_error(_: Request, exc: LabError) -> JSONResponse:
        headers: dict[str, str] = dict(getattr(exc, "headers", None) or {})
        if exc.status == 401:
            headers["WWW-Authenticate"] = "Bearer"
        return error_answer(exc.status, exc.code, exc.message, exc.errors, headers)

    @app.exception_handler(RequestValidationError)
    async def invalid(_: Request, exc: RequestValidationError) -> JSONResponse:
        errors = _validation_errors(exc)
        first = errors[0] if errors else {"path": "body", "message": "invalid"}
        return error_answer(422, ErrorCode.INVALID, f"{first['path']}: {first['message']}",
                            errors)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(_: Request, exc: StarletteHTTPException) -> JSONResponse:
        if exc.status_code == 400 and "parsing the body" in str(exc.detail):
            return error_answer(422, ErrorCode.INVALID,
                                "body: not valid JSON (or nested too deeply)",
                                [{"path": "body", "message": "send a JSON object"}])
        return error_answer(exc.status_code, code_for_status(exc.status_code),
                            str(exc.detail), [], exc.headers)

    @app.exception_handler(Exception)
    async def unexpected(_: Request, exc: Exception) -> JSONResponse:
        log.exception("unhandled error")
        return error_answer(500, ErrorCode.INTERNAL,
                            "internal error; the server log has the details", [])

    @app.get(f"{API}/health", response_model=Health, tags=["health"])
    def health() -> Health:
        return Health(status="ok", version=vsl_lab.__version__)

    for module in (queue, runs, rig, events, tokens, plan, viewer, audit, registry,
                   sweeps, calibrations, campaigns):
        app.include_router(module.router, prefix=API, responses=ERRORS)
    openapi.configure(app)
    _offline_docs(app)
    uplot = STATIC / "node_modules" / "uplot" / "dist"
    if uplot.exists():
        app.mount("/vendor/uplot", StaticFiles(directory=uplot), name="uplot")
    if (STATIC / "index.html").exists():
        app.mount("/static", StaticFiles(directory=STATIC / "app"), name="dashboard")

        @app.get("/", include_in_schema=False)
        def index() -> FileResponse:
            return FileResponse(STATIC / "index.html")

        @app.get("/favicon.ico", include_in_schema=False)
        def favicon() -> FileResponse:  # the dashboard's icon, also where browsers look first
            return FileResponse(STATIC / "app" / "favicon.svg", media_type="image/svg+xml")
    return app


SWAGGER_UI = STATIC / "node_modules" / "swagger-ui-dist"
"""Swagger UI's files, from npm (``frontend_static/package.json``), served at /vendor/swagger-ui."""


def _offline_docs(app: FastAPI) -> None:
    """``/docs``: Swagger UI from this server's own files, never from a CDN."""
    if SWAGGER_UI.is_dir():
        app.mount("/vendor/swagger-ui", StaticFiles(directory=SWAGGER_UI), name="swagger-ui")

    @app.get("/docs", include_in_schema=False)
    def docs() -> HTMLResponse:
        if not (SWAGGER_UI / "swagger-ui-bundle.js").is_file():
            return HTMLResponse(status_code=503, content=(
                "<!DOCTYPE html><title>VSL Lab API docs</title><p>Swagger UI's files are not "
                "installed: run <code>npm ci --prefix frontend_static</code> (<code>make "
                f"serve</code> does). The OpenAPI document is at <a href='{API}/openapi.json'>"
                f"{API}/openapi.json</a>.</p>"))
        return get_swagger_ui_html(
            openapi_url=f"{API}/openapi.json", title="VSL Lab API",
            swagger_js_url="/vendor/swagger-ui/swagger-ui-bundle.js",
            swagger_css_url="/vendor/swagger-ui/swagger-ui.css",
            swagger_favicon_url="/vendor/swagger-ui/favicon-32x32.png",
            swagger_ui_parameters={"validatorUrl": None, "persistAuthorization": True})


def create_api_app() -> FastAPI:
    """``vsl-lab api``'s app, for ``uvicorn --factory`` (several processes): no worker."""
    return create_app(get_settings(), role="api")
