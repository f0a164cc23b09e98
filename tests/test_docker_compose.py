"""docker-compose.yml and the Dockerfile agree with the CLI and the settings (Docker is not
available here, so the file is checked by reading it)."""

from pathlib import Path

import pytest
import yaml

from vsl_lab.cli import parser
from vsl_lab.rig.bridge import parse_bridge_url
from vsl_lab.rig.emulator import main as emulator_main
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


def test_ports_bind_to_localhost_only():
    for service in COMPOSE["services"].values():
        for mapping in service["ports"]:
            assert mapping.startswith("127.0.0.1:"), mapping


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
    rig_cmd = COMPOSE["services"]["rig"]["command"]
    assert rig_cmd[:2] == ["vsl-lab", "rig-emulator"]
    with pytest.raises(SystemExit) as exc:
        emulator_main([*rig_cmd[2:], "--help"])  # parses, then prints help
    assert exc.value.code == 0
    assert int(_option(rig_cmd, "--port")) == int(
        COMPOSE["services"]["rig"]["ports"][0].split(":")[-1])


def test_dockerfile_installs_the_project_and_finds_its_migrations():
    text = (ROOT / "Dockerfile").read_text()
    assert "COPY alembic ./alembic" in text and "VSL_LAB_ALEMBIC_DIR=/app/alembic" in text
    assert "pip install --no-cache-dir ." in text
    assert "FROM python:3.11" in text
    # the dashboard's plotting library is installed from npm in the image, not copied
    assert "npm ci" in text and "COPY --from=web /web/node_modules" in text
    ignored = (ROOT / ".dockerignore").read_text().split()
    assert {".venv", "data", "frontend_static/node_modules"} <= set(ignored)
