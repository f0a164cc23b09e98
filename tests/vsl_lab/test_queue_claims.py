"""Claims through the worker's public surface, on a real database (SQLite file, PostgreSQL):
a claim touches only the claimed rows, positions read 1..N after claims, and an abort that
arrives between an item's claim and its start — or while another item is claimed — is obeyed.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
from sqlalchemy import event, select
from sqlalchemy.orm import Session, sessionmaker

from vsl_lab.db.engine import make_engine, make_sessionmaker
from vsl_lab.db.migrate import upgrade
from vsl_lab.db.models import QueueItem, Run
from vsl_lab.rig.simulated import SimulatedRig
from vsl_lab.services import leases, queue
from vsl_lab.services.artifacts import SeriesStore
from vsl_lab.services.events import EventBus
from vsl_lab.services.worker import Worker
from vsl_lab.specs import ImpactSpec

pytestmark = pytest.mark.both_databases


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


def _submit(factory: sessionmaker[Session], n: int, **spec: Any) -> list[int]:
    specs = [ImpactSpec(seed=s, **spec) for s in range(n)]
    items = queue.submit(factory, EventBus(factory), specs, "test",  # type: ignore[arg-type]
                         SimulatedRig().limits, 0.01, batch=True)
    return [it.id for it in items]


def _worker(factory: sessionmaker[Session], store: SeriesStore) -> Worker:
    w = Worker(factory, SimulatedRig(), EventBus(factory), store=store)
    w.register()  # known to the database, no threads: the test drives it
    return w


def _places(factory: sessionmaker[Session]) -> list[tuple[int, int | None]]:
    with factory() as session:
        k = queue.offset(session)
        return [(it.id, queue.place(it, k)) for it in queue.active(session)
                if it.state == "queued"]


def test_a_claim_writes_only_the_claimed_rows_and_places_stay_one_to_n(factory):
    ids = _submit(factory, 30)
    engine = factory.kw["bind"]
    updates: list[tuple[str, int]] = []

    def count(conn, cursor, statement, parameters, context, executemany):
        if statement.lstrip().upper().startswith("UPDATE QUEUE_ITEMS"):
            updates.append((statement, cursor.rowcount))

    event.listen(engine, "after_cursor_execute", count)
    try:
        with factory.begin() as session:
            claimed = queue.claim_next(session, "w-test", 3)
    finally:
        event.remove(engine, "after_cursor_execute", count)
    assert [it.id for it in claimed] == ids[:3]
    # one UPDATE of exactly the three claimed rows: the other 27 are not rewritten
    assert [rows for _, rows in updates] == [3]
    assert _places(factory) == [(i, p) for p, i in enumerate(ids[3:], start=1)]
    with factory() as session:  # a cancel or a move renumbers; places are unchanged
        assert {it.state for it in session.scalars(
            select(QueueItem).where(QueueItem.id.in_(ids[:3])))} == {"running"}
    queue.move(factory, EventBus(factory), ids[-1], 2, "test")
    want = [ids[3], ids[-1], *ids[4:-1]]
    assert _places(factory) == [(i, p) for p, i in enumerate(want, start=1)]
    with factory.begin() as session:
        assert [it.id for it in queue.claim_next(session, "w-test")] == [ids[3]]
    assert [i for i, _ in _places(factory)] == want[1:]
    assert [p for _, p in _places(factory)] == list(range(1, len(want)))


def test_claims_in_turn_take_every_item_once_in_order(factory):
    ids = _submit(factory, 12)
    taken: list[int] = []
    for n in (1, 4, 2, 4, 3):
        with factory.begin() as session:
            taken += [it.id for it in queue.claim_next(session, f"w{n}", n)]
    assert taken == ids  # the last claim asked for 3 and got the 1 left
    with factory() as session:
        assert queue.offset(session) == 0 and queue.active(session)[-1].state == "running"


def test_an_abort_between_claim_and_start_is_obeyed_before_the_rig_moves(factory, store):
    item_id = _submit(factory, 1)[0]
    w = _worker(factory, store)
    (claim,) = w.claim()
    assert claim.item_id == item_id and not claim.aborted
    # the abort comes through the database, as from another API process
    assert w.worker_id is not None
    leases.send(factory, "abort", [w.worker_id], "alice", item_id=item_id,
                reason="aborted by alice")
    w.obey_commands()
    assert claim.aborted
    w.execute(claim)
    with factory() as session:
        item = session.get(QueueItem, item_id)
        run = session.get(Run, claim.run_id)
        assert item is not None and run is not None
        assert item.state == "aborted" and run.status == "aborted"
        assert item.error == "aborted by alice (before it started)"
        assert run.n_samples == 0  # the rig never ran
    assert w.claims == []


def test_an_abort_is_not_lost_when_the_worker_claims_another_item(factory, store):
    first, second = _submit(factory, 2)
    w = _worker(factory, store)
    (a,) = w.claim()
    assert w.abort("aborted by bob", item_id=first)
    (b,) = w.claim()  # the old worker cleared its one abort flag here
    assert (a.item_id, b.item_id) == (first, second)
    assert a.aborted and not b.aborted
    assert sorted(c.item_id for c in w.claims) == [first, second]
    w.execute(b)
    w.execute(a)
    with factory() as session:
        states = {i: session.get(QueueItem, i).state for i in (first, second)}  # type: ignore[union-attr]
    assert states == {first: "aborted", second: "completed"}


def test_an_abort_for_an_item_the_worker_does_not_hold_is_refused(factory, store):
    _submit(factory, 1)
    w = _worker(factory, store)
    assert w.abort("nothing") is False
    (claim,) = w.claim()
    assert w.abort("not that one", item_id=claim.item_id + 1) is False
    assert not claim.aborted
    w.execute(claim)
    assert w.abort("after the end", item_id=claim.item_id) is False


def test_items_ended_without_their_worker_are_told_to_the_listeners(factory, store):
    """Cancel, clear and the recovery of a dead worker's item call the ``on_items_ended``
    listeners inside their transaction, with each item's final state."""
    from vsl_lab.services.recovery import recover_interrupted

    seen: list[tuple[int, str, bool]] = []

    def listener(session: Session, items: list[QueueItem]) -> None:
        seen.extend((it.id, it.state, session.in_transaction()) for it in items)

    queue.on_items_ended(listener)
    try:
        ids = _submit(factory, 4)
        queue.cancel(factory, EventBus(factory), ids[0], "test")
        w = _worker(factory, store)
        (claim,) = w.claim()  # ids[1] runs; its worker then vanishes without a trace
        assert claim.item_id == ids[1]
        leases.retire(factory, w.worker_id)  # type: ignore[arg-type]
        assert recover_interrupted(factory) == 1
        assert queue.clear(factory, EventBus(factory), "test") == 2
    finally:
        queue._ENDED.remove(listener)
    assert seen == [(ids[0], "cancelled", True), (ids[1], "interrupted", True),
                    (ids[2], "cancelled", True), (ids[3], "cancelled", True)]
