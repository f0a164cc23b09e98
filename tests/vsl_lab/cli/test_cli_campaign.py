"""``vsl-lab campaign`` and the client's campaign methods against a real server process."""

from __future__ import annotations

import json

import pytest

from tests.vsl_lab.cli.test_cli_client import SPECS, vsl_lab
from tests.vsl_lab.conftest import ADMIN
from vsl_lab.client import LabClient, LabError


def test_campaign_commands(server, tmp_path) -> None:  # type: ignore[no-untyped-def]
    spec = SPECS / "campaign_fastest_safe_impact.json"
    out = vsl_lab(server, "campaign", "create", str(spec), "--wait")
    assert "campaign 1 started: 12 trials" in out.stdout
    assert "campaign 1 'fastest rigid impact with HIC15 <= 0.01': completed, 12 of 12" \
        in out.stdout
    best = [line for line in out.stdout.splitlines() if line.startswith("*")]
    assert len(best) == 1 and " complete " in best[0]
    show = vsl_lab(server, "campaign", "show", "1")
    assert show.stdout.count(" complete ") == 12
    assert "completed" in vsl_lab(server, "campaign", "list").stdout
    refused = vsl_lab(server, "campaign", "pause", "1", check=False)
    assert refused.returncode != 0 and "only a running campaign can be paused" in refused.stderr
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({**json.loads(spec.read_text()), "n_trials": 0}))
    wrong = vsl_lab(server, "campaign", "create", str(bad), check=False)
    assert wrong.returncode != 0 and "n_trials" in wrong.stderr


def test_client_campaign_methods(server) -> None:  # type: ignore[no-untyped-def]
    body = json.loads((SPECS / "campaign_fastest_safe_impact.json").read_text())
    with LabClient(server.url, ADMIN) as lab:
        view = lab.create_campaign({**body, "n_trials": 4})
        assert lab.pause_campaign(view["id"])["state"] == "paused"
        assert lab.resume_campaign(view["id"])["state"] == "running"
        done = lab.wait_campaign(view["id"], timeout_s=300)
        assert done["state"] == "completed" and done["counts"]["complete"] == 4
        assert lab.campaigns()["items"][0]["id"] == view["id"]
        runs = lab.runs(f"campaign = {view['id']}")
        assert sorted(r["id"] for r in runs) == sorted(
            i for t in done["trials"] for i in t["run_ids"])
        with pytest.raises(LabError) as err:
            lab.cancel_campaign(view["id"])
        assert err.value.status == 409
