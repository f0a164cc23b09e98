"""The registry is the one list of metrics and parameters: the API serves it, and the database
(as migrated), the ORM model, the filter fields, the response model and the CLI agree with it."""

from __future__ import annotations

from pathlib import Path

import sqlalchemy as sa
from fastapi.testclient import TestClient

from tests.vsl_lab.conftest import make_token
from vsl_lab import cli, filters, registry
from vsl_lab.db.migrate import upgrade
from vsl_lab.db.models import Run
from vsl_lab.db.states import QUEUE_STATES
from vsl_lab.schemas import RunPublic


def test_registry_endpoint_shape_and_auth(client: TestClient) -> None:
    viewer = make_token(client, "viewer")
    assert client.get("/api/v1/registry", headers={"Authorization": ""}).status_code == 401
    r = client.get("/api/v1/registry", headers={"Authorization": f"Bearer {viewer}"})
    assert r.status_code == 200, r.text
    body = r.json()
    assert set(body) == {"metrics", "parameters", "states"}
    for m in body["metrics"]:
        assert set(m) == {"name", "label", "unit", "kinds", "description"}
        assert m["kinds"] and set(m["kinds"]) <= {"motion", "excitation", "impact"}
    psi = next(m for m in body["metrics"] if m["name"] == "tip_deflection_rms_mm")
    assert psi["unit"] == "mm" and psi["kinds"] == ["motion", "excitation"]
    for p in body["parameters"]:
        assert set(p) == {"name", "label", "unit", "kinds", "type", "values"}
        assert (p["values"] is not None) == (p["type"] == "enum")
    ctl = next(p for p in body["parameters"] if p["name"] == "controller")
    assert ctl["values"] == ["PD", "PDESO", "PDESODF"] and ctl["type"] == "enum"
    speed = next(p for p in body["parameters"] if p["name"] == "impact_speed_m_s")
    assert speed == {"name": "impact_speed_m_s", "label": "impact speed", "unit": "m/s",
                     "kinds": ["impact"], "type": "number", "values": None}
    assert body["states"]["queue"] == list(QUEUE_STATES)
    assert "completed" in body["states"]["run"] and "interrupted" in body["states"]["run"]


def _migrated_columns(tmp_path: Path) -> dict[str, sa.types.TypeEngine]:
    url = f"sqlite:///{tmp_path / 'schema.sqlite3'}"
    upgrade(url)
    engine = sa.create_engine(url)
    try:
        return {c["name"]: c["type"] for c in sa.inspect(engine).get_columns("runs")}
    finally:
        engine.dispose()


def test_database_columns_match_the_registry(tmp_path: Path) -> None:
    """The migrated schema (Alembic, not the ORM) holds a column per metric and parameter."""
    columns = _migrated_columns(tmp_path)
    for m in registry.METRICS:
        assert isinstance(columns[m.name], sa.Float), m.name
    for p in (*registry.PARAMETERS, *registry.RUN_FIELDS):
        assert p.name in columns, p.name
    # the ORM's metric columns are exactly the registry's: the Float columns of runs that are
    # neither parameters nor the run's own fields
    floats = {c.name for c in Run.__table__.columns if isinstance(c.type, sa.Float)}
    others = {p.name for p in (*registry.PARAMETERS, *registry.RUN_FIELDS)}
    assert floats - others == set(registry.METRIC_NAMES)
    assert {c.name for c in Run.__table__.columns} == set(columns)


def test_derived_lists_follow_the_registry() -> None:
    names = {*registry.METRIC_NAMES, *registry.PARAMETER_NAMES}
    assert names <= set(filters.FIELDS)
    assert names <= set(RunPublic.model_fields)
    assert set(registry.METRIC_NAMES) <= set(cli.run_columns("all"))
