"""Calibrations: identify the rig's parameters from stored runs, and make one the rig's model.

A calibration is created from a run filter (or run ids) and the parameters to fit; it is queued
as an item of kind ``calibration``, which a worker runs (``vsl.identify``, off the request path,
with progress events like any run). An operator can make a completed calibration *active*: the
safety interlock then predicts with its model (and eq. 62 uses its tip masses), the simulated
rig runs its plant, and every run records the calibration it was claimed under.

Every calibration says when it is wrong: its result carries the fit's lack-of-fit verdict
(:mod:`vsl.identification`: residual RMS / sensor noise σ > 2 on a channel) and, on runs the fit
did not see (``holdout_run_ids``: by default the last of two or more runs), the prediction RMS
per channel of the calibrated and of the nominal model (:mod:`vsl.holdout`). Activation refuses
a calibration with a lack of fit or a worse-than-nominal held-out score unless forced, and a
forced activation is audited with the reasons it overrode.

Two kinds: ``motion`` (the default) fits the plant to motion or excitation runs, by
re-simulating each run's closed loop (``method="closed_loop"``) or by output error on the
open-loop plant driven by the recorded torque (``method="output_error"``, not biased by what an
ESO did with the sensors' noise; :mod:`vsl.output_error`); ``contact`` fits a covering's contact
law to impact runs (:mod:`~vsl_lab.services.calibration_contact`). One calibration of each kind
(and, for contact, of each covering) is active at a time; the active model merges them. The
kind, method and covering are kept in the calibration's ``result`` from its creation on.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import fields, replace
from typing import TYPE_CHECKING, Any

from sqlalchemy import func, select, update
from sqlalchemy.orm import Session, sessionmaker

from vsl import InvalidParameter
from vsl.holdout import score_holdout
from vsl.identification import LACK_OF_FIT_TEST
from vsl.identify import DEFAULT_FIT, SENSOR_FIELDS, identify
from vsl.params import RigParams
from vsl.safety import SafetyModel, tip_masses
from vsl.sim import Imperfections, MotionExperiment
from vsl.stepper import peak_speeds
from vsl.twin import PLANT_IMPERFECTIONS, RigModel
from vsl_lab import filters
from vsl_lab.db.engine import lock_table
from vsl_lab.db.models import Calibration, QueueItem, Run, utcnow
from vsl_lab.errors import Conflict, Invalid, NotFound
from vsl_lab.rig.base import RunOutcome
from vsl_lab.services import (
    audit,
    calibration_contact,
    calibration_fit,
    calibration_verdict,
    queue,
)
from vsl_lab.services.events import EventBus
from vsl_lab.services.queue import item_event, offset
from vsl_lab.services.recorded import load_motion_result
from vsl_lab.services.validation import NOMINAL, ActiveModel

if TYPE_CHECKING:
    from vsl_lab.services.claims import Claim
    from vsl_lab.services.execution.context import JobContext

log = logging.getLogger("vsl_lab.calibration")
KIND = "calibration"
"""The queue item kind of a calibration job."""
MAX_RUNS = 20
"""Most runs one calibration may use."""
MAX_SAMPLES = 2_000_000
"""Most samples (per channel, over its runs) one calibration may fit: 1000 s at 2 kHz, about a
quarter of an hour of a worker's time."""
MOTION_KINDS = ("motion", "excitation")
METHODS = ("closed_loop", "output_error")
"""How a motion calibration fits its runs (``vsl.identify``'s ``method``)."""
KINDS = ("motion", calibration_contact.KIND)
FITTABLE: tuple[str, ...] = tuple(
    [f.name for f in fields(RigParams) if f.name not in ("k_link_min_n_per_m",
                                                          "k_link_max_n_per_m")]
    + [n for n in PLANT_IMPERFECTIONS if n not in SENSOR_FIELDS])
"""Parameters a calibration may fit: the plant's (the controller's belief and the sensors are
each run's own; K_min/K_max only bound the schedule)."""


