"""A worker on a host whose clock is 30 s behind (PostgreSQL: workers on other hosts).

Found: leases were computed from each process's own clock, so a worker whose clock runs
behind by more than its lease wrote a lease that every other process read as already expired:
its items were recovered as ``interrupted`` within a second of their start, one after the
other, and the worker was not counted as live (``GET /rig``: "no worker is running"). The
README asked for clocks in sync (NTP), but one drifted host then ruined every run it took.
Fixed in ``services/leases.py``: on PostgreSQL every lease time is the database server's
clock (``now()``), so the hosts' clocks no longer matter for leases.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

from tests.redteam_12.fleet import API, fleet, until
from tests.vsl_lab.conftest import ROOT, ServerProcess, wait_item


class SkewedWorker(ServerProcess):
    """``vsl-lab worker --rig sim`` with its wall clock ``skew_s`` off."""

    def __init__(self, db: str, log_path: Path, skew_s: float) -> None:
        super().__init__(db, log_path, "worker", ("--rig", "sim"))
        self.env["VSL_TEST_CLOCK_SKEW_S"] = str(skew_s)

    def start(self, timeout_s: float = 60.0) -> None:
        log = self.log_path.open("ab")
        self.proc = subprocess.Popen([sys.executable, "-m", "tests.redteam_12.skewed_worker",
                                      "worker", *self.args], env=self.env, stdout=log,
                                     stderr=subprocess.STDOUT, cwd=ROOT)
        deadline = time.monotonic() + timeout_s
        while "VSL Lab worker " not in self.log_path.read_text():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(self.log_path.read_text()[-2000:])
            time.sleep(0.1)


def test_a_worker_whose_clock_is_behind_keeps_its_lease(
        postgres, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    url = postgres.url(postgres.create_database())
    with fleet(url, tmp_path, workers=0) as f, f.apis[0].client() as c:
        worker = SkewedWorker(url, tmp_path / "skewed.log", -30.0)
        f.workers.append(worker)
        worker.start()
        until(lambda: "1 worker(s)" in c.get(f"{API}/rig").json()["detail"], 10.0,
              "the skewed worker counted as live")
        item = c.post(f"{API}/queue/items", json={"kind": "motion", "realtime": True,
                                                  "settle_s": 2.0}).json()
        ended = wait_item(c, item["id"], timeout_s=60)
        assert ended["state"] == "completed", ended
