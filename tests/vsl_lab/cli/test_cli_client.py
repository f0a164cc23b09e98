"""The CLI and the Python client against a real server process."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.vsl_lab.conftest import ADMIN, ROOT
from vsl_lab.client import LabClient, LabError

SPECS = ROOT / "experiments" / "specs"


def vsl_lab(server, *args, check=True):
    env = {**server.env, "VSL_LAB_URL": server.url, "VSL_LAB_TOKEN": ADMIN}
    proc = subprocess.run([sys.executable, "-m", "vsl_lab.cli", *args], env=env, cwd=ROOT,
                          capture_output=True, text=True, timeout=300, check=False)
    if check:
        assert proc.returncode == 0, proc.stderr
    return proc


def test_the_paper_specs_are_valid_and_submit_and_wait_works(server, tmp_path):
    out = vsl_lab(server, "submit", str(SPECS / "motion_pd_pdeso_pdesodf.json"), "--wait")
    assert out.stdout.count("queued item") == 3
    assert out.stdout.count(": completed") == 3
    table = vsl_lab(server, "runs", "--filter", "kind = 'motion' and controller != 'PD'")
    assert "2 run(s)" in table.stdout
    run_id = table.stdout.splitlines()[1].split()[0]
    dest = tmp_path / "r.csv"
    vsl_lab(server, "export", run_id, "--format", "csv", "--out", str(dest))
    assert dest.read_text().startswith("t_s,q1_rad")
    assert "the queue is empty" in vsl_lab(server, "queue").stdout


def test_global_options_work_before_and_after_the_command_and_progress_has_no_rate(server):
    """``vsl-lab --url X --token T runs`` as well as ``vsl-lab runs --url X``; with no
    $VSL_LAB_URL/$VSL_LAB_TOKEN, so only the options can reach the server. The progress bar
    shows a percentage and the time left, never a rate in "%/s"."""
    env = {k: v for k, v in server.env.items() if k not in ("VSL_LAB_URL", "VSL_LAB_TOKEN")}

    def cli(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-m", "vsl_lab.cli", *args], env=env, cwd=ROOT,
                              capture_output=True, text=True, timeout=300, check=False)

    before = cli("--url", server.url, "--token", ADMIN, "runs")
    assert before.returncode == 0, before.stderr
    assert "0 run(s) match" in before.stdout
    after = cli("runs", "--url", server.url, "--token", ADMIN)
    assert after.returncode == 0 and after.stdout == before.stdout, after.stderr
    mixed = cli("--url", "http://127.0.0.1:9", "queue", "--url", server.url, "--token", ADMIN)
    assert mixed.returncode == 0 and "the queue is empty" in mixed.stdout, mixed.stderr
    wait = cli("--token", ADMIN, "--url", server.url, "submit",
               str(SPECS / "motion_pd_pdeso_pdesodf.json"), "--wait")
    assert wait.returncode == 0, wait.stderr
    assert wait.stdout.count(": completed") == 3
    assert "100%" in wait.stderr and "/s" not in wait.stderr, wait.stderr


def test_cli_reports_a_user_error_in_one_line(server, tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"kind": "motion", "v_max_rad_s": 5.0}))
    out = vsl_lab(server, "submit", str(bad), check=False)
    assert out.returncode == 2
    assert "v_max_rad_s" in out.stderr and "Traceback" not in out.stderr
    out = vsl_lab(server, "runs", "--filter", "hic15 <", check=False)
    assert out.returncode == 2 and "filter" in out.stderr


def test_token_create_works_on_the_database(server):
    out = vsl_lab(server, "token", "create", "--role", "viewer", "--name", "alice")
    secret = out.stdout.strip()
    with LabClient(server.url, secret) as lab:
        assert lab.queue() == []
        with pytest.raises(LabError) as exc:
            lab.submit({"kind": "impact"})
        assert exc.value.status == 403


def test_client_sweep_and_numpy_series(server):
    with LabClient(server.url, ADMIN) as lab:
        items = lab.submit_batch([{"kind": "impact", "impact_speed_m_s": v}
                                  for v in (0.2, 0.3, 0.4)])
        seen = []
        runs = [lab.wait(it["id"], progress=seen.append) for it in items]
        assert seen and seen[-1] == 1.0
        hics = [r["hic15"] for r in runs]
        assert hics == sorted(hics)
        t, data = lab.series(runs[0]["id"], ["contact_force_n", "head_accel_m_s2"],
                             t_start=0.0)
        assert t.dtype == np.float64 and t[0] >= 0.0
        assert set(data) == {"contact_force_n", "head_accel_m_s2"}
        assert data["contact_force_n"].shape == t.shape
        listed = list(lab.runs("kind = 'impact'", sort="impact_speed_m_s", page_size=2))
        assert [r["impact_speed_m_s"] for r in listed] == [0.2, 0.3, 0.4]
        assert lab.rig()["mode"] == "sim"


def test_db_upgrade_command(tmp_path):
    env = {**os.environ, "VSL_LAB_DATABASE_URL": f"sqlite:///{tmp_path / 'x' / 'db.sqlite3'}"}
    proc = subprocess.run([sys.executable, "-m", "vsl_lab.cli", "db", "upgrade"], env=env,
                          capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    assert Path(tmp_path / "x" / "db.sqlite3").exists()
