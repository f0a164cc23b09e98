"""Runs for the dashboard's browser tests, made through the API of a real server."""

from __future__ import annotations

import time

from tests.vsl_lab.conftest import ServerProcess

GROUPS = [(m, c) for m in ("CSL", "VSL") for c in ("rigid", "foam")]
SPEEDS = (0.2, 0.3, 0.4, 0.5)


def seed(server: ServerProcess, motion_seeds: tuple[int, ...] = (0, 1)) -> dict[str, list[dict]]:
    """16 impact runs (4 groups × 4 speeds) and PD/PDESO/PDESODF motion runs per seed; the
    runs as the API answers them, by kind."""
    # foam at 0.2 m/s peaks near 4 N: the paper's 5 N would never cut the torque, which the
    # interlock refuses (issue 19); those impacts cut at 1 N
    specs: list[dict] = [{"kind": "impact", "link_mode": m, "covering": c, "impact_speed_m_s": v,
                          "force_threshold_n": 1.0 if (c, v) == ("foam", 0.2) else 5.0}
                         for m, c in GROUPS for v in SPEEDS]
    specs += [{"kind": "motion", "controller": k, "seed": s} for s in motion_seeds
              for k in ("PD", "PDESO", "PDESODF")]
    with server.client() as c:
        r = c.post("/api/v1/queue/batch", json={"items": specs})
        assert r.status_code == 201, r.text
        ids = [it["id"] for it in r.json()["items"]]
        deadline = time.monotonic() + 300
        runs = []
        for item_id in ids:
            while (it := c.get(f"/api/v1/queue/items/{item_id}").json())["state"] != "completed":
                assert it["state"] in ("queued", "running"), it
                assert time.monotonic() < deadline
                time.sleep(0.1)
            runs.append(c.get(f"/api/v1/runs/{it['run_id']}").json())
    return {"impact": [r for r in runs if r["kind"] == "impact"],
            "motion": [r for r in runs if r["kind"] == "motion"]}