def fittable() -> list[dict[str, Any]]:
    """The parameters a calibration may fit, with their nominal values and whether the default
    fit includes them."""
    nominal = {**{f.name: getattr(RigParams(), f.name) for f in fields(RigParams)},
               **{f.name: getattr(Imperfections(), f.name) for f in fields(Imperfections)}}
    nominal["link_inertia_kg_m2"] = RigParams().link_inertia
    return [{"name": n, "nominal": float(nominal[n]), "default": n in DEFAULT_FIT,
             "part": "imperfections" if n in PLANT_IMPERFECTIONS else "params"}
            for n in FITTABLE]


class _Aborted(Exception):
    pass


# -- creating --------------------------------------------------------------------------------
def _check_fit(fit: list[str] | None) -> list[str]:
    names = list(dict.fromkeys(fit if fit is not None else DEFAULT_FIT))
    if not names:
        raise Invalid("fit must name at least one parameter",
                      [{"path": "fit", "message": f"choose from {list(FITTABLE)}"}])
    bad = [n for n in names if n not in FITTABLE]
    if bad:
        message = f"cannot fit {bad}; a calibration may fit {list(FITTABLE)}"
        raise Invalid(message, [{"path": "fit", "message": message}])
    return names


def _select_runs(session: Session, filter_text: str | None,
                 run_ids: list[int] | None) -> list[Run]:
    if run_ids is not None and filter_text:
        message = "give either a filter or run_ids, not both"
        raise Invalid(message, [{"path": "run_ids", "message": message}])
    if run_ids is not None and not run_ids:
        message = "run_ids is empty: give the runs' ids, or a filter instead"
        raise Invalid(message, [{"path": "run_ids", "message": message}])
    if run_ids:
        runs = [session.get(Run, i) for i in dict.fromkeys(run_ids)]
        missing = [i for i, r in zip(dict.fromkeys(run_ids), runs, strict=True) if r is None]
        if missing:
            raise Invalid(f"no runs {missing}", [{"path": "run_ids",
                                                  "message": f"unknown run ids {missing}"}])
        found = [r for r in runs if r is not None]
    else:
        # a filter selects the runs that can be re-simulated: completed motion or excitation
        # runs that kept their samples, all of them (no gaps from a lossy rig link)
        query = select(Run).where(Run.kind.in_(MOTION_KINDS), Run.status == "completed",
                                  Run.n_samples > 0)
        cond = filters.parse(filter_text or "")
        if cond is not None:
            query = query.where(cond)
        found = []
        for r in session.scalars(query.order_by(Run.id)):  # read only as far as needed
            if not r.gaps and (r.spec or {}).get("store_series", True):
                found.append(r)
                if len(found) > MAX_RUNS:
                    break
    path = "run_ids" if run_ids else "filter"
    if not found:
        message = ("no completed motion or excitation run with all its samples matches the "
                   "filter" if not run_ids else "no runs given")
        raise Invalid(message, [{"path": path, "message": message}])
    if len(found) > MAX_RUNS:
        message = (f"more than {MAX_RUNS} runs match; a calibration uses at most {MAX_RUNS}: "
                   "narrow the filter (e.g. add 'and kind = excitation' or an id range)")
        raise Invalid(message, [{"path": path, "message": message}])
    total = sum(r.n_samples or 0 for r in found)
    if total > MAX_SAMPLES:
        message = (f"these runs hold {total} samples; a calibration fits at most {MAX_SAMPLES} "
                   "(1000 s at 2 kHz): choose fewer or shorter runs")
        raise Invalid(message, [{"path": path, "message": message}])
    for r in found:
        problem = None
        if r.kind not in MOTION_KINDS:
            problem = f"run {r.id} is an {r.kind} run; calibrations use motion or excitation runs"
        elif r.status != "completed":
            problem = f"run {r.id} is {r.status}; only completed runs can be re-simulated"
        elif not r.n_samples or not (r.spec or {}).get("store_series", True):
            problem = f"run {r.id} kept no samples (store_series = false)"
        elif r.gaps:
            problem = (f"run {r.id} lost samples on the rig link ({len(r.gaps)} gap(s)); a run "
                       "is re-simulated sample by sample, so it needs all of them")
        if problem:
            raise Invalid(problem, [{"path": path, "message": problem}])
    return found


