"""A claim renews the claimer's lease in its own transaction (found in CI: a worker whose
first heartbeat came later than its lease, on a loaded machine, claimed an item that another
process recovered at once as a dead worker's — "recovered by another process (before it
started)"). Driven in one process on a real database, the recovery as another process runs it.
"""

from __future__ import annotations

from collections.abc import Iterator
from datetime import timedelta

import pytest
from sqlalchemy import update
from sqlalchemy.orm import Session, sessionmaker

from vsl_lab.db.engine import make_engine, make_sessionmaker
from vsl_lab.db.migrate import upgrade
from vsl_lab.db.models import WorkerLease
from vsl_lab.rig.simulated import SimulatedRig
from vsl_lab.services import leases, queue
from vsl_lab.services.artifacts import SeriesStore
from vsl_lab.services.events import EventBus
from vsl_lab.services.recovery import recover_interrupted
from vsl_lab.services.worker import Worker
from vsl_lab.specs import ImpactSpec

pytestmark = [pytest.mark.both_databases, pytest.mark.safety]


@pytest.fixture
def factory(database_url: str) -> Iterator[sessionmaker[Session]]:
    upgrade(database_url)
    engine = make_engine(database_url)
    yield make_sessionmaker(engine)
    engine.dispose()


def _worker(factory: sessionmaker[Session], tmp_path) -> Worker:
    w = Worker(factory, SimulatedRig(), EventBus(factory), store=SeriesStore(str(tmp_path)))
    w.register()  # no threads: no heartbeat but the test's
    return w


def _expire(factory: sessionmaker[Session], worker_id: str) -> None:
    """As if its heartbeats had stopped a lease ago (a starved or slow-starting process)."""
    with factory.begin() as session:
        now = leases.db_now(session)
        session.execute(update(WorkerLease).where(WorkerLease.id == worker_id).values(
            heartbeat_at=now - timedelta(seconds=60), lease_expires_at=now - timedelta(seconds=1)))


def test_an_item_claimed_by_a_worker_whose_lease_had_lapsed_is_not_recovered(factory, tmp_path):
    (item,) = queue.submit(factory, EventBus(factory), [ImpactSpec(seed=1)], "test",
                           SimulatedRig().limits, 0.01)
    w = _worker(factory, tmp_path)
    assert w.worker_id is not None
    _expire(factory, w.worker_id)
    assert [c.item_id for c in w.claim()] == [item.id]
    assert recover_interrupted(factory) == 0  # another process's housekeeping round
    with factory() as session:
        got = queue.get(session, item.id)
        assert got.state == "running" and got.worker_id == w.worker_id


def test_a_retired_worker_claims_nothing(factory, tmp_path):
    (item,) = queue.submit(factory, EventBus(factory), [ImpactSpec(seed=1)], "test",
                           SimulatedRig().limits, 0.01)
    w = _worker(factory, tmp_path)
    assert w.worker_id is not None
    leases.retire(factory, w.worker_id)
    assert w.claim() == []
    with factory() as session:
        assert queue.get(session, item.id).state == "queued"
