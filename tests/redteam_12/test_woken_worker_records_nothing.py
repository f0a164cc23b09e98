"""A worker hung (SIGSTOP) past its lease wakes up after its item was recovered as
``interrupted``: the README says it "finds its item taken, stops the arm and records nothing
over it".

Found: it does stop, and the item's state is not overwritten, but its run sink goes on
storing the samples of the arm's motion after the recovery (the rest of the interrupted block,
then the jerk-limited stop) and counts them: the ``interrupted`` run's ``n_samples`` grows
after it was recovered, and its series is sealed with them — samples the recovery's record
("samples up to then are kept") does not cover.

Fixed (session 4, ``services/run_sink.py``): the sink counts its stored samples only while
the run is ``running`` (a conditional UPDATE); when no row changes, the run is disowned: the
chunk just written is removed and nothing more is stored, counted or sealed. Checked again
before the seal.
"""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest

from tests.redteam_12.fleet import API, LONG_MOTION, fleet, hang, until
from tests.vsl_lab.conftest import wait_item

pytestmark = pytest.mark.both_databases(slow_postgresql=True)


def test_a_woken_worker_adds_no_samples_to_its_recovered_run(
        database_url: str, tmp_path: Path) -> None:
    with fleet(database_url, tmp_path, workers=1, env={"VSL_LAB_WORKER_LEASE_S": "2"}) as f, \
            f.apis[0].client() as c:
        item = c.post(f"{API}/queue/items", json=LONG_MOTION).json()
        wait_item(c, item["id"], states=("running",), timeout_s=30)
        run_id = c.get(f"{API}/queue/items/{item['id']}").json()["run_id"]
        until(lambda: c.get(f"{API}/runs/{run_id}").json()["n_samples"] > 0, 30.0,
              "the first stored samples")
        worker = f.workers[0]
        hang(worker, database_url)
        try:
            until(lambda: c.get(f"{API}/runs/{run_id}").json()["status"] == "interrupted",
                  15.0, "the recovery")
            kept = c.get(f"{API}/runs/{run_id}").json()["n_samples"]
        finally:
            os.kill(worker.pid, signal.SIGCONT)
        until(lambda: "recovered by another process" in worker.log_path.read_text(), 10.0,
              "the woken worker noticing")
        time.sleep(2.0)  # its jerk-limited stop and the sink's last chunk
        run = c.get(f"{API}/runs/{run_id}").json()
        assert run["status"] == "interrupted"
        assert run["n_samples"] == kept, f"{run['n_samples'] - kept} samples added after it"
