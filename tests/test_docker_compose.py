"""docker-compose.yml and the Dockerfile agree with the CLI and the settings (Docker is not
available here, so the file is checked by reading it)."""

from pathlib import Path

import pytest
import yaml

from vsl_lab.cli import parser
from vsl_lab.rig.bridge import parse_bridge_url
from vsl_lab.rig.emulator import parser as emulator_parser
from vsl_lab.settings import Settings

ROOT = Path(__file__).resolve().parents[1]
COMPOSE = yaml.safe_load((ROOT / "docker-compose.yml").read_text())


def _option(argv, name):
    return argv[argv.index(name) + 1]


DEFAULT = {k: v for k, v in COMPOSE["services"].items() if not v.get("profiles")}
SCALE = {k: v for k, v in COMPOSE["services"].items() if "scale" in v.get("profiles", [])}


def test_two_services_and_a_named_volume():
    assert set(DEFAULT) == {"lab", "rig"}  # what a plain `docker compose up` starts
    assert "lab-data" in COMPOSE["volumes"]
    for service in DEFAULT.values():
        assert service["healthcheck"]["test"][0] == "CMD"
        assert service["build"] == "."


def test_ports_bind_to_localhost_only_and_the_rig_port_is_not_published():
    for service in COMPOSE["services"].values():
        for mapping in service.get("ports", []):
            assert mapping.startswith("127.0.0.1:"), mapping
    published = [p.split(":")[1] for s in COMPOSE["services"].values()
                 for p in s.get("ports", [])]
    assert len(published) == len(set(published))  # both profiles can run side by side
    rig = COMPOSE["services"]["rig"]
    assert "ports" not in rig  # not even on localhost: any local process could reach it
    # the rig is only on networks marked internal; the lab joins one of them
    networks = COMPOSE["networks"]
    assert rig["networks"] and all(networks[n].get("internal") is True for n in rig["networks"])
    assert set(rig["networks"]) <= set(COMPOSE["services"]["lab"]["networks"])


def test_both_services_get_the_rig_secret_from_a_docker_secret_not_a_command_line():
    secret = COMPOSE["secrets"]["rig_secret"]
    path = "/run/secrets/rig_secret"
    lab, rig = COMPOSE["services"]["lab"], COMPOSE["services"]["rig"]
    assert "rig_secret" in lab["secrets"] and "rig_secret" in rig["secrets"]
    assert lab["environment"]["VSL_LAB_RIG_SECRET_FILE"] == path
    assert "VSL_LAB_RIG_SECRET" not in lab["environment"]  # the value itself is never inline
    args = emulator_parser().parse_args(rig["command"][2:])
    assert args.secret_file == path
    # the secret's file stays out of git and out of the image
    source = secret["file"].removeprefix("./").rstrip("/")
    top = source.split("/")[0]
    assert f"{top}/" in (ROOT / ".gitignore").read_text().split()
    assert top in (ROOT / ".dockerignore").read_text().split()


def test_lab_command_and_environment_match_the_cli_and_settings(monkeypatch):
    lab = COMPOSE["services"]["lab"]
    env = lab["environment"]
    assert all(k.startswith("VSL_LAB_") for k in env)
    fields = set(Settings.model_fields)
    assert {k.removeprefix("VSL_LAB_").lower() for k in env} <= fields
    for key, value in env.items():
        monkeypatch.setenv(key, value)
    settings = Settings()  # every value validates
    commands = lab["command"][-1].split("&&")
    for cmd in commands:
        argv = cmd.split()
        assert argv[0] == "vsl-lab"
        parser().parse_args(argv[1:])  # a real subcommand
    published = {int(p.split(":")[-1]) for p in lab["ports"]}
    assert {settings.port, settings.viewer_port} == published
    mount = lab["volumes"][0].split(":")[1]
    assert str(settings.sqlite_path.parent) == mount
    host, port = parse_bridge_url(settings.rig)
    rig_cmd = COMPOSE["services"]["rig"]["command"]
    assert host == "rig" and port == int(_option(rig_cmd, "--port"))
    assert lab["depends_on"]["rig"]["condition"] == "service_healthy"