def _request(kind: str, method: str | None, covering: str | None,
             fit: list[str] | None) -> tuple[list[str], dict[str, Any]]:
    """The fit's names and what the calibration keeps of its request (in ``result``)."""
    if kind not in KINDS:
        message = f"kind must be one of {list(KINDS)}, got {kind!r}"
        raise Invalid(message, [{"path": "kind", "message": message}])
    if kind == calibration_contact.KIND:
        if method is not None:
            message = "method applies to motion calibrations; a contact calibration has none"
            raise Invalid(message, [{"path": "method", "message": message}])
        return (calibration_contact.check_fit(fit),
                {"kind": kind, "covering": calibration_contact.check_covering(covering)})
    if covering is not None:
        message = "covering applies to contact calibrations (kind = contact)"
        raise Invalid(message, [{"path": "covering", "message": message}])
    if method is None:  # chosen by the runs' controllers once they are selected (create)
        return _check_fit(fit), {"kind": kind, "method": None}
    if method not in METHODS:
        message = f"method must be one of {list(METHODS)}, got {method!r}"
        raise Invalid(message, [{"path": "method", "message": message}])
    return _check_fit(fit), {"kind": kind, "method": method}


OBSERVER_CONTROLLERS = ("PDESO", "PDESODF")
"""Controllers whose extended state observer feeds the sensors' noise back into the loop: a
re-simulated closed loop is biased on their runs (issue 23: viscous friction +27.5 % under
PDESODF), the output-error fit is not."""


def default_method(controllers: list[str | None]) -> str:
    """A motion calibration's method when the request names none: ``output_error`` if any run
    was recorded under an observer controller, ``closed_loop`` (the faster) otherwise."""
    return ("output_error" if any(c in OBSERVER_CONTROLLERS for c in controllers)
            else "closed_loop")


def create(factory: sessionmaker[Session], bus: EventBus, actor: str, *,
           filter_text: str | None = None, run_ids: list[int] | None = None,
           fit: list[str] | None = None, note: str | None = None,
           holdout_run_ids: list[int] | None = None, kind: str = "motion",
           method: str | None = None, covering: str | None = None) -> Calibration:
    """Validate, then store the calibration and queue its job (one transaction).

    ``holdout_run_ids``: runs to score the model on and not fit (selected runs, or further
    eligible runs); ``None``: the last selected run when there are two or more; ``[]``: none.
    ``kind``: ``motion`` (``method``: ``closed_loop`` or ``output_error``; None: by the runs'
    controllers, :func:`default_method`) or ``contact``
    (``covering``: the law to fit, from that covering's impact runs).
    """
    names, request = _request(kind, method, covering, fit)
    select_runs = (_select_runs if kind == "motion"
                   else calibration_contact.select_runs(request["covering"], MAX_RUNS))
    with factory.begin() as session:
        runs, held = calibration_verdict.holdout(
            session, select_runs(session, filter_text, run_ids), holdout_run_ids,
            select_runs, MAX_RUNS)
        if kind == "motion" and request["method"] is None:
            request["method"] = default_method([r.controller for r in runs])
        lock_table(session, QueueItem.__tablename__)
        cal = Calibration(created_by=actor, status="queued", filter=filter_text or None,
                          run_ids=[r.id for r in runs], holdout_run_ids=held, fit=names,
                          note=note, result=dict(request), active=False)
        session.add(cal)
        session.flush()
        last = session.scalar(select(func.max(QueueItem.position))
                              .where(QueueItem.state == "queued")) or 0
        item = QueueItem(position=last + 1, state="queued", kind=KIND,
                         spec={"calibration_id": cal.id}, submitted_by=actor)
        session.add(item)
        session.flush()
        cal.item_id = item.id
        audit.record(session, actor, "calibrate", str(cal.id), runs=cal.run_ids, fit=names,
                     holdout=held, **request)
        event = item_event(item, offset(session))
        session.expunge(cal)
    bus.publish("item", event)
    return cal


