"""Kill the server hard at random points of runs, in a seeded loop; nothing is lost or altered.

The default run does a few kills; ``-m slow`` (and benchmarks/kill_loop.py) does many.
"""

from __future__ import annotations

import random
import sqlite3
import time

import numpy as np
import pytest
from pydantic import TypeAdapter

from tests.vsl_lab.conftest import ServerProcess, wait_item
from vsl import MotionExperiment, simulate_impact, simulate_motion
from vsl_lab.specs import ExperimentSpec, to_core

API = "/api/v1"


def _finished_runs(c) -> dict[int, dict]:
    runs = c.get(f"{API}/runs", params={"filter": "status != 'running'", "limit": 1000}).json()
    return {r["id"]: r for r in runs["items"]}


def _assert_a_prefix_of_the_simulation(c, run: dict) -> None:
    """What was stored before the kill is exactly the first samples of the same run simulated
    in one call (the simulated rig is deterministic, and chunking changes no bit)."""
    n = run["n_samples"]
    if n == 0 and not run["channels"]:  # killed before its first sample (an impact computes
        assert c.get(f"{API}/runs/{run['id']}/series").json()["t_s"] == []  # its record first)
        return
    got = c.get(f"{API}/runs/{run['id']}/series",
                params={"channels": "q1_rad", "decimate": 1}).json()
    assert len(got["t_s"]) == n
    spec = TypeAdapter(ExperimentSpec).validate_python(run["spec"])
    exp = to_core(spec)
    ref = simulate_motion(exp) if isinstance(exp, MotionExperiment) else simulate_impact(exp)
    assert n <= ref.data.shape[0]
    np.testing.assert_array_equal(np.asarray(got["channels"]["q1_rad"], dtype=np.float32),
                                  ref.q1_rad[:n])


def kill_loop(tmp_path, kills: int, seed: int) -> int:
    rng = random.Random(seed)
    db = tmp_path / "lab.sqlite3"
    srv = ServerProcess(db, tmp_path / "server.log")
    srv.start()
    survived = 0
    try:
        with srv.client() as c:
            c.post(f"{API}/queue/pause")
            c.post(f"{API}/queue/batch", json={"items": [
                {"kind": "motion", "realtime": True, "seed": i} if i % 3 else
                {"kind": "impact", "realtime": True, "seed": i} for i in range(kills + 3)]})
        for _ in range(kills):
            with srv.client() as c:
                before = _finished_runs(c)
                queued = [it["id"] for it in c.get(f"{API}/queue/items").json()["items"]]
                c.post(f"{API}/queue/resume")
                running = wait_item(c, queued[0], states=("running", "completed"))
                c.post(f"{API}/queue/pause")
                time.sleep(rng.uniform(0.05, 1.5))
            srv.kill()
            srv.start()
            with srv.client() as c:
                after = _finished_runs(c)
                for run_id, run in before.items():  # no finished run is missing or altered
                    assert after[run_id] == run
                item = c.get(f"{API}/queue/items/{running['id']}").json()
                assert item["state"] in ("interrupted", "completed")
                run = c.get(f"{API}/runs/{item['run_id']}").json()
                series = c.get(f"{API}/runs/{run['id']}/series", params={"decimate": 1000000})
                assert series.status_code == 200
                if item["state"] == "interrupted":
                    assert run["status"] == "interrupted"
                _assert_a_prefix_of_the_simulation(c, run)
                remaining = [it["id"] for it in c.get(f"{API}/queue/items").json()["items"]]
                assert remaining == queued[1:]  # the queue's order is unchanged
                assert c.get(f"{API}/queue").json()["paused"] is True
            con = sqlite3.connect(db)
            try:
                assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
            finally:
                con.close()
            survived += 1
    finally:
        srv.stop()
    return survived


def test_a_few_hard_kills(tmp_path):
    assert kill_loop(tmp_path, kills=4, seed=1) == 4


@pytest.mark.slow
def test_many_hard_kills(tmp_path):
    assert kill_loop(tmp_path, kills=30, seed=2) == 30
