"""Response models of the API: one family per entity (Public, list with count)."""

from __future__ import annotations

from datetime import datetime
from typing import TYPE_CHECKING, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, Json, TypeAdapter, create_model, field_validator

from vsl_lab import registry
from vsl_lab.db.models import RUN_JSON_COLUMNS
from vsl_lab.errors import ErrorCode


class _Public(BaseModel):
    model_config = ConfigDict(from_attributes=True)


class QueueItemPublic(_Public):
    id: int
    position: int | None
    state: str
    kind: str
    spec: dict[str, Any]
    batch_id: str | None
    submitted_by: str
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    progress: float
    error: str | None
    run_id: int | None
    campaign_id: int | None = None
    """The campaign that proposed it (null: submitted by hand)."""


class QueueItemList(BaseModel):
    """The live queue (running, then queued in order) and its state, read in one snapshot, so
    that a page showing both never shows them disagreeing."""

    items: list[QueueItemPublic]
    count: int
    paused: bool = False
    queued: int = 0
    """How many of ``items`` are queued (the rest are running)."""
    running_item_ids: list[int] = []


class RefusedItem(BaseModel):
    index: int
    """The item's index in the batch (0-based)."""
    path: str
    """The refused field, from the batch: ``items.<index>.<field>``."""
    message: str


class PendingBatchPublic(_Public):
    """A batch accepted at once (202) and checked in the background: ``checking`` until every
    item has its verdict, then ``queued`` (all items, ``item_ids``), ``refused`` (none queued;
    ``refused`` lists each refused item) or ``failed`` (the checks did not finish; none
    queued: resubmit)."""

    id: str
    state: str
    checked: int
    total: int
    refused: list[RefusedItem]
    error: str | None
    item_ids: list[int]
    submitted_by: str
    created_at: datetime
    finished_at: datetime | None


class QueueState(BaseModel):
    paused: bool
    running_item_id: int | None
    queued: int


class MovePosition(BaseModel):
    model_config = ConfigDict(extra="forbid")
    position: int = Field(ge=1, description="New place in the queue, 1 = next")


_PARAM_TYPES: dict[str, Any] = {"number": float, "integer": int, "enum": str, "string": str}


def _unit(unit: str) -> str:
    return f" [{unit}]" if unit else ""


def _run_model() -> type[BaseModel]:
    """The run as the API shows it; its parameter and metric fields come from the registry."""
    fields: dict[str, Any] = {
        "id": (int, ...), "status": (str, ...), "kind": (str, ...),
        "spec": (dict[str, Any], ...), "rig_mode": (str, ...), "software_version": (str, ...),
        "created_at": (datetime, ...), "started_at": (datetime | None, ...),
        "finished_at": (datetime | None, ...), "error": (str | None, ...),
        "channels": (list[str], ...), "sample_rate_hz": (float, ...), "n_samples": (int, ...),
        "gaps": (list[Any], ...), "tags": (list[str], ...), "note": (str | None, ...),
        "queue_item_id": (int | None, Field(None, description="the queue item that made it "
                                                              "(in GET /runs/{id} and compare)")),
        "calibration_id": (int | None, Field(None, description=(
            "the calibration active when it was claimed: the model its interlock predicted "
            "with (and the simulated rig's plant); null: the nominal model"))),
        "campaign_id": (int | None, Field(None, description=(
            "the campaign whose trial it is (GET /campaigns/{id}); null: not a campaign's")))}
    for p in registry.PARAMETERS:
        fields[p.name] = (_PARAM_TYPES[p.type] | None,
                          Field(description=f"{p.label}{_unit(p.unit)}"))
    for m in registry.METRICS:
        fields[m.name] = (float | None, Field(description=f"{m.label}{_unit(m.unit)}: "
                                                          f"{m.description}"))
    fields["metrics_extra"] = (dict[str, Any], Field(
        description="metrics that are not columns (contact phases, torque cut time, …)"))
    model: type[BaseModel] = create_model("RunPublic", __base__=_Public, **fields)
    model.__doc__ = "A run: its spec, status, parameters and metrics (see GET /registry)."
    return model


if TYPE_CHECKING:
    class RunPublic(_Public):
        """Typed as a plain model; the fields are built by :func:`_run_model`."""
else:
    RunPublic = _run_model()


class RunList(BaseModel):
    items: list[RunPublic]
    count: int = Field(description="Runs matching the filter, over all pages")
    next_cursor: str | None


def _wire_model(public: type[BaseModel], json_fields: frozenset[str]) -> type[BaseModel]:
    """``public`` read from a database row whose ``json_fields`` are still JSON text: each is
    parsed by pydantic (``Json[...]``, in Rust) and dumped as the value it holds, so that the
    answer's bytes are those of ``public`` built from the decoded row."""
    json_of: Any = Json  # Json[annotation] of a runtime annotation
    fields: dict[str, Any] = {name: (json_of[f.annotation] if name in json_fields
                                     else f.annotation, f)
                              for name, f in public.model_fields.items()}
    return create_model(f"{public.__name__}Wire", __base__=_Public, **fields)


_RUN_WIRE: Any = _wire_model(RunPublic, RUN_JSON_COLUMNS)
_RUN_LIST_WIRE = TypeAdapter(create_model(
    "RunListWire", items=(list[_RUN_WIRE], ...), count=(int, ...),
    next_cursor=(str | None, ...)))