# -- the job -----------------------------------------------------------------------------------
def run_job(job: JobContext, claim: Claim) -> RunOutcome:
    """The worker's handler of ``calibration`` items."""
    cal_id = int(claim.spec["calibration_id"])
    factory, bus = job.factory, job.bus
    with factory.begin() as session:
        cal = session.get(Calibration, cal_id)
        if cal is None:
            return RunOutcome("failed", {}, f"calibration {cal_id} no longer exists")
        cal.status = "running"
        run_ids, names = list(cal.run_ids), list(cal.fit)
        held = list(cal.holdout_run_ids or [])
        request = {k: v for k, v in (cal.result or {}).items()
                   if k in ("kind", "method", "covering")}
    if request.get("kind") == calibration_contact.KIND:
        return _run_contact_job(job, claim, cal_id, run_ids, held, names, request)
    method = str(request.get("method") or "closed_loop")
    try:
        with factory() as session:
            loaded = {}
            for rid in run_ids:
                run = session.get(Run, rid)
                if run is None:
                    raise Invalid(f"run {rid} was deleted")
                loaded[rid] = load_motion_result(session, job.store, run)
        runs = [loaded[i] for i in run_ids if i not in held]
        last = [0.0]

        def progress(evaluations: int, cost: float) -> None:
            if claim.aborted:
                raise _Aborted(claim.abort_reason or "aborted")
            now = time.monotonic()
            if now - last[0] < 0.5:
                return
            last[0] = now
            # least_squares needs ~(fit + 1) × 15 simulations a stage, twice (a rough guide)
            expected = 2 * 15 * (len(names) + 1) + len(names) + 14
            percent = min(99.0, 100.0 * evaluations / expected)
            with factory.begin() as s:
                s.execute(update(QueueItem).where(QueueItem.id == claim.item_id)
                          .values(progress=percent / 100.0))
            bus.progress(claim.item_id, {"run_id": None, "percent": percent, "stage": KIND,
                                         "live": {"simulations": evaluations, "cost": cost},
                                         "message": f"identifying: {evaluations} simulations "
                                                    f"of {len(runs)} run(s)"})

        result = identify(runs, fit=names, params=RigParams(), imperfections=Imperfections(),
                          progress=progress, method=method)
        holdout = (score_holdout([loaded[i] for i in held], result.model()).to_dict()
                   if held else None)
    except Exception as exc:  # any failure ends the calibration with its item, saying why
        return _ended_by(factory, cal_id, exc)
    summary = {
        "estimates": result.estimates, "stderr": result.stderr, "initial": result.initial,
        "not_identifiable": result.not_identifiable, "residual_rms": result.residual_rms,
        "initial_residual_rms": result.initial_residual_rms,
        "correlation": result.correlation, "evaluations": result.evaluations,
        "n_samples": result.n_samples, "success": result.success, "message": result.message,
        "weights": result.weights, "channels": list(result.channels),
        "lack_of_fit": result.lack_of_fit, "lack_of_fit_test": LACK_OF_FIT_TEST,
        "noise_sigma": result.noise_sigma, "noise_ratio": result.noise_ratio,
        "warnings": list(result.warnings), "kind": "motion", "method": result.method,
        "holdout": None if holdout is None else {"run_ids": held, **holdout}}
    model = result.model().to_dict()
    _store_fits(job, claim, Calibration(id=cal_id, run_ids=run_ids, model=model,
                                           status="completed"))
    _end(factory, cal_id, "completed", None, summary, model)
    return RunOutcome("completed", {}, None)


