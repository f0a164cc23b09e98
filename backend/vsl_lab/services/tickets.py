"""Viewer tickets: short-lived, single-use proofs that the API authorised a browser.

The API issues a ticket to a caller with (at least) the viewer role; the 3D viewer redeems it
once, within ``ttl_s``, for the principal it was issued to. Only a hash of each ticket is
kept, in memory of the process that runs both the API and the viewer.
"""

from __future__ import annotations

import hashlib
import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from vsl_lab.services.auth import Principal

TICKET_PREFIX = "vslt_"
TICKET_LENGTH = len(TICKET_PREFIX) + 32  # token_urlsafe(24): 192 random bits
MAX_OUTSTANDING = 1000
"""Most unredeemed, unexpired tickets kept (the oldest are dropped beyond it)."""


class TicketRefused(Exception):
    """The ticket is unknown, already used, or expired; the message says which."""


@dataclass(frozen=True)
class Ticket:
    secret: str
    expires_in_s: float


def _digest(secret: str) -> str:
    return hashlib.sha256(secret.encode("utf-8", "surrogatepass")).hexdigest()


def ticket_tag(secret: str) -> str:
    """A ticket's public name: the first 16 hex digits of its hash (it cannot be redeemed),
    so that the dashboard can tell which 3D-view browser its ticket signed in."""
    return _digest(secret.strip())[:16]


class TicketBook:
    """Issues and redeems tickets; thread-safe."""

    def __init__(self, ttl_s: float = 60.0, clock: Callable[[], float] = time.monotonic) -> None:
        self.ttl_s = ttl_s
        self._clock = clock
        self._open: dict[str, tuple[Principal, float]] = {}  # digest → (principal, expiry)
        self._used: dict[str, float] = {}  # digest → expiry, to tell "used" from "unknown"
        self._lock = threading.Lock()

    def issue(self, principal: Principal) -> Ticket:
        secret = TICKET_PREFIX + secrets.token_urlsafe(24)
        now = self._clock()
        with self._lock:
            self._purge(now)
            while len(self._open) >= MAX_OUTSTANDING:
                self._open.pop(next(iter(self._open)))
            self._open[_digest(secret)] = (principal, now + self.ttl_s)
        return Ticket(secret, self.ttl_s)

    def redeem(self, secret: str) -> Principal:
        """The principal the ticket was issued to; the ticket is spent either way."""
        digest = _digest(secret.strip())
        now = self._clock()
        with self._lock:
            entry = self._open.pop(digest, None)
            if entry is None:
                used = digest in self._used
                self._purge(now)
                raise TicketRefused("this ticket was already used; get a new one" if used
                                    else "unknown ticket; get one from the dashboard")
            principal, expiry = entry
            self._used[digest] = expiry
            self._purge(now)
        if now > expiry:
            raise TicketRefused(f"this ticket expired (tickets are valid {self.ttl_s:g} s); "
                                "get a new one")
        return principal

    def _purge(self, now: float) -> None:
        for book in (self._open, self._used):
            for digest in [d for d, v in book.items()
                           if (v[1] if isinstance(v, tuple) else v) < now - self.ttl_s]:
                del book[digest]