def run_list_json(rows: list[dict[str, Any]], count: int, next_cursor: str | None) -> bytes:
    """The JSON of a :class:`RunList` of ``rows`` (a dict of columns per run, the JSON columns
    as their text: ``services.runs.list_page``), without building RunPublic objects: the
    bytes FastAPI sends for ``RunList(items=[RunPublic.model_validate(run), ...])``."""
    page = _RUN_LIST_WIRE.validate_python(
        {"items": rows, "count": count, "next_cursor": next_cursor})
    return _RUN_LIST_WIRE.dump_json(page)


def _no_nul(value: str | None) -> str | None:
    """Text without NUL, which PostgreSQL's text cannot store."""
    if value is not None and "\x00" in value:
        raise ValueError("must not contain a NUL character")
    return value


class RunAnnotation(BaseModel):
    model_config = ConfigDict(extra="forbid")
    tags: list[str] | None = None
    note: str | None = None

    _note = field_validator("note")(_no_nul)


class RunTagsBulk(BaseModel):
    """Add and remove tags on many runs at once: the runs of ``ids``, or every run ``filter``
    matches (the runs table's "select all N matching")."""

    model_config = ConfigDict(extra="forbid")
    ids: list[int] | None = Field(None, max_length=100_000, description="these runs, or…")
    filter: str | None = Field(None, max_length=2000, description="…every run it matches")
    add: list[str] = Field([], max_length=50, description="tags to add")
    remove: list[str] = Field([], max_length=50, description="tags to remove")


class RunTagsChanged(BaseModel):
    count: int = Field(description="how many runs the change reached")


class RunsDelete(BaseModel):
    """Delete many runs at once: the runs of ``ids``, or every run ``filter`` matches."""

    model_config = ConfigDict(extra="forbid")
    ids: list[int] | None = Field(None, max_length=10_000, description="these runs, or…")
    filter: str | None = Field(None, max_length=2000, description="…every run it matches")


class RunsDeleted(BaseModel):
    deleted: int = Field(description="how many runs were deleted")
    ids: list[int] = Field(description="their ids, ascending")


class SeriesJson(BaseModel):
    run_id: int
    sample_rate_hz: float
    decimate: int
    t_s: list[float]
    channels: dict[str, list[float]]


_SERIES_JSON = TypeAdapter(SeriesJson)


def series_json(run_id: int, sample_rate_hz: float, decimate: int, t_s: list[float],
                channels: dict[str, list[float]]) -> bytes:
    """The JSON of a :class:`SeriesJson`, dumped without validating its lists of floats one
    by one (they are floats: ``ndarray.tolist`` of float64): the bytes FastAPI sends for
    ``SeriesJson(...)``."""
    return _SERIES_JSON.dump_json(SeriesJson.model_construct(
        run_id=int(run_id), sample_rate_hz=float(sample_rate_hz), decimate=int(decimate),
        t_s=t_s, channels=channels))


class RigStatusPublic(BaseModel):
    mode: str
    connected: bool
    busy: bool
    estopped: bool
    k_link_n_per_m: float | None
    pressure_pa: float | None
    detail: str
    velocity_limit_rad_s: float = Field(description="HIC-derived VC limit (eq. 62)")
    hic_max: float
    queue_held: str | None = Field(None, description="why the queue holds (after an e-stop)")
    notes: list[str] = Field([], description="what the rig said; what could not be stored")
    answered_after_s: float | None = Field(None, description=(
        "an e-stop's answer: the time from the request's arrival at this server to its "
        "answer (the rigs' confirmations and the record) [s]"))


class TokenCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = Field(min_length=1, max_length=64)
    role: str = Field(pattern="^(viewer|operator|admin)$")

    @field_validator("name")
    @classmethod
    def _printable(cls, value: str) -> str:
        if any(ord(c) < 32 or ord(c) == 127 for c in value):
            raise ValueError("must not contain control characters (NUL, newline, …)")
        return value


class TokenPublic(_Public):
    id: int
    name: str
    role: str
    prefix: str
    created_at: datetime
    revoked_at: datetime | None


class TokenCreated(TokenPublic):
    token: str = Field(description="The secret; shown this once only")


class TokenList(BaseModel):
    items: list[TokenPublic]
    count: int


class Me(BaseModel):
    name: str
    role: str


class Message(BaseModel):
    message: str


class Health(BaseModel):
    status: str
    version: str


class FieldError(BaseModel):
    path: str = Field(description="Dotted path of the invalid field, e.g. items.0.v_max_rad_s")
    message: str
    position: int | None = Field(None, description="where in a filter's text the mistake is "
                                                   "(0-based), for errors of a filter")


class MetricPublic(BaseModel):
    name: str
    label: str
    unit: str = Field(description="as printed on an axis; '' for a dimensionless figure")
    kinds: list[str] = Field(description="the experiment kinds that produce it")
    description: str


class ParameterPublic(BaseModel):
    name: str
    label: str
    unit: str
    kinds: list[str]
    type: Literal["number", "integer", "enum", "string"]
    values: list[str] | None = Field(description="the allowed words of an enum, else null")


class StatesPublic(BaseModel):
    queue: list[str] = Field(description="a queue item's states")
    run: list[str] = Field(description="a run's statuses")


class RegistryPublic(BaseModel):
    """Every run metric and spec parameter, with labels and units (``vsl_lab.registry``)."""

    metrics: list[MetricPublic]
    parameters: list[ParameterPublic]
    states: StatesPublic


class ErrorBody(BaseModel):
    """Every error answer: a stable code for programs, a message a person can act on, and
    per-field details."""

    code: ErrorCode = Field(description="what went wrong, stable across versions and "
                                        "languages: match on this, not on the message "
                                        "(docs/api.md lists every code)")
    message: str
    errors: list[FieldError] = []
