"""The campaign driver: each round, for every live campaign, tell the trials that ended, then
ask for new ones up to ``parallel`` in flight, gate each through the interlock, and queue the
accepted ones as ordinary items.

Exact across restarts and processes: a process drives a campaign only while it holds the
campaign's lease (a conditional write); a trial row is written in the same transaction that
queues its items (or, refused, alone), and its number is unique per campaign, so a proposal is
queued once or not at all; proposals are replayed from the stored trials
(:mod:`.optimiser`), so nothing held in memory is lost when a process stops.
"""

from __future__ import annotations

import logging
import os
import socket
from collections.abc import Callable
from dataclasses import dataclass
from datetime import timedelta
from typing import Any

from sqlalchemy import func, or_, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, sessionmaker

from vsl_lab.db.models import Campaign, CampaignTrial, QueueItem, utcnow
from vsl_lab.errors import Invalid
from vsl_lab.rig.base import RigLimits
from vsl_lab.services import queue
from vsl_lab.services.campaigns.optimiser import propose
from vsl_lab.services.campaigns.proposals import PAIRED_PREFIX, specs_for
from vsl_lab.services.campaigns.reconcile import reconcile
from vsl_lab.services.campaigns.spec import CampaignSpec
from vsl_lab.services.events import EventBus
from vsl_lab.services.validation import ActiveModel, RunBounds, check_specs
from vsl_lab.specs import ImpactSpec, MotionSpec

log = logging.getLogger("vsl_lab.campaigns")
LEASE_S = 30.0
"""How long a process drives a campaign after its last round before another may [s]."""


@dataclass(frozen=True)
class Gate:
    """What every proposal is checked against: the interlock of any submitted item."""

    limits: RigLimits
    hic_max: float
    bounds: RunBounds
    model: Callable[[], ActiveModel]

    def refusal(self, specs: list[MotionSpec | ImpactSpec]) -> tuple[str, str] | None:
        """(field, message) if the lab would refuse ``specs``; the paired impact's fields
        are named ``paired.<field>``."""
        try:
            check_specs(specs, self.limits, self.hic_max, batch=True, bounds=self.bounds,
                        model=self.model())
        except Invalid as exc:
            path = str(exc.errors[0]["path"]) if exc.errors else ""
            index, _, field = path.removeprefix("items.").partition(".")
            return (PAIRED_PREFIX + field if index == "1" else field or path), exc.message
        return None


class _Stopped(Exception):
    """The campaign left ``running`` while a proposal was prepared: nothing is queued."""


def owner_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"[:96]


