"""Export of every run a filter matches (CSV and Parquet, streamed), pages by offset, and tags
changed on every run of a filter: checked against the rows the test inserted, filtered and
sorted in plain Python."""

from __future__ import annotations

import csv
import io
import random
from datetime import UTC, datetime, timedelta

import pyarrow.parquet as pq
import pytest

from tests.vsl_lab.conftest import make_token
from vsl_lab.db.engine import make_engine
from vsl_lab.db.models import Run
from vsl_lab.services import run_export

API = "/api/v1"
N = 2 * run_export.CHUNK_ROWS + 123  # three chunks, so three Parquet row groups


def _rows(n: int) -> list[dict]:
    rng = random.Random(5)
    t0 = datetime(2026, 12, 1, tzinfo=UTC)
    out = []
    for i in range(n):
        impact = rng.random() < 0.5
        out.append({
            "status": "completed", "kind": "impact" if impact else "motion", "spec": {},
            "rig_mode": "sim", "software_version": "t", "channels": [], "gaps": [],
            "metrics_extra": {}, "sample_rate_hz": 2000.0, "n_samples": 0,
            "created_at": t0 + timedelta(seconds=i), "tags": ["a"] if i % 3 == 0 else [],
            "controller": rng.choice(["PD", "PDESO"]),
            "hic15": round(rng.uniform(0, 1), 6) if impact and rng.random() < 0.9 else None})
    return out


@pytest.fixture
def lab(client, settings):
    rows = _rows(N)
    engine = make_engine(settings.database_url)
    with engine.begin() as conn:
        conn.execute(Run.__table__.insert(), rows)
    engine.dispose()
    got = client.get(f"{API}/runs", params={"sort": "id", "limit": 1000}).json()
    first = got["items"][0]["id"]
    return client, [{**r, "id": first + i} for i, r in enumerate(rows)]


def _impact_by_hic_desc(rows):
    """kind = 'impact' by -hic15: values descending (ties by id descending), NULLs last."""
    imp = [r for r in rows if r["kind"] == "impact"]
    valued = sorted((r for r in imp if r["hic15"] is not None),
                    key=lambda r: (r["hic15"], r["id"]), reverse=True)
    nulls = sorted((r for r in imp if r["hic15"] is None), key=lambda r: r["id"], reverse=True)
    return valued + nulls


def test_csv_export_holds_every_matching_run_in_order(lab):
    client, rows = lab
    r = client.get(f"{API}/runs/export", params={
        "format": "csv", "filter": "kind = 'impact'", "sort": "-hic15",
        "columns": "id,kind,hic15,tags,created_at"})
    assert r.status_code == 200, r.text
    assert r.headers["content-type"].startswith("text/csv")
    expected = _impact_by_hic_desc(rows)
    assert r.headers["x-total-count"] == str(len(expected))
    got = list(csv.DictReader(io.StringIO(r.text)))
    assert [int(g["id"]) for g in got] == [e["id"] for e in expected]
    for g, e in zip(got, expected, strict=True):
        assert g["hic15"] == ("" if e["hic15"] is None else repr(e["hic15"]))
        assert g["tags"] == ";".join(e["tags"])
        assert datetime.fromisoformat(g["created_at"]).replace(tzinfo=UTC) == e["created_at"]


def test_parquet_export_is_written_in_row_groups(lab):
    client, rows = lab
    r = client.get(f"{API}/runs/export", params={"format": "parquet", "sort": "id"})
    assert r.status_code == 200, r.text
    f = pq.ParquetFile(io.BytesIO(r.content))
    assert f.metadata.num_rows == len(rows)
    assert f.metadata.num_row_groups == 3
    table = f.read()
    assert table.column_names == list(run_export.DEFAULT)
    assert table.column("id").to_pylist() == [r["id"] for r in rows]
    assert table.column("hic15").to_pylist() == [r["hic15"] for r in rows]
    assert table.column("tags").to_pylist() == [r["tags"] for r in rows]
    assert table.column("created_at").to_pylist() == [r["created_at"] for r in rows]


def test_export_refuses_a_bad_filter_or_column_before_streaming(lab):
    client, _ = lab
    r = client.get(f"{API}/runs/export", params={"filter": "hic15 < 'x' and colour = 1"})
    assert r.status_code == 422 and len(r.json()["errors"]) == 2
    r = client.get(f"{API}/runs/export", params={"columns": "id,psi"})
    assert r.status_code == 422 and "psi" in r.json()["message"]
    assert r.json()["errors"][0]["path"] == "columns"


def _ordered(rows, sort):
    """The page order of ``sort`` in plain Python: NULLs the smallest values, ties by id."""
    name, desc = sort.lstrip("-"), sort.startswith("-")
    valued = sorted((r for r in rows if r[name] is not None), key=lambda r: (r[name], r["id"]))
    nulls = sorted((r for r in rows if r[name] is None), key=lambda r: r["id"])
    order = nulls + valued
    return order[::-1] if desc else order


@pytest.mark.parametrize("sort", ["-hic15", "hic15", "created_at", "-id"])
def test_a_page_by_offset_is_the_same_page_as_by_cursors(lab, sort):
    client, rows = lab
    expected = _ordered([r for r in rows if r["kind"] == "impact"], sort)
    for page in (1, 2, 7, len(expected) // 50 + 1, len(expected) // 50 + 2):
        r = client.get(f"{API}/runs", params={"filter": "kind = 'impact'", "sort": sort,
                                              "limit": 50, "offset": (page - 1) * 50}).json()
        assert [x["id"] for x in r["items"]] == [
            e["id"] for e in expected[(page - 1) * 50:page * 50]], page
        assert r["count"] == len(expected)
        if r["next_cursor"]:  # the cursor of an offset page leads on to the next page
            nxt = client.get(f"{API}/runs", params={
                "filter": "kind = 'impact'", "sort": sort, "limit": 50,
                "cursor": r["next_cursor"]}).json()
            assert [x["id"] for x in nxt["items"]] == [
                e["id"] for e in expected[page * 50:(page + 1) * 50]]


def test_tags_of_every_matching_run_change_at_once_for_an_operator_only(lab):
    client, rows = lab
    viewer = make_token(client, "viewer")
    body = {"filter": "kind = 'motion' and controller = 'PD'", "add": ["fig14"],
            "remove": ["a"]}
    r = client.post(f"{API}/runs/tags", json=body,
                    headers={"Authorization": f"Bearer {viewer}"})
    assert r.status_code == 403
    r = client.post(f"{API}/runs/tags", json=body)
    assert r.status_code == 200, r.text
    chosen = {x["id"] for x in rows if x["kind"] == "motion" and x["controller"] == "PD"}
    assert r.json()["count"] == len(chosen)
    tagged = client.get(f"{API}/runs/export", params={"filter": "tag = 'fig14'",
                                                      "columns": "id,tags"}).text
    got = list(csv.DictReader(io.StringIO(tagged)))
    assert {int(g["id"]) for g in got} == chosen
    assert all(g["tags"] == "fig14" for g in got)
    still = client.get(f"{API}/runs", params={"filter": "tag = 'a'"}).json()["count"]
    assert still == sum(1 for x in rows if "a" in x["tags"] and x["id"] not in chosen)
    audit = client.get(f"{API}/audit", params={"limit": 5}).json()
    events = audit["items"] if isinstance(audit, dict) else audit
    assert any(e["action"] == "tag_runs" for e in events)
    r = client.post(f"{API}/runs/tags", json={"ids": [1], "filter": "hic15 < 1", "add": ["x"]})
    assert r.status_code == 422 and r.json()["errors"][0]["path"] == "ids"
