"""A claim already under way when the queue is paused (or e-stopped) — PostgreSQL.

``Worker.claim`` reads the pause flag at the start of its transaction, *then* waits for the
lock on the queue table (``queue.claim_next``: ``LOCK TABLE queue_items``). While it waits
(any other writer of the queue table: a submission, a cancel, a move, a recovery round; a
test transaction here, to make the window long and the race certain), the queue can be
paused — the pause's HTTP answer says "nothing new starts" — and the claim then goes on and
starts the head item anyway. The same claim survives an e-stop and a reset of the rig: the
e-stop's hold is checked before the transaction, and its abort finds no claim yet, so after a
confirmed e-stop and a reset (the queue still paused and held) the item **moves the rig**.

SQLite is not affected: ``BEGIN IMMEDIATE`` takes the write lock before the pause is read.

Fixed (session 4): ``Worker.claim`` reads the pause again from the database
(``queue.is_paused_now``) once ``claim_next`` holds the queue's lock, and checks the e-stop's
hold (and a lost rig lease) again after its claims are known to ``abort``; a claim that sees
either is rolled back. Left: a pause that commits in the few hundred microseconds between
that read and the claim's commit is answered just before the item is claimed (the pause does
not take the queue's lock: an e-stop pauses, and must not wait behind a long writer).
"""

from __future__ import annotations

import time
from pathlib import Path

import psycopg

from tests.redteam_12.fleet import API, LONG_MOTION, fleet, until
from vsl_lab.db.engine import libpq_url


def _blocked_claim(f, c, database_url: str):  # type: ignore[no-untyped-def]
    """Pause, queue one item, take the queue table's lock, resume: the worker's claim reads
    "not paused" and waits for the lock. Returns the item and the lock's connection."""
    assert c.post(f"{API}/queue/pause").status_code == 200
    item = c.post(f"{API}/queue/items", json=LONG_MOTION).json()
    conn = psycopg.connect(libpq_url(database_url))
    conn.execute('LOCK TABLE "queue_items" IN SHARE ROW EXCLUSIVE MODE')
    assert c.post(f"{API}/queue/resume").status_code == 200

    # (a connection of its own: inside a transaction pg_stat_activity is a frozen snapshot)
    with psycopg.connect(libpq_url(database_url), autocommit=True) as watch:
        def waiting() -> bool:
            row = watch.execute("SELECT count(*) FROM pg_stat_activity WHERE wait_event_type "
                                "= 'Lock' AND query ILIKE 'LOCK TABLE%queue_items%'").fetchone()
            return bool(row and row[0])

        until(waiting, 10.0, "the worker's claim waiting for the queue table")
    return item, conn


def test_a_claim_under_way_does_not_start_an_item_after_the_pause_answered(
        postgres, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    url = postgres.url(postgres.create_database())
    with fleet(url, tmp_path, workers=1) as f, f.apis[0].client() as c:
        item, conn = _blocked_claim(f, c, url)
        try:
            assert c.post(f"{API}/queue/pause").status_code == 200  # "nothing new starts"
        finally:
            conn.rollback()
            conn.close()
        time.sleep(1.0)
        assert c.get(f"{API}/queue/items/{item['id']}").json()["state"] == "queued"


def test_a_claim_under_way_does_not_move_the_rig_after_a_confirmed_estop_and_a_reset(
        postgres, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    url = postgres.url(postgres.create_database())
    with fleet(url, tmp_path, workers=1) as f, f.apis[0].client() as c:
        item, conn = _blocked_claim(f, c, url)
        try:
            r = c.post(f"{API}/rig/estop")
            assert r.status_code == 200, r.text  # confirmed: the queue is paused and held
            assert c.post(f"{API}/rig/reset").status_code == 200
            until(lambda: not c.get(f"{API}/rig").json()["estopped"], 5.0, "the reset")
        finally:
            conn.rollback()
            conn.close()
        time.sleep(1.0)
        state = c.get(f"{API}/queue/items/{item['id']}").json()["state"]
        assert state == "queued", f"item {item['id']} is {state} after the e-stop"
        assert c.get(f"{API}/queue").json()["paused"] is True


