"""What a worker holds while it runs an item: a :class:`Claim` (with its own abort flag) and,
when a run's samples were stored elsewhere (e.g. by a cluster task), their :class:`Series`."""

from __future__ import annotations

import dataclasses
import threading
from typing import Any


@dataclasses.dataclass
class Claim:
    """A queue item a worker claimed: running, with its run, until ``Worker.finish``.

    Each claim has its own abort flag, so an abort meant for one item is never cleared by
    claiming another, and one that arrives between the claim and the start is obeyed
    (the item ends ``aborted`` before the rig moves)."""

    item_id: int
    run_id: int | None
    kind: str
    spec: dict[str, Any]
    abort_reason: str | None = None
    _aborted: threading.Event = dataclasses.field(default_factory=threading.Event, repr=False)

    @property
    def aborted(self) -> bool:
        """True once an abort (or e-stop, or shutdown) was asked for this item."""
        return self._aborted.is_set()

    def abort(self, reason: str) -> None:
        if not self._aborted.is_set():
            self.abort_reason = reason
        self._aborted.set()


@dataclasses.dataclass(frozen=True)
class Series:
    """What the database records of a run's stored samples."""

    channels: tuple[str, ...]
    sample_rate_hz: float
    n_samples: int
