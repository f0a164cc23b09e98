"""The steps every experiment goes through once claimed, whichever executor runs it:
validate → interlock → execute → seal its series. The worker claims before and records the end
after (``services.worker``); the executor (the worker's rig, or a simulated rig in a cluster
task) and the recorder (the database sink, or memory) are parameters."""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from pydantic import TypeAdapter

from vsl_lab.errors import Invalid
from vsl_lab.rig.base import RunOutcome, RunSink, SpeedLimit
from vsl_lab.services.execution.context import RunContext
from vsl_lab.services.run_sink import StorageFailed
from vsl_lab.services.validation import ActiveModel
from vsl_lab.specs import ExperimentSpec

log = logging.getLogger(__name__)
SPEC: TypeAdapter[Any] = TypeAdapter(ExperimentSpec)
REFUSED = "refused at start by the safety interlock: "
BEFORE_START = "aborted before it started"


class Executor(Protocol):
    """Runs a checked experiment under the speed limit, with ``model``'s plant if simulated."""

    def run(self, spec: Any, sink: RunSink, aborted: Callable[[], bool], limit: SpeedLimit,
            model: ActiveModel) -> RunOutcome: ...


class Recorder(Protocol):
    """Where a run's samples go: :meth:`open` the sink before the run, :meth:`seal` after it
    (a failure to store ends the run ``failed``, returned as its outcome)."""

    def open(self) -> RunSink: ...

    def seal(self, sink: RunSink, outcome: RunOutcome) -> RunOutcome: ...


@dataclass(frozen=True)
class Cleared:
    """The interlock let the item start: the limit the rig supervises."""

    limit: SpeedLimit


@dataclass(frozen=True)
class Refused:
    """The interlock refused the item at start."""

    outcome: RunOutcome


@dataclass(frozen=True)
class ItemEnd:
    """How the pipeline ended an item; ``ran``: its sink was opened (and sealed)."""

    outcome: RunOutcome
    ran: bool


def validate(spec: dict[str, Any]) -> Any:
    """The queued spec, parsed (pydantic's ``ValidationError`` if it no longer parses)."""
    return SPEC.validate_python(spec)


def interlock(context: RunContext, spec: Any) -> Cleared | Refused:
    """The interlock's check at start (defence in depth: the queue may be older than the rules
    or the calibration), and the speed limit that follows from it."""
    try:
        context.policy.check(spec, context.model)
    except Invalid as exc:
        return Refused(RunOutcome("failed", {}, REFUSED + exc.message))
    return Cleared(context.policy.speed_limit(spec, context.model))


def execute(context: RunContext, spec: Any, executor: Executor, sink: RunSink,
            aborted: Callable[[], bool], limit: SpeedLimit) -> RunOutcome:
    """Run the item (unless aborted since its claim); any failure is its outcome."""
    try:
        if aborted():  # aborted (or e-stopped) between its claim and here
            return RunOutcome("aborted", {}, BEFORE_START)
        return executor.run(spec, sink, aborted, limit, context.model)
    except StorageFailed as exc:  # the sink could not store a chunk: the run ends here
        log.error("%s", exc)
        return RunOutcome("failed", {}, str(exc))
    except Exception as exc:
        log.exception("the run failed")
        return RunOutcome("failed", {}, f"{type(exc).__name__}: {exc}")


def run_item(context: RunContext, spec: dict[str, Any], executor: Executor,
             recorder: Recorder, aborted: Callable[[], bool] = lambda: False) -> ItemEnd:
    """Validate, check, run and seal one claimed experiment."""
    parsed = validate(spec)
    verdict = interlock(context, parsed)
    if isinstance(verdict, Refused):
        return ItemEnd(verdict.outcome, ran=False)
    sink = recorder.open()
    outcome = execute(context, parsed, executor, sink, aborted, verdict.limit)
    return ItemEnd(recorder.seal(sink, outcome), ran=True)
