"""What the Dask executor (``services.compute``) uses of a worker, and what a worker uses of
it: interfaces owned here, so that neither module imports the other."""

from __future__ import annotations

from typing import Protocol

from vsl_lab.rig.base import Rig, RunOutcome
from vsl_lab.services.artifacts import SeriesStore
from vsl_lab.services.claims import Claim, Series
from vsl_lab.services.execution.context import RunContext


class ClaimQueue(Protocol):
    """A worker's claiming and recording, as a cluster executor drives it."""

    @property
    def rig(self) -> Rig: ...

    @property
    def store(self) -> SeriesStore: ...

    @property
    def stopping(self) -> bool: ...

    def run_context(self) -> RunContext: ...

    def runs_itself(self, claim: Claim) -> bool: ...

    def claim(self, limit: int = 1) -> list[Claim]: ...

    def execute(self, claim: Claim) -> None: ...

    def finish(self, claim: Claim, outcome: RunOutcome, series: Series | None = None) -> None:
        ...

    def finish_many(self, ends: list[tuple[Claim, RunOutcome, Series | None]]) -> None: ...

    def idle(self, timeout_s: float = 0.25) -> None: ...


class Stepper(Protocol):
    """An executor that takes turns of the worker's loop (``services.compute.DaskCompute``)."""

    def step(self, queue: ClaimQueue) -> bool: ...