def _run_contact_job(job: JobContext, claim: Claim, cal_id: int, run_ids: list[int],
                     held: list[int], names: list[str], request: dict[str, Any]) -> RunOutcome:
    """A contact calibration's job: the law fitted on the active motion model's arm."""
    factory = job.factory
    job.bus.progress(claim.item_id, {"run_id": None, "percent": 5.0, "stage": KIND,
                                     "message": f"identifying the {request['covering']} "
                                                f"contact law from {len(run_ids)} impact(s)"})
    try:
        with factory() as session:
            params = read_active(session).params
            loaded = {}
            for rid in run_ids:
                run = session.get(Run, rid)
                if run is None:
                    raise Invalid(f"run {rid} was deleted")
                loaded[rid] = calibration_contact.load_impact_result(session, job.store, run)
        if claim.aborted:
            raise _Aborted(claim.abort_reason or "aborted")
        summary, model = calibration_contact.fit(loaded, run_ids, held, names,
                                                 str(request["covering"]), params)
    except Exception as exc:  # any failure ends the calibration with its item, saying why
        return _ended_by(factory, cal_id, exc)
    _end(factory, cal_id, "completed", None, summary, model)
    return RunOutcome("completed", {}, None)


def _ended_by(factory: sessionmaker[Session], cal_id: int, exc: Exception) -> RunOutcome:
    """End calibration ``cal_id`` with what stopped it: an abort (cancelled) or a failure."""
    if isinstance(exc, _Aborted):
        _end(factory, cal_id, "cancelled", str(exc))
        return RunOutcome("aborted", {}, str(exc))
    if not isinstance(exc, Invalid | InvalidParameter | FloatingPointError | ValueError):
        log.exception("calibration %s failed", cal_id, exc_info=exc)
    message = exc.message if isinstance(exc, Invalid) else f"{type(exc).__name__}: {exc}"
    _end(factory, cal_id, "failed", message)
    return RunOutcome("failed", {}, f"calibration {cal_id}: {message}")


def _store_fits(job: JobContext, claim: Claim, cal: Calibration) -> None:
    """Simulate each run's fit view once, here, so that no request has to (see
    :mod:`~vsl_lab.services.calibration_fit`)."""
    job.bus.progress(claim.item_id, {"run_id": None, "percent": 99.0, "stage": KIND,
                                        "message": "storing the fit of each run"})
    try:
        fits = calibration_fit.FitStore(job.store)
        with job.factory() as session:
            calibration_fit.precompute(session, fits, cal)
    except Exception:  # a cache: the first request computes what is missing
        log.exception("calibration %s: storing the fits failed", cal.id)


def _items_ended(session: Session, items: list[QueueItem]) -> None:
    """A calibration's item ended other than by its job (cancelled, cleared, aborted before it
    started, or its worker died): the calibration ends with it."""
    states = {it.id: it for it in items if it.kind == KIND}
    if not states:
        return
    for cal in session.scalars(select(Calibration).where(
            Calibration.item_id.in_(list(states)),
            Calibration.status.in_(("queued", "running")))):
        item = states[cal.item_id]  # type: ignore[index]
        cal.status = {"cancelled": "cancelled", "aborted": "cancelled",
                      "interrupted": "interrupted"}.get(item.state, "failed")
        cal.error = item.error or f"its queue item {item.id} ended {item.state}"
        cal.finished_at = utcnow()


queue.on_items_ended(_items_ended)


def _end(factory: sessionmaker[Session], cal_id: int, status: str, error: str | None,
         result: dict[str, Any] | None = None, model: dict[str, Any] | None = None) -> None:
    with factory.begin() as session:
        cal = session.get(Calibration, cal_id)
        if cal is None:
            return
        cal.status, cal.error, cal.finished_at = status, error, utcnow()
        if result is not None:
            cal.result, cal.model = result, model


# -- activation ------------------------------------------------------------------------------
def get(session: Session, cal_id: int) -> Calibration:
    cal = session.get(Calibration, cal_id)
    if cal is None:
        raise NotFound(f"no calibration {cal_id}")
    return cal


