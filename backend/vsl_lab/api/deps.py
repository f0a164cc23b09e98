"""Dependencies shared by the routers: the lab, the database session, the caller's role."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Annotated

from fastapi import Depends, Header, Path, Request
from sqlalchemy.orm import Session

from vsl_lab.errors import Unauthorized
from vsl_lab.lab import Lab
from vsl_lab.services.auth import Principal, authenticate


def get_lab(request: Request) -> Lab:
    lab: Lab = request.app.state.lab
    return lab


LabDep = Annotated[Lab, Depends(get_lab)]


def get_session(lab: LabDep) -> Iterator[Session]:
    with lab.factory() as session:
        yield session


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
