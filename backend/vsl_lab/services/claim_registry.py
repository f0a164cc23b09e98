"""The items a worker holds: its claims, each with its own abort flag, known from the moment
the claim commits until the item's end is recorded (thread-safe)."""

from __future__ import annotations

import threading
from collections.abc import Iterable

from vsl_lab.services.claims import Claim


class ClaimRegistry:
    """A worker's claims by item id, oldest first."""

    def __init__(self) -> None:
        self._claims: dict[int, Claim] = {}
        self._lock = threading.Lock()

    def all(self) -> list[Claim]:
        """The claims held now, oldest first."""
        with self._lock:
            return list(self._claims.values())

    def add(self, claims: Iterable[Claim]) -> None:
        with self._lock:
            self._claims.update((c.item_id, c) for c in claims)

    def forget(self, claims: Iterable[Claim]) -> None:
        with self._lock:
            for c in claims:
                self._claims.pop(c.item_id, None)

    def abort(self, reason: str, item_id: int | None = None) -> bool:
        """Ask the item ``item_id`` (None: every item held) to stop safely; False if no such
        item is held."""
        with self._lock:
            targets = [c for c in self._claims.values()
                       if item_id is None or c.item_id == item_id]
            for claim in targets:
                claim.abort(reason)
        return bool(targets)