def activate(factory: sessionmaker[Session], cal_id: int, actor: str,
             force: bool = False, cache: ModelCache | None = None) -> Calibration:
    """Make ``cal_id`` the rig's model (one at a time); one whose verdicts advise against it
    (:func:`~vsl_lab.services.calibration_verdict.problems`) only with ``force``, audited
    with the reasons overridden."""
    with factory.begin() as session:
        lock_table(session, Calibration.__tablename__)
        cal = get(session, cal_id)
        if cal.status != "completed" or not cal.model:
            raise Conflict(f"calibration {cal_id} is {cal.status}; only a completed "
                           "calibration can be made active")
        problem = unusable(cal.model)
        if problem is not None:
            raise Conflict(f"calibration {cal_id}'s model cannot be the rig's: {problem}; "
                           "calibrate again with other runs or parameters")
        overridden = calibration_verdict.problems(cal.result or {})
        if overridden and not force:
            raise Conflict(
                f"calibration {cal_id} was not activated: " + "; ".join(overridden)
                + ". Calibrate again (fit the parameter that differs, or use other runs), or "
                f"activate it anyway with POST /api/v1/calibrations/{cal_id}/activate"
                "?force=true (audited)")
        slot = _slot(cal)
        for other in session.scalars(select(Calibration).where(Calibration.active.is_(True))):
            if _slot(other) == slot:  # one active calibration per kind (and covering)
                other.active = False
        cal.active, cal.activated_at, cal.activated_by = True, utcnow(), actor
        if overridden:
            audit.record(session, actor, "calibration_activate", str(cal_id), forced=True,
                         overridden=overridden)
        else:
            audit.record(session, actor, "calibration_activate", str(cal_id))
        session.flush()
        session.expunge(cal)
    if cache is not None:  # this process sees it at once; the others within their TTL
        cache.invalidate()
    return cal


def unusable(model: dict[str, Any]) -> str | None:
    """Why a stored model cannot serve the interlock (None if it can): it must describe a
    physical arm (eq. 60's tip masses > 0) whose nominal motion test simulates."""
    try:
        rig = RigModel.from_dict(model)
        m_end, m_rot = tip_masses(rig.params)
        if not (m_end > 0 and m_rot > 0):
            return f"its tip masses (eq. 60) are {m_end:.4g} and {m_rot:.4g} kg"
        SafetyModel.for_rig(rig.params)
        if not peak_speeds(rig.apply(MotionExperiment(settle_s=0.2)), rig.params,
                           controller_params=RigParams()).finite:
            return "the paper's motion test diverges on it"
    except (InvalidParameter, TypeError, ValueError) as exc:
        return str(exc)
    return None


def deactivate(factory: sessionmaker[Session], actor: str,
               cache: ModelCache | None = None) -> None:
    """Back to the nominal model."""
    with factory.begin() as session:
        lock_table(session, Calibration.__tablename__)
        session.execute(update(Calibration).where(Calibration.active.is_(True))
                        .values(active=False))
        audit.record(session, actor, "calibration_deactivate", None)
    if cache is not None:
        cache.invalidate()


def _slot(cal: Calibration) -> tuple[str, str]:
    """What an active calibration stands for: the plant, or one covering's contact law."""
    res = cal.result or {}
    if res.get("kind") == calibration_contact.KIND:
        return calibration_contact.KIND, str(res.get("covering"))
    return "motion", ""


def read_active(session: Session) -> ActiveModel:
    """The active model: the active motion calibration's plant (or the nominal one) with the
    contact laws of the active contact calibrations."""
    motion: Calibration | None = None
    contacts: dict[str, Any] = {}
    for cal in session.scalars(select(Calibration).where(Calibration.active.is_(True))
                               .order_by(Calibration.activated_at.desc())):
        if not cal.model:
            continue
        kind, covering = _slot(cal)
        if kind == "motion":
            motion = motion or cal
        else:
            law = RigModel.from_dict(cal.model).contacts.get(covering)
            if law is not None:
                contacts.setdefault(covering, law)
    if motion is None and not contacts:
        return NOMINAL
    base = RigModel.from_dict(motion.model) if motion is not None and motion.model else RigModel()
    if not contacts:
        return ActiveModel(motion.id if motion else None, base)
    return ActiveModel(motion.id if motion else None, replace(base, contacts=contacts))


