"""Dependencies shared by the routers: the lab, the database session, the caller's role."""

from __future__ import annotations

from collections.abc import AsyncIterator, Callable
from typing import Annotated

from fastapi import Depends, Header, Path, Request
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool

from vsl_lab.errors import Unauthorized
from vsl_lab.lab import Lab
from vsl_lab.services.auth import Principal, authenticate


async def get_lab(request: Request) -> Lab:
    """The lab (``async``: no I/O, so FastAPI calls it in the event loop, not in a thread)."""
    lab: Lab = request.app.state.lab
    return lab


LabDep = Annotated[Lab, Depends(get_lab)]


async def get_session(lab: LabDep) -> AsyncIterator[Session]:
    """A session for the request, opened in the event loop: a session connects only when
    first used (in the endpoint's thread), so this costs no I/O and saves the two thread hops
    of a sync dependency. Closing it ends its transaction (a rollback): on SQLite a local call
    of microseconds, done here; on a server database a round trip, done in a thread."""
    session = lab.factory()
    try:
        yield session
    finally:
        if session.get_bind().dialect.name == "sqlite":
            session.close()
        else:
            await run_in_threadpool(session.close)


SessionDep = Annotated[Session, Depends(get_session)]


def authorize(lab: Lab, request: Request, authorization: str | None, role: str) -> Principal:
    """The caller's principal if its token is valid and has at least ``role``."""
    try:  # first: a valid token is never refused by the sign-in limiter
        principal = authenticate(lab.factory, authorization)
    except Unauthorized:
        if authorization and authorization.strip():  # a token was tried, and was wrong
            # the TCP peer, or the proxy's X-Forwarded-For if VSL_LAB_FORWARDED_ALLOW_IPS
            client = request.client.host if request.client else "unknown"
            lab.limiter.check(client)
            lab.limiter.failed(client)
        raise
    principal.require(role)
    return principal


def caller(role: str) -> Callable[..., Principal]:
    """A dependency that authenticates the bearer token and requires at least ``role``."""

    def dependency(request: Request, lab: LabDep,
                   authorization: Annotated[str | None, Header()] = None) -> Principal:
        return authorize(lab, request, authorization, role)

    return dependency


MAX_ID = 2**62
Id = Annotated[int, Path(ge=1, le=MAX_ID, description="an id (SQLite integer)")]

Viewer = Annotated[Principal, Depends(caller("viewer"))]
Operator = Annotated[Principal, Depends(caller("operator"))]
Admin = Annotated[Principal, Depends(caller("admin"))]


async def expensive(request: Request, who: Viewer) -> AsyncIterator[Principal]:
    """The caller (a viewer at least), holding one of its token's slots for expensive requests
    until the answer is made (429 with ``Retry-After`` past
    ``VSL_LAB_EXPENSIVE_REQUESTS_PER_TOKEN``); ``async``: the count is kept in the event loop,
    so that a refusal costs no thread."""
    release = request.app.state.budget.acquire(who)
    try:
        yield who
    finally:
        release()


ExpensiveViewer = Annotated[Principal, Depends(expensive)]
"""A viewer (or more) whose request computes or reads much: under its token's budget."""
