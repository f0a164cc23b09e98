"""The paper's trade-off as two campaigns: tip deflection ψ of the motion test against the HIC15
of its paired impact, for a constant-stiffness link (CSL, over its K) and the variable one
(VSL, eq. 88, over the K_min it cruises at). At an equal HIC bound the VSL moves with less ψ:
its link is soft only while it is fast, stiff at rest and in the approach to it.

Where the two links are the same link (K near the rig's K_max, where eq. 88 has nothing to
vary) they tie; the check is on the CSL trials softer than ``DIFFERENT_BELOW_N_PER_M``.
"""

from __future__ import annotations

from fastapi.testclient import TestClient

from tests.vsl_lab.campaigns.helpers import assert_exact, tradeoff_campaign, wait_campaign

DIFFERENT_BELOW_N_PER_M = 1500.0
N_TRIALS = 10


def test_vsl_has_less_deflection_than_csl_at_equal_hic(client: TestClient) -> None:
    ids = {link: client.post("/api/v1/campaigns", json=tradeoff_campaign(link, N_TRIALS))
           .json()["id"] for link in ("CSL", "VSL")}
    views = {link: wait_campaign(client, i) for link, i in ids.items()}
    items = client.get("/api/v1/queue/history", params={"limit": 500}).json()["items"]
    for link, view in views.items():
        assert view["state"] == "completed", view
        assert_exact(view, [it for it in items if it["campaign_id"] == ids[link]])
        for t in view["trials"]:  # each trial: its motion, then its paired impact
            assert len(t["run_ids"]) == 2
    vsl = [(t["values"][1], t["values"][0]) for t in views["VSL"]["trials"] if t["feasible"]]
    compared = 0
    for t in views["CSL"]["trials"]:
        if t["params"]["k_constant_n_per_m"] >= DIFFERENT_BELOW_N_PER_M:
            continue
        csl_psi, csl_hic = t["values"]
        # the HIC bound this CSL trial meets: the least ψ of the VSL trials that meet it too
        within = [psi for hic, psi in vsl if hic <= csl_hic]
        if not within:  # no VSL trial this soft: not comparable at this bound
            continue
        assert min(within) < csl_psi, (t, sorted(vsl))
        compared += 1
    assert compared >= 3, (compared, sorted(vsl))