class ModelCache:
    """A lab's view of the active calibration's model (``Lab.models``; one per lab, passed to
    whatever checks or simulates), read from its database at most every ``ttl_s``: every
    process (API and workers) sees an activation within that time. If the database cannot be
    read, the last model read is kept; before any read succeeded the error propagates (the
    interlock never guesses)."""

    def __init__(self, factory: sessionmaker[Session] | None = None,
                 ttl_s: float = 1.0) -> None:
        self.ttl_s = ttl_s
        self.factory: sessionmaker[Session] | None = factory
        self._value: ActiveModel | None = None
        self._at = 0.0
        self._lock = threading.Lock()

    def attach(self, factory: sessionmaker[Session] | None) -> None:
        with self._lock:
            self.factory, self._value, self._at = factory, None, 0.0

    def invalidate(self) -> None:
        with self._lock:
            self._at = 0.0

    def __call__(self) -> ActiveModel:
        with self._lock:
            if self.factory is None:
                return NOMINAL
            now = time.monotonic()
            if self._value is not None and now - self._at < self.ttl_s:
                return self._value
            try:
                with self.factory() as session:
                    self._value = read_active(session)
                self._at = now
            except Exception:
                if self._value is None:
                    raise
                log.warning("cannot read the active calibration; keeping calibration %s",
                            self._value.calibration_id, exc_info=True)
            return self._value




# -- views ---------------------------------------------------------------------------------------
def public(cal: Calibration, previous: Calibration | None = None) -> dict[str, Any]:
    """The API's view of a calibration; ``previous``: the calibration before it, to compare."""
    out: dict[str, Any] = {
        "id": cal.id, "status": cal.status, "created_at": cal.created_at,
        "created_by": cal.created_by, "item_id": cal.item_id, "filter": cal.filter,
        "run_ids": cal.run_ids, "holdout_run_ids": list(cal.holdout_run_ids or []),
        "fit_run_ids": [i for i in cal.run_ids if i not in (cal.holdout_run_ids or [])],
        "fit": cal.fit, "note": cal.note,
        "kind": (cal.result or {}).get("kind", "motion"),
        "method": (cal.result or {}).get("method", "closed_loop")
        if (cal.result or {}).get("kind", "motion") == "motion" else None,
        "covering": (cal.result or {}).get("covering"),
        "finished_at": cal.finished_at, "error": cal.error, "active": bool(cal.active),
        "activated_at": cal.activated_at, "activated_by": cal.activated_by,
        "result": cal.result or {}, "model": cal.model,
        "activation_problems": calibration_verdict.problems(cal.result or {})
        if cal.status == "completed" else []}
    if previous is not None:
        out["previous"] = {"id": previous.id,
                           "estimates": (previous.result or {}).get("estimates", {}),
                           "stderr": (previous.result or {}).get("stderr", {})}
    return out


def list_recent(session: Session, limit: int) -> tuple[list[Calibration], int, int | None]:
    """The newest ``limit`` calibrations, how many there are, and the active one's id."""
    rows = list(session.scalars(select(Calibration).order_by(Calibration.id.desc())
                                .limit(limit)))
    count = session.scalar(select(func.count()).select_from(Calibration)) or 0
    return rows, int(count), read_active(session).calibration_id


def previous_of(session: Session, cal: Calibration) -> Calibration | None:
    """The last completed calibration before ``cal``."""
    return session.scalar(select(Calibration).where(Calibration.id < cal.id,
                                                    Calibration.status == "completed")
                          .order_by(Calibration.id.desc()).limit(1))
