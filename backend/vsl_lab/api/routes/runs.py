"""Runs: query with the filter language, export, one run, its time series, compare, tags and
notes (one run's or many runs' at once), delete (admins)."""

from __future__ import annotations

from typing import Any, Literal

from fastapi import APIRouter, Query, Response
from fastapi.responses import StreamingResponse
from sqlalchemy.orm import Session

from vsl_lab.api.deps import Admin, ExpensiveViewer, Id, LabDep, Operator, SessionDep, Viewer
from vsl_lab.errors import Invalid
from vsl_lab.schemas import (
    RunAnnotation,
    RunList,
    RunPublic,
    RunsDelete,
    RunsDeleted,
    RunTagsBulk,
    RunTagsChanged,
    SeriesJson,
    run_list_json,
    series_json,
)
from vsl_lab.services import run_delete, run_export, runs

router = APIRouter(prefix="/runs", tags=["runs"])


@router.get("", response_model=RunList)
def list_runs(session: SessionDep, _: ExpensiveViewer,
              filter: str = Query("", max_length=2000,
                                  description="e.g. kind = 'impact' and hic15 < 20"),
              sort: str = Query("-id", description="a field, '-' for descending"),
              limit: int = Query(50, ge=1, le=1000),
              cursor: str | None = Query(None, max_length=500),
              offset: int = Query(0, ge=0, le=10_000_000,
                                  description="skip this many runs (instead of a cursor): "
                                              "page p of size limit is offset=(p-1)·limit")
              ) -> Response:
    """A page of runs (``RunList``), serialised straight from the rows (no ORM objects)."""
    rows, count, next_cursor = runs.list_page(session, filter, sort, limit, cursor, offset)
    return Response(run_list_json(rows, count, next_cursor), media_type="application/json")


@router.get("/export", response_class=StreamingResponse, responses={200: {"content": {
    "text/csv": {}, "application/vnd.apache.parquet": {}}}})
def export(session: SessionDep, lab: LabDep, _: ExpensiveViewer,
           format: Literal["csv", "parquet"] = "csv",
           filter: str = Query("", max_length=2000),
           sort: str = Query("-id", description="a field, '-' for descending"),
           columns: str | None = Query(None, max_length=4000,
                                       description="comma-separated; default every plain "
                                                   "column, tags and queue_item_id")
           ) -> StreamingResponse:
    """Every run the filter matches (not one page), in the order of ``sort``, as CSV or
    Parquet, streamed in chunks of rows (a Parquet row group each); ``X-Total-Count`` is the
    number of runs."""
    chosen = run_export.columns_of(columns)
    count = run_export.check(session, filter, sort)
    write = run_export.csv_stream if format == "csv" else run_export.parquet_stream
    return StreamingResponse(write(lab.factory, filter, sort, chosen),
                             media_type=run_export.MEDIA[format], headers={
                                 "Content-Disposition": f'attachment; filename="runs.{format}"',
                                 "X-Total-Count": str(count)})


@router.post("/tags", response_model=RunTagsChanged)
def tag_runs(body: RunTagsBulk, lab: LabDep, who: Operator) -> RunTagsChanged:
    """Add and remove tags on the runs of ``ids``, or on every run ``filter`` matches."""
    return RunTagsChanged(count=runs.tag_many(lab.factory, body.ids, body.filter, body.add,
                                              body.remove, who.name))


@router.post("/delete", response_model=RunsDeleted)
def delete_runs(body: RunsDelete, lab: LabDep, who: Admin) -> RunsDeleted:
    """Delete the runs of ``ids``, or every run ``filter`` matches (at most
    ``run_delete.DELETE_MAX``), and their series; 409 if one is recording or evidence of a
    calibration or campaign (nothing is deleted then)."""
    ids = run_delete.delete_runs(lab.factory, lab.series, body.ids, body.filter, who.name)
    return RunsDeleted(deleted=len(ids), ids=ids)


@router.get("/compare", response_model=list[RunPublic])
def compare(session: SessionDep, _: ExpensiveViewer,
            ids: str | None = Query(None, max_length=10_000,
                                    description="comma-separated run ids, e.g. 1,2,3"),
            filter: str | None = Query(None, max_length=2000,
                                       description="instead of ids: every run it matches "
                                                   f"(at most {runs.COMPARE_MAX})"),
            sort: str = Query("id", description="order of a filter's runs")) -> list[RunPublic]:
    """The runs the user chose, each with its queue item: by ids, or by a filter."""
    id_list = None
    if ids is not None:
        try:
            id_list = [int(x) for x in ids.split(",") if x.strip()]
        except ValueError as exc:
            raise Invalid("ids must be comma-separated integers, e.g. 1,2,3",
                          [{"path": "ids", "message": "comma-separated integers"}]) from exc
    return _with_items(session, runs.compare(session, id_list, filter, sort))


def _with_items(session: Session, rows: list[Any]) -> list[RunPublic]:
    items = runs.queue_items_of(session, [r.id for r in rows])
    return [RunPublic.model_validate(r).model_copy(update={"queue_item_id": items.get(r.id)})
            for r in rows]


@router.get("/{run_id}", response_model=RunPublic)
def get_run(run_id: Id, session: SessionDep, _: Viewer) -> RunPublic:
    return _with_items(session, [runs.get_run(session, run_id)])[0]


@router.patch("/{run_id}", response_model=RunPublic)
def annotate(run_id: Id, body: RunAnnotation, lab: LabDep, who: Operator) -> RunPublic:
    return RunPublic.model_validate(runs.annotate(lab.factory, run_id, body.tags, body.note,
                                                  who.name))


@router.delete("/{run_id}", status_code=204)
def delete_run(run_id: Id, lab: LabDep, who: Admin) -> Response:
    """Delete one run and its series (409 as ``POST /runs/delete``)."""
    run_delete.delete_one(lab.factory, lab.series, run_id, who.name)
    return Response(status_code=204)


@router.get("/{run_id}/series", response_model=SeriesJson,
            responses={200: {"content": {"text/csv": {}, "application/octet-stream": {}}}})
def series(run_id: Id, session: SessionDep, lab: LabDep, _: ExpensiveViewer,
           channels: str | None = Query(None, max_length=2000,
                                        description="comma-separated; all by default"),
           format: Literal["json", "csv", "npz"] = "json",
           t_start: float | None = Query(None, allow_inf_nan=False),
           t_end: float | None = Query(None, allow_inf_nan=False),
           decimate: int = Query(1, ge=1, le=1_000_000)) -> Response:
    chosen = [c.strip() for c in channels.split(",") if c.strip()] if channels else None
    bound = (lab.settings.series_max_values_json if format == "json"
             else lab.settings.series_max_values_binary)
    t, data = runs.series(session, lab.series, run_id, chosen, t_start, t_end, decimate, bound,
                          format)
    if format == "csv":
        return Response(runs.series_csv(t, data), media_type="text/csv", headers={
            "Content-Disposition": f'attachment; filename="run-{run_id}.csv"'})
    if format == "npz":
        return Response(runs.series_npz(t, data), media_type="application/octet-stream",
                        headers={"Content-Disposition": f'attachment; filename="run-{run_id}.npz"'})
    run = runs.get_run(session, run_id)
    return Response(series_json(run_id, run.sample_rate_hz, decimate, t.tolist(),
                                {k: v.astype(float).tolist() for k, v in data.items()}),
                    media_type="application/json")
