"""E-STOP after the worker of a bridged (physical) rig died, while a simulated worker lives.

Found: ``vsl-lab worker --rig bridge://…`` killed (SIGKILL, or a crash) leaves its physical
rig with no worker — its lease on the rig stays in ``rig_leases`` — but the e-stop went only
to the live workers, so the simulated worker's confirmation made the answer **200,
confirmed**, although nobody could tell that rig to stop or hear it confirm. Expected (fixed in
``services/fleet.py``): a rig whose lease holder is gone makes the e-stop unconfirmed (503,
"use the hardware stop", naming the rig) until a worker drives it again; a clean stop of the
rig's worker (``retire``) gives its lease up, and the e-stop is confirmed again.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.redteam_12.fleet import API, LONG_MOTION, fleet, until
from tests.vsl_lab.conftest import ServerProcess, wait_item
from tests.vsl_lab.rig_peers import Emulator

pytestmark = pytest.mark.both_databases(slow_postgresql=True)


def test_estop_with_a_dead_bridged_workers_rig_is_not_confirmed(
        database_url: str, tmp_path: Path) -> None:
    emu = Emulator(tmp_path / "emulator.log", None, "--speed", "1", "--watchdog-ms", "800")
    emu.start()
    rig = f"bridge://127.0.0.1:{emu.port}"
    try:
        with fleet(database_url, tmp_path, workers=1) as f, f.apis[0].client() as c:
            bridged = ServerProcess(database_url, tmp_path / "bridged.log", "worker",
                                    ("--rig", rig))
            f.workers.append(bridged)
            bridged.start()
            item = c.post(f"{API}/queue/items", json=LONG_MOTION).json()
            wait_item(c, item["id"], states=("running",), timeout_s=30)
            bridged.kill()
            r = c.post(f"{API}/rig/estop")
            assert r.status_code == 503, r.text
            assert rig in r.json()["message"]
            # a worker for the rig again, stopped cleanly: its lease is given up
            again = ServerProcess(database_url, tmp_path / "again.log", "worker",
                                  ("--rig", rig))
            again.start()
            until(lambda: c.get(f"{API}/rig").json()["connected"], 20.0, "the rig link")
            again.stop()
            assert c.post(f"{API}/rig/reset").status_code == 200
            r = c.post(f"{API}/rig/estop")
            assert r.status_code == 200, r.text
    finally:
        emu.stop()
