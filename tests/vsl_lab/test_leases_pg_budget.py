"""PostgreSQL's max_connections against the processes' pools, on the tests' real server
(max_connections = 300): a warning that says what to change once the pools could exceed it."""

from __future__ import annotations

import math

from sqlalchemy import text

from vsl_lab.db.engine import PG_MAX_OVERFLOW, PG_POOL_SIZE, make_engine
from vsl_lab.services import fleet


def test_the_budget_warns_once_the_pools_could_exceed_max_connections(postgres, caplog):
    name = postgres.create_database()
    engines = []
    try:
        first = make_engine(postgres.url(name))
        engines.append(first)
        assert fleet.connection_budget(first) is None  # one process fits easily
        with first.connect() as conn:
            limit = int(conn.execute(text("SHOW max_connections")).scalar_one())
            reserved = int(conn.execute(text("SHOW superuser_reserved_connections"))
                           .scalar_one())
        per_process = PG_POOL_SIZE + PG_MAX_OVERFLOW
        fits = (limit - reserved) // per_process  # processes that fit, other clients aside
        held = []
        for _ in range(fits):  # each engine is a process's pool, holding one connection
            engine = make_engine(postgres.url(name))
            engines.append(engine)
            held.append(engine.connect())
        warning = fleet.connection_budget(engines[-1])
        assert warning is not None
        assert f"PostgreSQL allows {limit} connections" in warning
        assert f"{fits + 1} VSL Lab process(es)" in warning
        assert "raise max_connections to at least" in warning and "PgBouncer" in warning
        caplog.set_level("WARNING", logger="vsl_lab.services.fleet")
        fleet.check_connection_budget(engines[-1])
        assert any("raise max_connections" in r.getMessage() for r in caplog.records)
        for conn in held[math.ceil(fits / 2):]:  # half of them end: it fits again
            conn.close()
        for engine in engines[math.ceil(fits / 2) + 1:]:
            engine.dispose()
        assert fleet.connection_budget(first) is None
        for conn in held[:math.ceil(fits / 2)]:
            conn.close()
    finally:
        for engine in engines:
            engine.dispose()
        postgres.drop_database(name)


def test_sqlite_has_no_budget(tmp_path):
    engine = make_engine(f"sqlite:///{tmp_path / 'lab.sqlite3'}")
    assert fleet.connection_budget(engine) is None
    engine.dispose()
