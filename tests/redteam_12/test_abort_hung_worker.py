"""``POST /queue/abort`` through an API process while the worker running the item is hung
(SIGSTOP, within its lease).

Found: the answer is 200 "stopping item N with a jerk-limited stop", the same as when the
worker obeyed, although the worker never read the command (``rig_control.abort`` waits up
to 1 s for the acknowledgement and then ignores whether it came). The abort is delivered
when the worker wakes (kept here), but the operator was told it was under way.

Fixed (session 4): ``rig_control.abort_with_notes`` returns, beside the ids, a note for each
worker that did not acknowledge within 1 s, and the route's message names them (still 200:
the abort is sent, and obeyed when the worker answers again) instead of "stopping".
"""

from __future__ import annotations

import os
import signal
from pathlib import Path
from types import SimpleNamespace

from tests.redteam_12.fleet import API, LONG_MOTION, fleet, hang
from tests.vsl_lab.conftest import wait_item
from vsl_lab.services import rig_control


def test_abort_with_a_hung_worker_does_not_claim_it_is_stopping(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'lab.sqlite3'}"
    with fleet(url, tmp_path, workers=1, env={"VSL_LAB_WORKER_LEASE_S": "30"}) as f, \
            f.apis[0].client() as c:
        item = c.post(f"{API}/queue/items", json=LONG_MOTION).json()
        wait_item(c, item["id"], states=("running",), timeout_s=30)
        worker = f.workers[0]
        hang(worker, url)
        try:
            r = c.post(f"{API}/queue/abort")
        finally:
            os.kill(worker.pid, signal.SIGCONT)
        # delivered once it wakes (holds)
        assert wait_item(c, item["id"], timeout_s=15)["state"] == "aborted"
        assert r.status_code == 200, r.text  # the abort is sent, and delivered on waking
        message = r.json()["message"]
        assert "did not acknowledge" in message and f.worker_id_of(worker)[:8] in message, \
            message
        assert not message.startswith("stopping"), message


def test_abort_with_notes_names_the_hung_worker(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'lab.sqlite3'}"
    with fleet(url, tmp_path, workers=1, env={"VSL_LAB_WORKER_LEASE_S": "30"}) as f, \
            f.apis[0].client() as c:
        item = c.post(f"{API}/queue/items", json=LONG_MOTION).json()
        wait_item(c, item["id"], states=("running",), timeout_s=30)
        worker = f.workers[0]
        lab = SimpleNamespace(factory=f.db(), worker=None)  # an API process's view
        hang(worker, url)
        try:
            ids, notes = rig_control.abort_with_notes(lab, "red team", wait_s=0.5)  # type: ignore[arg-type]
        finally:
            os.kill(worker.pid, signal.SIGCONT)
        assert ids == [item["id"]]
        assert len(notes) == 1 and "did not acknowledge" in notes[0]
        assert f.worker_id_of(worker)[:8] in notes[0]
        assert wait_item(c, item["id"], timeout_s=15)["state"] == "aborted"
        item = c.post(f"{API}/queue/items", json=LONG_MOTION).json()
        wait_item(c, item["id"], states=("running",), timeout_s=30)
        assert rig_control.abort_with_notes(lab, "red team")[1] == []  # type: ignore[arg-type]
        assert wait_item(c, item["id"], timeout_s=15)["state"] == "aborted"
