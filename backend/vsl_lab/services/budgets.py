"""Per-token budgets: how many expensive requests, and how many event streams, one token may
hold at once — so that no token, whatever its role, can take what the others (and E-STOP)
need. Past its budget a token gets 429 with ``Retry-After``; nothing waits in line."""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import ClassVar

from vsl_lab.errors import ErrorCode, LabError, TooManyRequests
from vsl_lab.services.auth import Principal

PRIVILEGED = ("operator", "admin")
"""Roles whose event streams may take the reserved slots."""


class OverBudget(TooManyRequests):
    """A token holds as many as its budget allows (429; ``Retry-After`` says when to retry)."""

    code = ErrorCode.BUDGET_EXCEEDED

    def __init__(self, message: str, retry_after_s: int) -> None:
        super().__init__(message, [{"path": "Authorization", "message": message}])
        self.headers = {"Retry-After": str(retry_after_s)}


class StreamsFull(LabError):
    """Every event-stream slot open to this caller is taken (503; ``Retry-After``)."""

    status = 503
    headers: ClassVar[dict[str, str]] = {"Retry-After": "5"}


def _release(lock: threading.Lock, counts: dict[int, int], token_id: int,
             after: Callable[[], None] = lambda: None) -> Callable[[], None]:
    """A release of one unit of ``token_id``'s count, safe to call twice."""
    released = False

    def release() -> None:
        nonlocal released
        with lock:
            if released:
                return
            released = True
            counts[token_id] -= 1
            if counts[token_id] <= 0:
                del counts[token_id]
            after()

    return release


class RequestBudget:
    """At most ``per_token`` expensive requests in progress per token."""

    RETRY_AFTER_S = 1

    def __init__(self, per_token: int) -> None:
        self.per_token = per_token
        self._held: dict[int, int] = {}
        self._lock = threading.Lock()

    def acquire(self, who: Principal) -> Callable[[], None]:
        """Take one of ``who``'s slots (or raise :class:`OverBudget`); returns its release."""
        with self._lock:
            held = self._held.get(who.token_id, 0)
            if held >= self.per_token:
                raise OverBudget(
                    f"token '{who.name}' already has {held} expensive requests (fits, "
                    f"compares, series, lists) in progress, the most one token may "
                    f"(VSL_LAB_EXPENSIVE_REQUESTS_PER_TOKEN); wait for one to finish, "
                    f"or retry in {self.RETRY_AFTER_S} s", self.RETRY_AFTER_S)
            self._held[who.token_id] = held + 1
        return _release(self._lock, self._held, who.token_id)

    def held(self, token_id: int) -> int:
        with self._lock:
            return self._held.get(token_id, 0)


class StreamSlots:
    """At most ``limit`` event streams open at once, at most ``per_token`` of them one
    token's, and ``reserved`` of them open only to operator and admin tokens: viewers' streams
    together never take more than ``limit − reserved``, so an operator's stream always opens
    (unless operators themselves hold every slot)."""

    RETRY_AFTER_S = 5

    def __init__(self, limit: int, per_token: int | None = None, reserved: int = 0) -> None:
        if not 0 <= reserved < limit:
            raise ValueError(f"reserved must be from 0 to limit − 1 = {limit - 1}, "
                             f"got {reserved}")
        self.limit, self.reserved = limit, reserved
        self.per_token = per_token if per_token is not None else limit
        self.open = 0
        self.open_unprivileged = 0
        self._held: dict[int, int] = {}
        self._lock = threading.Lock()

    def acquire(self, who: Principal) -> Callable[[], None]:
        """Take a slot for ``who`` (or raise :class:`OverBudget`, :class:`StreamsFull`);
        returns its release, safe to call twice."""
        privileged = who.role in PRIVILEGED
        with self._lock:
            held = self._held.get(who.token_id, 0)
            if held >= self.per_token:
                raise OverBudget(f"token '{who.name}' already has {held} event streams open, "
                                 f"the most one token may (VSL_LAB_EVENT_STREAMS_PER_TOKEN); "
                                 "close one (one stream per browser tab is enough)",
                                 self.RETRY_AFTER_S)
            if self.open >= self.limit:
                raise StreamsFull(f"{self.open} event streams are open, the most this server "
                                  f"allows (VSL_LAB_MAX_EVENT_STREAMS); retry in a few seconds "
                                  "or close another stream")
            if not privileged and self.open_unprivileged >= self.limit - self.reserved:
                raise StreamsFull(
                    f"{self.open_unprivileged} viewers' event streams are open, the most "
                    f"this server allows them (VSL_LAB_MAX_EVENT_STREAMS less the "
                    f"{self.reserved} of VSL_LAB_EVENT_STREAMS_RESERVED kept for operators); "
                    "retry in a few seconds")
            self.open += 1
            self.open_unprivileged += 0 if privileged else 1
            self._held[who.token_id] = held + 1

        def closed() -> None:  # called under the lock
            self.open -= 1
            self.open_unprivileged -= 0 if privileged else 1

        return _release(self._lock, self._held, who.token_id, closed)