def test_rig_command_is_a_valid_emulator_invocation():
    rig = COMPOSE["services"]["rig"]
    assert rig["command"][:2] == ["vsl-lab", "rig-emulator"]
    # the emulator's real parser: an unknown or abbreviated flag exits with status 2
    args = emulator_parser().parse_args(rig["command"][2:])
    assert args.host == "0.0.0.0" and args.port == int(rig["expose"][0])
    with pytest.raises(SystemExit) as exc:
        emulator_parser().parse_args([*rig["command"][2:], "--no-such-flag"])
    assert exc.value.code == 2
    with pytest.raises(SystemExit):
        emulator_parser().parse_args(["--secret", "a-secret-on-the-command-line"])


def test_dockerfile_installs_the_project_and_finds_its_migrations():
    text = (ROOT / "Dockerfile").read_text()
    assert "COPY alembic ./alembic" in text and "VSL_LAB_ALEMBIC_DIR=/app/alembic" in text
    assert "pip install --no-cache-dir ." in text
    assert "FROM python:3.11" in text
    # the dashboard's plotting library is installed from npm in the image, not copied
    assert "npm ci" in text and "COPY --from=web /web/node_modules" in text
    ignored = (ROOT / ".dockerignore").read_text().split()
    assert {".venv", "data", "frontend_static/node_modules"} <= set(ignored)


def _argv(service):
    """The ``vsl-lab`` command lines of a service (after its shell preamble)."""
    cmd = service["command"]
    parts = cmd[-1].split("&&") if cmd[:2] == ["sh", "-c"] else [" ".join(cmd)]
    return [p.split()[1:] if p.split()[0] == "exec" else p.split() for p in parts
            if "vsl-lab" in p]


def test_the_scale_profile_runs_postgres_the_api_and_several_workers(monkeypatch):
    assert set(SCALE) == {"postgres", "api", "worker"}
    pg, api, worker = SCALE["postgres"], SCALE["api"], SCALE["worker"]
    assert pg["image"].startswith("postgres:") and "ports" not in pg
    assert pg["healthcheck"]["test"][:2] == ["CMD", "pg_isready"]
    assert pg["environment"]["POSTGRES_PASSWORD_FILE"] == "/run/secrets/pg_password"
    assert "POSTGRES_PASSWORD" not in pg["environment"]
    networks = COMPOSE["networks"]
    assert all(networks[n].get("internal") is True for n in pg["networks"])
    assert worker["deploy"]["replicas"] >= 2
    for service, sub in ((api, "api"), (worker, "worker")):
        assert service["depends_on"]["postgres"]["condition"] == "service_healthy"
        assert set(pg["networks"]) & set(service["networks"])
        assert "pg_password" in service["secrets"]
        assert "PGPASSWORD=" in service["command"][-1]  # read from the secret at start
        env = service["environment"]
        assert "@" in env["VSL_LAB_DATABASE_URL"] and ":" not in env[
            "VSL_LAB_DATABASE_URL"].split("//")[1].split("@")[0]  # no password in the URL
        for key, value in env.items():
            monkeypatch.setenv(key, value)
        settings = Settings()
        assert settings.database_url.startswith("postgresql://")
        assert settings.database_url.split("@")[1].startswith("postgres:5432/")
        # the series are on one volume, mounted where VSL_LAB_ARTIFACTS_URL says, for all
        assert f"series:{env['VSL_LAB_ARTIFACTS_URL']}" in service["volumes"]
        commands = _argv(service)
        for argv in commands:
            assert argv[0] == "vsl-lab"
            parser().parse_args(argv[1:])  # real subcommands and options
        assert commands[-1][1] == sub
        for key in env:
            monkeypatch.delenv(key)
    assert _argv(worker)[-1][-2:] == ["--rig", "sim"]  # a bridged rig would get one worker
    assert _argv(api)[-1][-2:] == ["--processes", "2"]
    assert int(api["ports"][0].split(":")[-1]) == int(api["environment"]["VSL_LAB_PORT"])
    assert "pg_password" in COMPOSE["secrets"]
    top = COMPOSE["secrets"]["pg_password"]["file"].removeprefix("./").split("/")[0]
    assert f"{top}/" in (ROOT / ".gitignore").read_text().split()


def test_the_image_has_the_postgres_client_for_backups():
    text = (ROOT / "Dockerfile").read_text()
    assert "postgresql-client" in text
    image = SCALE["postgres"]["image"]
    assert image == "postgres:15"  # pg_dump refuses a newer server than itself
