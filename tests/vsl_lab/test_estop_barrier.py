"""No claim while an e-stop is in flight (issue 19, finding 7), in one process on a real
database (SQLite file, PostgreSQL): workers driven through their public surface, the e-stop
through ``fleet.estop_workers``, the barrier through ``services.estop_barrier``.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from vsl_lab.db.engine import make_engine, make_sessionmaker
from vsl_lab.db.migrate import upgrade
from vsl_lab.db.models import Command
from vsl_lab.rig.simulated import SimulatedRig
from vsl_lab.services import estop_barrier, fleet, leases, queue
from vsl_lab.services.artifacts import SeriesStore
from vsl_lab.services.events import EventBus
from vsl_lab.services.leases import CommandAction
from vsl_lab.services.worker import Worker
from vsl_lab.specs import ImpactSpec

pytestmark = [pytest.mark.both_databases, pytest.mark.safety]


@pytest.fixture
def factory(database_url: str, tmp_path) -> Iterator[sessionmaker[Session]]:
    upgrade(database_url)
    engine = make_engine(database_url)
    made = make_sessionmaker(engine)
    yield made
    engine.dispose()


@pytest.fixture
def store(tmp_path) -> SeriesStore:
    """Where the workers of a test store their runs' series (passed to each)."""
    return SeriesStore(str(tmp_path / "series"))


def _submit(factory: sessionmaker[Session]) -> int:
    (item,) = queue.submit(factory, EventBus(factory), [ImpactSpec(seed=1)], "test",
                           SimulatedRig().limits, 0.01)
    return item.id


def _worker(factory: sessionmaker[Session], store: SeriesStore) -> Worker:
    w = Worker(factory, SimulatedRig(), EventBus(factory), store=store)
    w.register()  # known to the database, no threads: the test drives it (it never answers)
    return w


def _state(factory: sessionmaker[Session], item_id: int) -> str:
    with factory() as session:
        return queue.get(session, item_id).state


def _until(predicate: Any, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, f"{what} did not happen within {timeout_s} s"
        time.sleep(0.01)


def _sent_to(factory: sessionmaker[Session], worker_id: str) -> bool:
    with factory() as session:
        return session.scalar(select(Command.id).where(Command.worker_id == worker_id)) \
            is not None


def test_a_worker_registered_while_an_estop_waits_claims_nothing(factory, store):
    item_id = _submit(factory)
    silent = _worker(factory, store)  # the e-stop waits for its answer, which never comes
    answer: list[tuple[str, Any]] = []
    presser = threading.Thread(target=lambda: answer.extend(
        fleet.estop_workers(factory, "alice", timeout_s=5.0)))
    presser.start()
    try:
        assert silent.worker_id is not None
        _until(lambda: _sent_to(factory, silent.worker_id), 10.0, "the e-stop's command")
        late = _worker(factory, store)  # registers while the e-stop waits
        assert late.claim() == []
        assert _state(factory, item_id) == "queued"
    finally:
        presser.join(30)
    ((_who, result),) = answer
    assert not result.confirmed and "did not answer" in result.detail
    assert late.claim() == []  # and after the answer: the queue stays paused
    with factory() as session:
        assert queue.is_paused(session)


def test_no_claim_while_an_estop_is_in_flight_even_once_resumed(factory, store):
    item_id = _submit(factory)
    w = _worker(factory, store)
    with factory.begin() as session:
        estop_barrier.pause_for_estop(session, "alice", "press-1", in_flight_s=60.0)
    queue.set_paused(factory, EventBus(factory), False, "bob")  # resumed at once
    assert w.claim() == []
    assert _state(factory, item_id) == "queued"
    # another e-stop's answer does not end this one's flight
    estop_barrier.estop_answered(factory, EventBus(factory), "carol", "press-2")
    queue.set_paused(factory, EventBus(factory), False, "bob")
    assert w.claim() == []
    # its own answer does: the queue paused until resumed, then the item is claimed
    estop_barrier.estop_answered(factory, EventBus(factory), "alice", "press-1")
    assert w.claim() == []
    queue.set_paused(factory, EventBus(factory), False, "bob")
    assert [c.item_id for c in w.claim()] == [item_id]


def test_an_estop_that_never_answered_bars_claims_only_until_its_deadline(factory, store):
    item_id = _submit(factory)
    w = _worker(factory, store)
    with factory.begin() as session:  # its process died before the answer: deadline passed
        estop_barrier.pause_for_estop(session, "alice", "press-1", in_flight_s=0.0)
    assert w.claim() == []  # paused
    queue.set_paused(factory, EventBus(factory), False, "bob")
    assert [c.item_id for c in w.claim()] == [item_id]


def test_a_worker_with_an_estop_to_obey_claims_nothing(factory, store):
    """An operator resumed after a 503; the hung worker wakes: its loop must not claim before
    its control thread obeyed the e-stop waiting for it."""
    item_id = _submit(factory)
    woken, other = _worker(factory, store), _worker(factory, store)
    assert woken.worker_id is not None
    leases.send(factory, CommandAction.ESTOP, [woken.worker_id], "alice")
    assert woken.claim() == []
    assert [c.item_id for c in other.claim()] == [item_id]
    woken.obey_commands()
    assert woken.held is not None


def test_commands_are_validated_where_written_and_where_read(factory, store):
    w = _worker(factory, store)
    assert w.worker_id is not None
    with pytest.raises(ValueError, match="explode"):
        leases.send(factory, "explode", [w.worker_id], "alice")  # type: ignore[arg-type]
    with factory.begin() as session:  # a row from elsewhere (an older or newer version)
        session.add(Command(action="explode", worker_id=w.worker_id, actor="x",
                            state="pending", result={}))
    w.obey_commands()
    with factory() as session:
        cmd = session.scalar(select(Command).where(Command.worker_id == w.worker_id))
        assert cmd is not None and cmd.state == "done"
        assert cmd.result == {"detail": "unknown command 'explode'"}
    assert w.held is None