class CampaignDriver:
    """Drives the live campaigns of a lab; :meth:`round` is called by its housekeeping."""

    def __init__(self, factory: sessionmaker[Session], bus: EventBus, gate: Gate,
                 notify: Callable[[], None] = lambda: None, owner: str | None = None,
                 lease_s: float = LEASE_S) -> None:
        self.factory, self.bus, self.gate, self.notify = factory, bus, gate, notify
        self.owner = owner or owner_name()
        self.lease_s = lease_s

    def round(self) -> None:
        """One step of every campaign that is running, or still has trials in flight."""
        with self.factory() as session:
            ids = list(session.scalars(select(Campaign.id).where(or_(
                Campaign.state.in_(("running", "paused")),
                Campaign.id.in_(select(CampaignTrial.campaign_id)
                                .where(CampaignTrial.state == "running"))))
                .order_by(Campaign.id)))
        for campaign_id in ids:
            try:
                self.step(campaign_id)
            except Exception:  # one campaign's trouble must not stop the others
                log.exception("campaign %s: round failed", campaign_id)

    def _take(self, campaign_id: int) -> bool:
        now = utcnow()
        with self.factory.begin() as session:
            taken = session.execute(
                update(Campaign).where(Campaign.id == campaign_id, or_(
                    Campaign.driver.is_(None), Campaign.driver == self.owner,
                    Campaign.driver_until < now))
                .values(driver=self.owner, driver_until=now + timedelta(seconds=self.lease_s))
                .execution_options(synchronize_session=False))
            return bool(taken.rowcount)  # type: ignore[attr-defined]

    def step(self, campaign_id: int) -> None:
        """Reconcile, propose up to the budget and ``parallel``, then complete if done."""
        if not self._take(campaign_id):
            return
        with self.factory() as session:
            campaign = session.get(Campaign, campaign_id)
            if campaign is None:
                return
            spec, state, actor = (CampaignSpec.model_validate(campaign.spec), campaign.state,
                                  campaign.created_by)
        changed = reconcile(self.factory, campaign_id, spec)
        if state == "running":
            changed += self._propose(campaign_id, spec, actor)
            changed += self._complete_if_done(campaign_id, spec)
        if changed:
            self.bus.publish("campaign", {"campaign_id": campaign_id})

    # -- proposals ---------------------------------------------------------------------
    def _propose(self, campaign_id: int, spec: CampaignSpec, actor: str) -> int:
        made = 0
        while True:
            with self.factory() as session:
                trials = list(session.scalars(select(CampaignTrial).where(
                    CampaignTrial.campaign_id == campaign_id)))
                session.expunge_all()
            in_flight = sum(t.state == "running" for t in trials)
            if in_flight >= spec.parallel:
                return made
            retry = _retry_due(spec, trials)
            if retry is None and sum(t.retry_of is None for t in trials) >= spec.n_trials:
                return made
            number = max((t.number for t in trials), default=-1) + 1
            params = (dict(retry.params) if retry is not None
                      else propose(spec, trials, number))
            root = None if retry is None else (retry.retry_of if retry.retry_of is not None
                                               else retry.number)
            try:
                self._submit(campaign_id, spec, actor, number, params, root)
            except (_Stopped, IntegrityError):  # paused, or another driver took the number
                return made
            made += 1

    def _submit(self, campaign_id: int, spec: CampaignSpec, actor: str, number: int,
                params: dict[str, Any], retry_of: int | None) -> None:
        trial = CampaignTrial(campaign_id=campaign_id, number=number, params=params,
                              retry_of=retry_of, item_ids=[], run_ids=[])
        try:
            specs = specs_for(spec, params)
            refused = self.gate.refusal(specs)
        except Invalid as exc:
            refused = (str(exc.errors[0]["path"]) if exc.errors else "", exc.message)
        if refused is not None:
            trial.state, trial.finished_at = "infeasible", utcnow()
            trial.refused_field, trial.refused_message = refused
            with self.factory.begin() as session:
                _still_running(session, campaign_id)
                session.add(trial)
            return
        trial.state = "running"

        def record(session: Session, items: list[QueueItem]) -> None:
            _still_running(session, campaign_id)
            for item in items:
                item.campaign_id = campaign_id
            trial.item_ids = [item.id for item in items]
            session.add(trial)

        queue.append(self.factory, self.bus, specs, actor, None, "campaign_trial",
                     {"campaign_id": campaign_id, "trial": number}, also=record)
        self.notify()

    def _complete_if_done(self, campaign_id: int, spec: CampaignSpec) -> int:
        with self.factory.begin() as session:
            campaign = session.get(Campaign, campaign_id)
            trials = list(session.scalars(select(CampaignTrial).where(
                CampaignTrial.campaign_id == campaign_id)))
            if (campaign is None or campaign.state != "running"
                    or any(t.state == "running" for t in trials)
                    or _retry_due(spec, trials) is not None
                    or sum(t.retry_of is None for t in trials) < spec.n_trials):
                return 0
            campaign.state, campaign.finished_at = "completed", utcnow()
            return 1


def _still_running(session: Session, campaign_id: int) -> None:
    state = session.scalar(select(Campaign.state).where(Campaign.id == campaign_id))
    if state != "running":
        raise _Stopped


def _retry_due(spec: CampaignSpec, trials: list[CampaignTrial]) -> CampaignTrial | None:
    """The latest failed attempt of a proposal that may be run again (None: none)."""
    attempts: dict[int, list[CampaignTrial]] = {}
    for t in sorted(trials, key=lambda t: t.number):
        attempts.setdefault(t.retry_of if t.retry_of is not None else t.number, []).append(t)
    for chain in attempts.values():
        last = chain[-1]
        if last.state == "failed" and len(chain) <= spec.max_retries:
            return last
    return None


def count_trials(session: Session, campaign_id: int) -> int:
    """The proposals made so far (retries not counted)."""
    return int(session.scalar(select(func.count()).select_from(CampaignTrial).where(
        CampaignTrial.campaign_id == campaign_id, CampaignTrial.retry_of.is_(None))) or 0)
