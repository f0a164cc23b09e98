"""A real server process on a free port: persistence across restarts, crash recovery, shutdown."""

import signal
import time

import pytest

from tests.vsl_lab.conftest import wait_item

API = "/api/v1"
pytestmark = pytest.mark.both_databases


def test_runs_survive_a_restart(server):
    with server.client() as c:
        item = c.post(f"{API}/queue/items", json={"kind": "impact", "covering": "foam"}).json()
        done = wait_item(c, item["id"])
        run_before = c.get(f"{API}/runs/{done['run_id']}").json()
        series_before = c.get(f"{API}/runs/{done['run_id']}/series",
                              params={"format": "npz"}).content
    server.stop()
    server.start()
    with server.client() as c:
        assert c.get(f"{API}/runs/{done['run_id']}").json() == run_before
        assert c.get(f"{API}/runs/{done['run_id']}/series",
                     params={"format": "npz"}).content == series_before
        assert c.get(f"{API}/queue/items/{item['id']}").json()["state"] == "completed"


def test_a_hard_kill_mid_run_leaves_it_interrupted_with_its_samples(server):
    with server.client() as c:
        running = c.post(f"{API}/queue/items", json={"kind": "motion", "realtime": True}).json()
        # paused only once the worker holds it (a pause before its claim would keep it queued)
        wait_item(c, running["id"], states=("running",))
        c.post(f"{API}/queue/pause")  # the running item finishes; the rest wait
        queued = [c.post(f"{API}/queue/items", json={"kind": "impact", "seed": s}).json()["id"]
                  for s in range(3)]
        time.sleep(1.5)
    server.kill()
    server.start()
    with server.client() as c:
        item = c.get(f"{API}/queue/items/{running['id']}").json()
        assert item["state"] == "interrupted"
        run = c.get(f"{API}/runs/{item['run_id']}").json()
        assert run["status"] == "interrupted"
        planned = 2000 * 6.14
        assert 0 < run["n_samples"] < planned  # what was measured is kept, the rest is not
        series = c.get(f"{API}/runs/{run['id']}/series", params={"channels": "q1_rad"}).json()
        assert len(series["t_s"]) == run["n_samples"]
        order = [it["id"] for it in c.get(f"{API}/queue/items").json()["items"]]
        assert order == queued
        assert c.get(f"{API}/queue").json()["paused"] is True
        check = c.get(f"{API}/runs", params={"filter": "status = 'interrupted'"}).json()
        assert check["count"] == 1


def test_graceful_shutdown_stops_the_run_safely_and_marks_it(server):
    with server.client() as c:
        item = c.post(f"{API}/queue/items", json={"kind": "motion", "realtime": True}).json()
        wait_item(c, item["id"], states=("running",))
        time.sleep(1.0)
    server.proc.send_signal(signal.SIGTERM)
    server.proc.wait(60)
    server.start()
    with server.client() as c:
        ended = c.get(f"{API}/queue/items/{item['id']}").json()
        assert ended["state"] == "aborted"
        assert "shut down" in ended["error"]
        run = c.get(f"{API}/runs/{ended['run_id']}").json()
        assert run["status"] == "aborted" and run["finished_at"] is not None
