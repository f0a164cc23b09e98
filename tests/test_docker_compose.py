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


def test_two_services_and_a_named_volume():
    assert set(COMPOSE["services"]) == {"lab", "rig"}
    assert "lab-data" in COMPOSE["volumes"]
    for service in COMPOSE["services"].values():
        assert service["healthcheck"]["test"][0] == "CMD"
        assert service["build"] == "."


def test_ports_bind_to_localhost_only_and_the_rig_port_is_not_published():
    for service in COMPOSE["services"].values():
        for mapping in service.get("ports", []):
            assert mapping.startswith("127.0.0.1:"), mapping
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
