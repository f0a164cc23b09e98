"""The fast answers of GET /runs and GET /runs/{id}/series (rows serialised without ORM objects,
series dumped without validating each float) send the bytes of the models they replace:
``RunList(items=[RunPublic.model_validate(run) ...])`` over ORM runs, and ``SeriesJson(...)``
built from the run's npz download."""

import io
import json
import math
from datetime import UTC, datetime, timedelta

import numpy as np
import pytest

from tests.vsl_lab.conftest import wait_item
from vsl_lab.db.models import RUN_JSON_COLUMNS, Run
from vsl_lab.schemas import RunList, RunPublic, SeriesJson
from vsl_lab.services import runs

API = "/api/v1"
pytestmark = pytest.mark.both_databases


def _awkward_runs(n: int, sqlite: bool) -> list[Run]:
    """Runs whose JSON columns and values stress the encoders: unicode, escapes, nesting,
    huge and tiny floats, big ints, empty and null values (NaN only where SQLite keeps it)."""
    t0 = datetime(2026, 12, 1, 12, 0, 0, 123456, tzinfo=UTC)
    rows = []
    for i in range(n):
        extra = {"phases_s": [[0.0, 1e-5 * i]], "torque_cut_s": None,
                 "nested": {"a": [1, {"b": "é\u2028\"\\"}]}, "big": 2**53 + i,
                 "tiny": 5e-324, "huge": 1.7976931348623157e308, "neg0": -0.0}
        if sqlite and i % 3 == 0:
            extra["nan"] = math.nan  # json.dumps writes NaN; PostgreSQL's json refuses it
        rows.append(Run(
            status=("completed", "failed", "aborted")[i % 3], kind=("impact", "motion")[i % 2],
            spec={"kind": ("impact", "motion")[i % 2], "seed": i, "gains": {"kp": 25.0 + i / 7}},
            rig_mode="sim", software_version="test", created_at=t0 + timedelta(seconds=i),
            started_at=None if i % 4 else t0, finished_at=t0 + timedelta(microseconds=i),
            error="boom \x01 ü" if i % 5 == 0 else None, channels=["q1_rad", "tip_deflection_m"],
            sample_rate_hz=1000.0 + i, n_samples=i, gaps=[[i, i + 1]] if i % 2 else [],
            tags=sorted({f"t{i % 3}", "paper-fig14"}), note="naïve \"note\"\n" if i % 2 else None,
            metrics_extra=extra, seed=i, controller=("PD", "PDESO", "PDESODF")[i % 3],
            covering=("rigid", "foam")[i % 2] if i % 2 == 0 else None,
            link_mode="VSL" if i % 2 == 0 else None,
            impact_speed_m_s=0.1 + i / 1000 if i % 2 == 0 else None,
            hic15=1e-3 * i if i % 2 == 0 else None, peak_force_n=10.0 + i if i % 2 == 0 else None,
            tip_deflection_rms_mm=0.01 * i if i % 2 else None, calibration_id=None))
    return rows


def _oracle(client, filter_text: str, sort: str, limit: int, cursor: str | None) -> bytes:
    """The old answer: ORM runs validated one by one as RunPublic, dumped as RunList."""
    with client.app.state.lab.factory() as session:
        rows, count, next_cursor = runs.list_runs(session, filter_text, sort, limit, cursor)
        return RunList(items=[RunPublic.model_validate(r) for r in rows], count=count,
                       next_cursor=next_cursor).model_dump_json().encode()


def test_the_json_columns_are_the_ones_the_page_reads_as_text():
    json_fields = {name for name, f in RunPublic.model_fields.items()
                   if getattr(f.annotation, "__origin__", None) in (dict, list)}
    assert RUN_JSON_COLUMNS == json_fields == {"spec", "channels", "gaps", "tags",
                                               "metrics_extra"}


def test_a_page_sends_the_bytes_of_runlist_over_orm_runs(client, database_url):
    lab = client.app.state.lab
    with lab.factory.begin() as session:
        session.add_all(_awkward_runs(60, database_url.startswith("sqlite")))
    item = client.post(f"{API}/queue/items", json={"kind": "impact", "record_s": 0.05})
    wait_item(client, item.json()["id"])  # and one real run, as the worker stores it
    cases = [("", "-id"), ("", "id"), ("kind = 'impact' and covering = 'foam'", "-hic15"),
             ("tag = 'paper-fig14'", "created_at"), ("peak_force_n > 20", "-peak_force_n"),
             ("kind = 'motion'", "tip_deflection_rms_mm"), ("hic15 = null", "-id")]
    pages = 0
    for filter_text, sort in cases:
        cursor = None
        for _ in range(4):  # follow the cursor across pages, nulls included
            params = {"filter": filter_text, "sort": sort, "limit": 7}
            if cursor:
                params["cursor"] = cursor
            r = client.get(f"{API}/runs", params=params)
            assert r.status_code == 200, r.text
            assert r.headers["content-type"] == "application/json"
            assert r.content == _oracle(client, filter_text, sort, 7, cursor), (filter_text, sort)
            pages += 1
            cursor = r.json()["next_cursor"]
            if cursor is None:
                break
    assert pages > len(cases)
    assert any(run["note"] for run in client.get(f"{API}/runs").json()["items"])


def test_a_bad_filter_sort_or_cursor_gives_the_same_422(client):
    for params, path in (({"filter": "hic15 <"}, "filter"), ({"sort": "nope"}, "sort"),
                         ({"cursor": "junk"}, "cursor")):
        r = client.get(f"{API}/runs", params=params)
        assert r.status_code == 422 and r.json()["errors"][0]["path"] == path, r.text


def test_series_json_sends_the_bytes_of_seriesjson(client):
    item = client.post(f"{API}/queue/items", json={"kind": "motion", "seed": 5}).json()
    run_id = wait_item(client, item["id"])["run_id"]
    run = client.get(f"{API}/runs/{run_id}").json()
    for params in ({"decimate": 1}, {"decimate": 10, "channels": "q1_rad,tip_deflection_m"},
                   {"decimate": 7, "t_start": 0.5, "t_end": 1.25, "channels": "q1_rad"}):
        r = client.get(f"{API}/runs/{run_id}/series", params=params)
        assert r.status_code == 200 and r.headers["content-type"] == "application/json"
        npz = client.get(f"{API}/runs/{run_id}/series", params={**params, "format": "npz"})
        with np.load(io.BytesIO(npz.content)) as z:
            expected = SeriesJson(run_id=run_id, sample_rate_hz=run["sample_rate_hz"],
                                  decimate=params["decimate"], t_s=z["t_s"].tolist(),
                                  channels={k: z[k].astype(float).tolist()
                                            for k in z.files if k != "t_s"})
        assert r.content == expected.model_dump_json().encode()
        assert len(json.loads(r.content)["t_s"]) > 10
