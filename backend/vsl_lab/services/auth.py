"""Bearer tokens with roles viewer < operator < admin, stored as SHA-256 hashes."""

from __future__ import annotations

import hashlib
import hmac
import secrets
import threading
import time
from collections import deque
from dataclasses import dataclass

from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from vsl_lab.db.engine import lock_table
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
    """Counts failed sign-ins (unknown or revoked tokens) per client address.

    After ``limit`` failures within ``window_s`` an address gets 429 for its *wrong* tokens
    until the window has passed; a valid token is never refused (callers authenticate first
    and consult the limiter only when that fails), so guessing from a shared address cannot
    lock an operator out of E-STOP. Memory is bounded: ``max_clients`` addresses, each with
    at most ``limit`` timestamps; expired addresses are dropped first, then the oldest.
    """

    def __init__(self, limit: int = 20, window_s: float = 60.0,
                 max_clients: int = 10_000) -> None:
        self.limit, self.window_s, self.max_clients = limit, window_s, max_clients
        self._failures: dict[str, deque[float]] = {}
        self._lock = threading.Lock()

    def check(self, client: str) -> None:
        """Raise ``TooManyRequests`` if ``client`` used up its failures in the window."""
        now = time.monotonic()
        with self._lock:
            recent = [t for t in self._failures.get(client, ()) if now - t < self.window_s]
            if len(recent) >= self.limit:
                wait = self.window_s - (now - recent[-self.limit])
                raise TooManyRequests(f"too many failed sign-ins from this address; "
                                      f"try again in {max(wait, 1):.0f} s with a valid token")

    def failed(self, client: str) -> None:
        now = time.monotonic()
        with self._lock:
            if client not in self._failures and len(self._failures) >= self.max_clients:
                self._evict(now)
            self._failures.setdefault(client, deque(maxlen=self.limit)).append(now)

    def _evict(self, now: float) -> None:
        expired = [c for c, ts in self._failures.items() if not ts or now - ts[-1] >= self.window_s]
        for c in expired:
            del self._failures[c]
        while len(self._failures) >= self.max_clients:  # drop the oldest address
            del self._failures[next(iter(self._failures))]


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


def is_active(factory: sessionmaker[Session], token_id: int) -> bool:
    """Whether the token still exists and is not revoked (streams re-check this)."""
    with factory() as session:
        row = session.get(ApiToken, token_id)
        return row is not None and row.revoked_at is None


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
        lock_table(session, ApiToken.__tablename__)  # API processes may start together
        if session.scalar(select(ApiToken.id).limit(1)) is not None:
            return None
        _, created = create_token(session, "admin", "admin", secret)
        return created
