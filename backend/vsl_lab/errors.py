"""Errors a user can cause, each with an HTTP status and a message a person can act on."""

from __future__ import annotations

from typing import Any


class LabError(Exception):
    """Base of the application's errors; ``status`` is the HTTP status code."""

    status = 400

    def __init__(self, message: str, errors: list[dict[str, Any]] | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.errors = errors or []


class NotFound(LabError):
    status = 404


class Conflict(LabError):
    """The item's state does not allow the action."""

    status = 409


class Invalid(LabError):
    """Invalid input; ``errors`` lists ``{"path": ..., "message": ...}`` per field."""

    status = 422


class Unauthorized(LabError):
    status = 401


class Forbidden(LabError):
    status = 403


class TooManyRequests(LabError):
    status = 429


class Unavailable(LabError):
    """The rig (or a bound of the server) cannot serve this now; the message says what to do."""

    status = 503
