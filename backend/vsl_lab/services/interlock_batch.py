"""The checks of a submission of several specs: every item's cheap checks, then the
interlock's predictions of those that pass, each distinct spec once, on an executor (the
lab's process pool, :mod:`vsl_lab.services.interlock_pool`)."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import Executor, Future

from vsl_lab.errors import ErrorCode, Invalid
from vsl_lab.rig.base import RigLimits
from vsl_lab.services.interlock_prediction import Problem, predict
from vsl_lab.services.spec_checks import RunBounds, check_spec
from vsl_lab.services.speed_limits import NOMINAL, ActiveModel, speed_limit_for
from vsl_lab.specs import ImpactSpec, MotionSpec

_Task = tuple[str, type, float, str, int | None, float]
"""One interlock prediction: the spec's JSON and class, the limit, the model and its id,
the force bound (what :func:`predict` reads; small and picklable, for a process pool)."""

TASKS_PER_CHUNK = 4
"""Predictions one executor task runs (fewer tasks, less pickling; enough of them in flight
to keep every worker busy to the end of a batch and to report progress)."""


def check_specs(specs: list[MotionSpec | ImpactSpec], limits: RigLimits, hic_max: float,
                batch: bool = False, bounds: RunBounds | None = None, *,
                executor: Executor | None = None, model: ActiveModel | None = None) -> None:
    """:func:`check_spec` for a submission: first the cheap checks of every item, then the
    interlock's simulations, so that a bad item refuses a batch before any work is done. The
    simulations of distinct specs run on ``executor`` (default: in this thread); the first
    refused item, in the batch's order, is the error, as if they had run one after another.
    ``model``: the lab's active calibration (``Lab.models``; None: the nominal model)."""
    prefixes = [f"items.{i}." if batch else "" for i in range(len(specs))]
    model = model or NOMINAL
    for spec, prefix in zip(specs, prefixes, strict=True):
        check_spec(spec, limits, hic_max, prefix, bounds, simulate=False, model=model)
    problems = interlock_many(specs, limits, model, hic_max, executor=executor)
    for problem, prefix in zip(problems, prefixes, strict=True):
        if problem is not None:
            path, message = problem
            raise Invalid(message, [{"path": f"{prefix}{path}", "message": message}],
                          code=ErrorCode.INTERLOCK_REFUSED)


def batch_errors(specs: Sequence[MotionSpec | ImpactSpec], limits: RigLimits, hic_max: float,
                 bounds: RunBounds | None = None, *, model: ActiveModel | None = None,
                 executor: Executor | None = None,
                 progress: Callable[[int], None] | None = None) -> list[list[dict[str, str]]]:
    """Every item's errors (``[]``: accepted), each ``{"path": "items.<i>.<field>", ...}``:
    the checks of :func:`check_spec` on each item, the interlock's predictions of those that
    pass them on ``executor`` (sent as soon as a chunk of them has passed, so that the pool
    works while the rest are checked); ``progress(n)``: n of ``specs`` have their verdict so
    far."""
    model = model or NOMINAL
    errors: list[list[dict[str, str]]] = [[] for _ in specs]
    passed: list[int] = []

    def tasks() -> Iterator[_Task]:
        for i, spec in enumerate(specs):
            try:
                check_spec(spec, limits, hic_max, f"items.{i}.", bounds, simulate=False,
                           model=model)
            except Invalid as exc:
                errors[i] = list(exc.errors)
                continue
            passed.append(i)
            yield _task(spec, limits, hic_max, model)

    problems = _predict_all(tasks(), executor, None if progress is None else (
        lambda n: progress(len(specs) - len(passed) + n)))
    for i, problem in zip(passed, problems, strict=True):
        if problem is not None:
            errors[i] = [{"path": f"items.{i}.{problem[0]}", "message": problem[1]}]
    if progress is not None:
        progress(len(specs))
    return errors


def interlock_many(specs: Sequence[MotionSpec | ImpactSpec], limits: RigLimits,
                   model: ActiveModel, hic_max: float, *, executor: Executor | None = None,
                   progress: Callable[[int], None] | None = None) -> list[Problem]:
    """:func:`interlock` of every spec at its :func:`speed_limit_for` limit, in order: each
    distinct spec is predicted once (on ``executor``, if given), and ``progress(n)`` is told
    how many of ``specs`` have their verdict so far."""
    return _predict_all((_task(spec, limits, hic_max, model) for spec in specs), executor,
                        progress)


def _predict_all(tasks: Iterable[_Task], executor: Executor | None,
                 progress: Callable[[int], None] | None) -> list[Problem]:
    """:func:`predict` of every task, in order, each distinct one once: on ``executor`` a
    chunk is sent as soon as it is full (in this thread when there is no executor, or no more
    than one distinct task)."""
    order: list[_Task] = []
    counts: dict[_Task, int] = {}
    chunks: list[list[_Task]] = [[]]
    futures: list[Future[list[Problem]]] = []
    for task in tasks:
        order.append(task)
        counts[task] = counts.get(task, 0) + 1
        if counts[task] > 1:
            continue
        if len(chunks[-1]) == TASKS_PER_CHUNK:
            if executor is not None:
                futures.append(executor.submit(_predict_chunk, chunks[-1]))
            chunks.append([])
        chunks[-1].append(task)
    if not chunks[-1]:
        chunks.pop()
    elif executor is not None and (futures or len(chunks[-1]) > 1):
        futures.append(executor.submit(_predict_chunk, chunks[-1]))
    results: Iterable[list[Problem]] = (
        (f.result() for f in futures) if futures else map(_predict_chunk, chunks))
    found: dict[_Task, Problem] = {}
    done = 0
    for chunk, problems in zip(chunks, results, strict=True):
        for task, problem in zip(chunk, problems, strict=True):
            found[task] = problem
            done += counts[task]
        if progress is not None:
            progress(done)
    return [found[task] for task in order]


def _task(spec: MotionSpec | ImpactSpec, limits: RigLimits, hic_max: float,
          model: ActiveModel) -> _Task:
    limit = speed_limit_for(spec, limits, hic_max, model=model).hub_rad_s
    return (spec.model_dump_json(exclude={"realtime"}), type(spec), limit, model.key,
            model.calibration_id, limits.max_contact_force_n)


def _predict_chunk(tasks: list[_Task]) -> list[Problem]:
    return [predict(*task) for task in tasks]
