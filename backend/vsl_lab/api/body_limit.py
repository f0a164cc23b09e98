"""Request bodies: a bound on the bytes actually received, and only valid Unicode in JSON text.

An ASGI middleware, so that it sees the body as the server hands it over: ``Content-Length``
(which may be absent, with ``Transfer-Encoding: chunked``, or lie) is only a shortcut for an
early 413; the bound that holds is the count of the bytes received. The body is read in full
(at most ``max_bytes``) before the application runs, so a refused body never reaches a route.

JSON allows escapes of lone UTF-16 surrogates (``"\\ud800"``) that are not Unicode text: they
cannot be stored or encoded as UTF-8. A body that may hold one is parsed here and refused with
a 422 naming the field, before any route sees it.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterator
from typing import Any

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from vsl_lab.errors import ErrorCode

_SURROGATE_ESCAPE = re.compile(rb"\\u[dD][89a-fA-F]")


async def _answer(send: Send, status: int, code: ErrorCode, message: str,
                  errors: list[dict[str, str]]) -> None:
    """An error answer shaped as the app's (``vsl_lab.schemas.ErrorBody``)."""
    body = json.dumps({"code": str(code), "message": message, "errors": errors}).encode()
    await send({"type": "http.response.start", "status": status, "headers": [
        (b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()),
        (b"connection", b"close")]})
    await send({"type": "http.response.body", "body": body})


def _not_unicode(value: Any, path: str = "") -> Iterator[str]:
    """Paths of the strings (keys included) in a parsed JSON value that are not valid Unicode."""
    stack = [(value, path)]
    while stack:
        node, where = stack.pop()
        if isinstance(node, str):
            try:
                node.encode("utf-8")
            except UnicodeEncodeError:
                yield where or "body"
        elif isinstance(node, dict):
            for key, item in node.items():
                child = f"{where}.{key}" if where else str(key)
                try:
                    key.encode("utf-8")
                except UnicodeEncodeError:
                    yield where or "body"
                    continue
                stack.append((item, child))
        elif isinstance(node, list):
            stack.extend((item, f"{where}.{i}" if where else str(i))
                         for i, item in enumerate(node))


def surrogate_paths(body: bytes) -> list[str]:
    """Where a JSON body holds text with lone surrogates; [] if none (or if it is not JSON)."""
    if not body:
        return []
    try:
        suspicious = _SURROGATE_ESCAPE.search(body) or json.detect_encoding(body) != "utf-8"
        if not suspicious:
            return []
        parsed = json.loads(body)
    except (ValueError, RecursionError):
        return []  # not JSON: the route's own parsing answers
    return sorted(set(_not_unicode(parsed)))


class BodyLimit:
    """Answers 413 once more than ``max_bytes`` of body arrive, and 422 for non-Unicode JSON."""

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app, self.max_bytes = app, max_bytes

    def _too_large(self) -> tuple[str, list[dict[str, str]]]:
        return (f"request body larger than {self.max_bytes} bytes; send at most "
                f"{self.max_bytes} bytes (split a large batch into several)",
                [{"path": "body", "message": f"at most {self.max_bytes} bytes"}])

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        framed = False  # without Content-Length or Transfer-Encoding there is no body
        for name, value in scope.get("headers", ()):
            if name == b"content-length" and value.strip().isdigit() and \
                    int(value) > self.max_bytes:
                await _answer(send, 413, ErrorCode.TOO_LARGE, *self._too_large())
                return
            framed = framed or name in (b"content-length", b"transfer-encoding")
        if not framed:
            await self.app(scope, receive, send)
            return
        chunks, size = [], 0
        while True:
            message = await receive()
            if message["type"] != "http.request":  # the client went away
                return
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > self.max_bytes:
                await _answer(send, 413, ErrorCode.TOO_LARGE, *self._too_large())
                return
            chunks.append(chunk)
            if not message.get("more_body", False):
                break
        body = b"".join(chunks)
        bad = surrogate_paths(body)
        if bad:
            await _answer(send, 422, ErrorCode.INVALID,
                          f"{bad[0]}: text must be valid Unicode; it holds a lone "
                          "surrogate escape such as \\ud800 (send UTF-8 text)",
                          [{"path": p, "message": "valid Unicode text (no lone surrogates)"}
                           for p in bad[:20]])
            return
        replayed = False

        async def replay() -> Message:
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        await self.app(scope, replay, send)
