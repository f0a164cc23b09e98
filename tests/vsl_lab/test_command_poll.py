"""The control thread's poll for commands (``leases.any_pending``, 50 times a second in every
worker) finds exactly what the ORM's :func:`leases.pending` loads: a worker told to e-stop
must never be told "nothing for you" by the cheap question."""

from __future__ import annotations

import random
from collections.abc import Iterator

import pytest
from sqlalchemy.orm import Session, sessionmaker

from vsl_lab.db.engine import make_engine, make_sessionmaker
from vsl_lab.db.migrate import upgrade
from vsl_lab.db.models import Base
from vsl_lab.services import leases
from vsl_lab.services.leases import CommandAction

pytestmark = [pytest.mark.both_databases, pytest.mark.safety]
WORKERS = ("w-1", "w-2", "w-3")


@pytest.fixture
def factory(database_url: str) -> Iterator[sessionmaker[Session]]:
    upgrade(database_url)
    engine = make_engine(database_url)
    yield make_sessionmaker(engine)
    engine.dispose()


def _agrees(factory: sessionmaker[Session]) -> list[bool]:
    found = []
    for w in (*WORKERS, "w-never-sent"):
        with factory() as session:
            expected = bool(leases.pending(session, w))
        assert leases.any_pending(factory, w) is expected, w
        found.append(expected)
    return found


def test_the_poll_finds_a_pending_command_exactly_when_the_orm_does(factory) -> None:
    rng = random.Random(22)
    assert _agrees(factory) == [False] * 4
    seen_both = set()
    for _ in range(40):  # send, answer and send again, in a seeded order
        if rng.random() < 0.6:
            to = rng.sample(WORKERS, rng.randint(1, len(WORKERS)))
            leases.send(factory, rng.choice(list(CommandAction)), to, "alice")
        else:
            with factory() as session:
                open_ = [c for w in WORKERS for c in leases.pending(session, w)]
            if open_:
                leases.complete(factory, rng.choice(open_).id, {"confirmed": True})
        found = _agrees(factory)
        assert found[-1] is False  # a worker nobody sent anything has nothing pending
        seen_both.update(found[:-1])
    assert seen_both == {False, True}  # both answers were asked for


def test_a_factory_that_binds_per_table_asks_through_the_orm(factory) -> None:
    """A sessionmaker with ``binds=`` (no single ``bind``) still gets an answer, the ORM's."""
    per_table = sessionmaker(binds={Base: factory.kw["bind"]})
    assert per_table.kw.get("bind") is None
    assert leases.any_pending(per_table, "w-1") is False
    leases.send(factory, CommandAction.ESTOP, ["w-1"], "alice")
    assert leases.any_pending(per_table, "w-1") is True
    assert leases.any_pending(per_table, "w-2") is False
