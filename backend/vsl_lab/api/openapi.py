"""The OpenAPI document for scripted users: operation ids ``tag-function`` and a bearer scheme.

A client generated from ``/api/v1/openapi.json`` then reads ``queue-submit_item`` rather than
FastAPI's ``submit_item_api_v1_queue_items_post``, and ``/docs`` has an *Authorize* button: the
routers read the token from the ``Authorization`` header (``api/deps.py``), which OpenAPI
describes as a security scheme, not as a header parameter (Swagger UI never sends one). A
sweep's ``field`` lists, per kind of experiment, the fields it may vary (``x-sweep-fields``,
also in its description), which the dashboard's sweep form offers.
"""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi
from fastapi.routing import APIRoute

from vsl_lab.registry import KINDS
from vsl_lab.sweeps import numeric_fields

BEARER = "bearer"
"""The security scheme's name in ``components.securitySchemes``."""


def operation_id(route: APIRoute) -> str:
    """``queue-submit_item``: the route's first tag, then its function's name."""
    tag = str(route.tags[0]) if route.tags else "api"
    return f"{tag.lower().replace('-', '_')}-{route.name}"


def _is_authorization(param: dict[str, Any]) -> bool:
    return param.get("in") == "header" and str(param.get("name", "")).lower() == "authorization"


def _secure(schema: dict[str, Any]) -> dict[str, Any]:
    """Operations that take the ``Authorization`` header require the bearer scheme instead."""
    schema.setdefault("components", {})["securitySchemes"] = {BEARER: {
        "type": "http", "scheme": "bearer", "bearerFormat": "vsl_… token",
        "description": "a token from 'vsl-lab token create' (or the first admin token that "
                       "'vsl-lab serve' prints): Authorization: Bearer vsl_…"}}
    for item in schema.get("paths", {}).values():
        for op in item.values():
            params = op.get("parameters", [])
            kept = [p for p in params if not _is_authorization(p)]
            if len(kept) == len(params):
                continue
            op["security"] = [{BEARER: []}]
            if kept:
                op["parameters"] = kept
            else:
                del op["parameters"]
    return schema


def _sweep_fields(schema: dict[str, Any]) -> dict[str, Any]:
    """``SweepSpec.field``: the numeric fields of each kind (what ``sweeps.expand`` accepts)."""
    field = schema.get("components", {}).get("schemas", {}).get("SweepSpec", {}) \
        .get("properties", {}).get("field")
    if field is not None:
        per_kind = {kind: list(numeric_fields(kind)) for kind in KINDS}
        field["x-sweep-fields"] = per_kind
        field["description"] = (f"{field.get('description', '')}; by kind: " + "; ".join(
            f"{kind}: {', '.join(names)}" for kind, names in per_kind.items()))
    return schema


def configure(app: FastAPI) -> None:
    """Make ``app.openapi()`` build the document with the bearer scheme and the sweepable
    fields (once, then cached).

    Call it after the routers are included; their operation ids come from
    ``generate_unique_id_function=operation_id`` given to ``FastAPI(...)``.
    """

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            app.openapi_schema = _sweep_fields(_secure(get_openapi(
                title=app.title, version=app.version, description=app.description,
                routes=app.routes, tags=app.openapi_tags, servers=app.servers)))
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]
