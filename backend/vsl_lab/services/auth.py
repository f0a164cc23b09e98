"""Bearer tokens with roles viewer < operator < admin, stored as SHA-256 hashes."""

from __future__ import annotations

import hashlib
import hmac
import secrets
import threading
import time
from dataclasses import dataclass

from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from vsl_lab.db.models import ApiToken, utcnow
from vsl_lab.errors import Forbidden, Invalid, NotFound, TooManyRequests, Unauthorized

ROLES = ("viewer", "operator", "admin")
TOKEN_PREFIX = "vsl_"


@dataclass(frozen=True)
class Principal:
    """Who is calling: the token's id, name and role."""

    token_id: int
    name: str
    role: str

    def require(self, role: str) -> None:
        if ROLES.index(self.role) < ROLES.index(role):
            raise Forbidden(f"this needs the {role} role; "
                            f"your token '{self.name}' is a {self.role}")


def hash_token(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


def new_token_secret() -> str:
    return TOKEN_PREFIX + secrets.token_urlsafe(32)


def create_token(session: Session, name: str, role: str, secret: str | None = None) -> tuple[
        ApiToken, str]:
    """Store a new token; returns the row and the secret (shown once, never stored)."""
    if role not in ROLES:
        raise Invalid(f"role must be one of {ROLES}, got {role!r}",
                      [{"path": "role", "message": f"one of {ROLES}"}])
    name = name.strip()
    if not 1 <= len(name) <= 64:
        raise Invalid("name must be 1 to 64 characters", [{"path": "name",
                                                           "message": "1 to 64 characters"}])
    secret = secret or new_token_secret()
    if len(secret) < 16:
        raise Invalid("a token must be at least 16 characters long")
    row = ApiToken(name=name, role=role, token_hash=hash_token(secret), prefix=secret[:8])
    session.add(row)
    session.flush()
    return row, secret


class FailureLimiter:
    """Refuses a client after ``limit`` failed sign-ins within ``window_s`` (429 until then)."""

    def __init__(self, limit: int = 20, window_s: float = 60.0) -> None:
        self.limit, self.window_s = limit, window_s
        self._failures: dict[str, list[float]] = {}
        self._lock = threading.Lock()

    def check(self, client: str) -> None:
        now = time.monotonic()
        with self._lock:
            recent = [t for t in self._failures.get(client, []) if now - t < self.window_s]
            self._failures[client] = recent
            if len(recent) >= self.limit:
                wait = self.window_s - (now - recent[0])
                raise TooManyRequests(f"too many failed sign-ins from this address; "
                                      f"try again in {wait:.0f} s")

    def failed(self, client: str) -> None:
        with self._lock:
            self._failures.setdefault(client, []).append(time.monotonic())
            if len(self._failures) > 10_000:  # bound the memory an attacker can use
                self._failures.clear()


def authenticate(factory: sessionmaker[Session], authorization: str | None) -> Principal:
    """The principal for an ``Authorization: Bearer …`` header, or ``Unauthorized``."""
    if not authorization or not authorization.lower().startswith("bearer "):
        raise Unauthorized("send an 'Authorization: Bearer <token>' header")
    secret = authorization[7:].strip()
    digest = hash_token(secret)
    with factory() as session:
        row = session.scalar(select(ApiToken).where(ApiToken.token_hash == digest))
    if row is None or row.revoked_at is not None or not hmac.compare_digest(row.token_hash,
                                                                              digest):
        raise Unauthorized("unknown or revoked token")
    return Principal(row.id, row.name, row.role)


def revoke_token(session: Session, token_id: int) -> ApiToken:
    row = session.get(ApiToken, token_id)
    if row is None:
        raise NotFound(f"no token with id {token_id}")
    if row.revoked_at is None:
        row.revoked_at = utcnow()
    return row


def ensure_bootstrap_token(factory: sessionmaker[Session], secret: str | None) -> str | None:
    """On an empty token table, create the first admin token; returns its secret if created."""
    with factory.begin() as session:
        if session.scalar(select(ApiToken.id).limit(1)) is not None:
            return None
        _, created = create_token(session, "admin", "admin", secret)
        return created
