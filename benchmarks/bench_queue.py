"""Benchmark of claiming from a long queue: the cost of one claim transaction (a worker taking
the head of the queue and creating nothing else) at several queue lengths, as claimed now
(only the claimed rows are written) and as before (every queued row's position shifted down
by one in the same transaction), on a real SQLite file. Prints medians.

Run:  python benchmarks/bench_queue.py [--lengths 100,2000,20000] [--claims 200]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from sqlalchemy import update

from vsl_lab.db.engine import make_engine, make_sessionmaker
from vsl_lab.db.migrate import upgrade
from vsl_lab.db.models import QueueItem
from vsl_lab.services import queue


def _fill(factory, n: int) -> None:  # type: ignore[no-untyped-def]
    with factory.begin() as session:
        session.add_all(QueueItem(position=i + 1, state="queued", kind="impact",
                                  spec={"kind": "impact", "seed": i}, submitted_by="bench")
                        for i in range(n))


def _claim_ms(factory, claims: int, renumber: bool) -> float:  # type: ignore[no-untyped-def]
    walls = []
    for _ in range(claims):
        t0 = time.perf_counter()
        with factory.begin() as session:
            assert len(queue.claim_next(session, "bench")) == 1
            if renumber:  # what claim_next did before: close up the queue's positions
                session.execute(update(QueueItem).where(QueueItem.state == "queued")
                                .values(position=QueueItem.position - 1)
                                .execution_options(synchronize_session=False))
        walls.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(walls)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lengths", default="100,2000,20000")
    ap.add_argument("--claims", type=int, default=200)
    args = ap.parse_args()
    print(f"one claim transaction, median of {args.claims} (SQLite file, WAL)")
    print(f"  {'queued items':>12s} {'now':>10s} {'renumbering':>12s}")
    for n in (int(x) for x in args.lengths.split(",")):
        row = []
        for renumber in (False, True):
            with tempfile.TemporaryDirectory() as d:
                url = f"sqlite:///{Path(d) / 'q.sqlite3'}"
                upgrade(url)
                engine = make_engine(url)
                factory = make_sessionmaker(engine)
                _fill(factory, n + args.claims)
                row.append(_claim_ms(factory, args.claims, renumber))
                engine.dispose()
        print(f"  {n:12d} {row[0]:8.2f} ms {row[1]:10.2f} ms")


if __name__ == "__main__":
    main()
