"""Tokens (admin): create, list, revoke; and who the caller is."""

from __future__ import annotations

from fastapi import APIRouter, status

from vsl_lab.api.deps import Admin, Id, LabDep, SessionDep, Viewer
from vsl_lab.db.models import ApiToken
from vsl_lab.schemas import Me, TokenCreate, TokenCreated, TokenList, TokenPublic
from vsl_lab.services import audit, auth

router = APIRouter(tags=["auth"])


@router.get("/me", response_model=Me)
def me(who: Viewer) -> Me:
    return Me(name=who.name, role=who.role)


@router.post("/tokens", response_model=TokenCreated, status_code=status.HTTP_201_CREATED)
def create_token(body: TokenCreate, lab: LabDep, who: Admin) -> TokenCreated:
    with lab.factory.begin() as session:
        row, secret = auth.create_token(session, body.name, body.role)
        audit.record(session, who.name, "token_create", str(row.id), role=body.role)
        public = TokenPublic.model_validate(row)
    return TokenCreated(**public.model_dump(), token=secret)


@router.get("/tokens", response_model=TokenList)
def list_tokens(session: SessionDep, _: Admin) -> TokenList:
    rows = [TokenPublic.model_validate(r) for r in session.query(ApiToken).order_by(ApiToken.id)]
    return TokenList(items=rows, count=len(rows))


@router.delete("/tokens/{token_id}", response_model=TokenPublic)
def revoke_token(token_id: Id, lab: LabDep, who: Admin) -> TokenPublic:
    with lab.factory.begin() as session:
        row = auth.revoke_token(session, token_id)
        audit.record(session, who.name, "token_revoke", str(token_id))
        return TokenPublic.model_validate(row)
