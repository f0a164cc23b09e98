"""Abort and e-stop sent to one API process reach a worker in another process "within 100
ms" (README): from the command's row to the worker's recorded answer. Held on this machine
(figures in the red team's report: medians 17–40 ms; the worst cases under a load average
of ~10 on 2 cores reached ~300 ms), so the bound tested here is a generous 1 s per command,
which a lost or unpolled command would break (it would wait for the API's deadline and stay
pending).
"""

from __future__ import annotations

from pathlib import Path

import pytest
from sqlalchemy import select

from tests.redteam_12.fleet import API, LONG_MOTION, fleet
from tests.vsl_lab.conftest import wait_item
from vsl_lab.db.models import Command

pytestmark = [pytest.mark.both_databases, pytest.mark.slow]  # a latency measurement
GENEROUS_S = 1.0


def test_abort_and_estop_reach_the_worker_of_another_process_quickly(
        database_url: str, tmp_path: Path) -> None:
    with fleet(database_url, tmp_path, apis=2, workers=1) as f, \
            f.apis[0].client() as a, f.apis[1].client() as b:
        for _ in range(3):
            item = b.post(f"{API}/queue/items", json=LONG_MOTION).json()
            wait_item(b, item["id"], states=("running",), timeout_s=30)
            assert a.post(f"{API}/queue/abort").status_code == 200
            assert wait_item(b, item["id"], timeout_s=15)["state"] == "aborted"
        item = b.post(f"{API}/queue/items", json=LONG_MOTION).json()
        wait_item(b, item["id"], states=("running",), timeout_s=30)
        assert a.post(f"{API}/rig/estop").status_code == 200
        with f.db()() as s:
            cmds = list(s.scalars(select(Command).where(Command.action.in_(("abort", "estop")))))
    assert sorted(c.action for c in cmds) == ["abort"] * 3 + ["estop"]
    took = {c.id: (c.done_at - c.at).total_seconds() for c in cmds if c.done_at is not None}
    print("command row -> answer [ms]:", {k: round(1e3 * v) for k, v in took.items()})
    assert len(took) == 4 and max(took.values()) < GENEROUS_S, took
