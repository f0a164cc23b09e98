"""docker-compose's `dask` profile: a scheduler, workers and a lab worker that uses them, all
on an internal network, nothing published (checked by reading the file, as Docker is absent)."""

from pathlib import Path

import yaml

from vsl_lab.cli import parser
from vsl_lab.settings import Settings

ROOT = Path(__file__).resolve().parents[1]
COMPOSE = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
DASK = {k: v for k, v in COMPOSE["services"].items() if "dask" in v.get("profiles", [])}


def test_the_dask_profile_wires_a_scheduler_workers_and_a_sweeper(monkeypatch):
    assert set(DASK) == {"dask-scheduler", "dask-worker", "sweeper"}
    scheduler, workers, sweeper = DASK["dask-scheduler"], DASK["dask-worker"], DASK["sweeper"]
    for service in DASK.values():
        assert "ports" not in service  # the scheduler takes any task: never published
        assert all(COMPOSE["networks"][n].get("internal") is True for n in service["networks"])
        assert service["build"] == "."
    cmd = scheduler["command"]
    assert cmd[:2] == ["dask", "scheduler"] and "--no-dashboard" in cmd
    port = cmd[cmd.index("--port") + 1]
    assert workers["command"][:3] == ["dask", "worker", f"tcp://dask-scheduler:{port}"]
    assert "--no-dashboard" in workers["command"] and workers["deploy"]["replicas"] >= 2
    assert set(sweeper["networks"]) >= set(scheduler["networks"])
    env = sweeper["environment"]
    for key, value in env.items():
        monkeypatch.setenv(key, value)
    settings = Settings()  # every value validates
    assert settings.compute == f"dask://dask-scheduler:{port}"
    assert f"series:{env['VSL_LAB_ARTIFACTS_URL']}" in sweeper["volumes"]
    argv = sweeper["command"][-1].split("&&")[-1].split()
    assert argv[:3] == ["exec", "vsl-lab", "worker"] and argv[-2:] == ["--rig", "sim"]
    parser().parse_args(argv[2:])
    assert sweeper["depends_on"]["postgres"]["condition"] == "service_healthy"
