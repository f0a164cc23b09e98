"""Errors a user can cause, each with an HTTP status, a stable code and a message a person can
act on.

Every error answer of the API is ``{"code", "message", "errors"}``: ``code`` is one of
:class:`ErrorCode` (listed with its status and meaning in ``docs/api.md``), for programs;
``message`` says what to change, for people; ``errors`` names the fields.
"""

from __future__ import annotations

from enum import StrEnum
from typing import Any


class ErrorCode(StrEnum):
    """The stable, machine-readable codes of error answers (``docs/api.md`` lists each)."""

    BAD_REQUEST = "bad_request"
    UNAUTHORIZED = "unauthorized"
    FORBIDDEN = "forbidden"
    NOT_FOUND = "not_found"
    METHOD_NOT_ALLOWED = "method_not_allowed"
    CONFLICT = "conflict"
    NOT_COMPLETED = "not_completed"
    TOO_LARGE = "too_large"
    INVALID = "invalid"
    INTERLOCK_REFUSED = "interlock_refused"
    TOO_MANY_REQUESTS = "too_many_requests"
    BUDGET_EXCEEDED = "budget_exceeded"
    INTERNAL = "internal"
    UNAVAILABLE = "unavailable"
    RIG_UNCONFIRMED = "rig_unconfirmed"


_BY_STATUS = {400: ErrorCode.BAD_REQUEST, 401: ErrorCode.UNAUTHORIZED,
              403: ErrorCode.FORBIDDEN, 404: ErrorCode.NOT_FOUND,
              405: ErrorCode.METHOD_NOT_ALLOWED, 409: ErrorCode.CONFLICT,
              413: ErrorCode.TOO_LARGE, 422: ErrorCode.INVALID,
              429: ErrorCode.TOO_MANY_REQUESTS, 500: ErrorCode.INTERNAL,
              503: ErrorCode.UNAVAILABLE}


def code_for_status(status: int) -> ErrorCode:
    """The general code of an HTTP error ``status``: ``bad_request`` for a 4xx and
    ``internal`` for a 5xx that have none of their own."""
    return _BY_STATUS.get(status, ErrorCode.INTERNAL if status >= 500 else ErrorCode.BAD_REQUEST)


class LabError(Exception):
    """Base of the application's errors; ``status`` is the HTTP status code, ``code`` the
    stable code of the answer (a subclass that sets only ``status`` gets that status's code;
    ``code=`` overrides it for one error where a client must tell cases apart)."""

    status = 400
    code = ErrorCode.BAD_REQUEST

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "status" in cls.__dict__ and "code" not in cls.__dict__:
            cls.code = code_for_status(cls.status)

    def __init__(self, message: str, errors: list[dict[str, Any]] | None = None,
                 code: ErrorCode | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.errors = errors or []
        if code is not None:
            self.code = code


class NotFound(LabError):
    status = 404
    code = ErrorCode.NOT_FOUND


class Conflict(LabError):
    """The item's state does not allow the action."""

    status = 409
    code = ErrorCode.CONFLICT


class Invalid(LabError):
    """Invalid input; ``errors`` lists ``{"path": ..., "message": ...}`` per field. A spec the
    safety interlock refuses carries ``code=ErrorCode.INTERLOCK_REFUSED``."""

    status = 422
    code = ErrorCode.INVALID


class Unauthorized(LabError):
    status = 401
    code = ErrorCode.UNAUTHORIZED


class Forbidden(LabError):
    status = 403
    code = ErrorCode.FORBIDDEN


class TooManyRequests(LabError):
    """Too many failed sign-ins (429); a token past its budget is ``budget_exceeded``."""

    status = 429
    code = ErrorCode.TOO_MANY_REQUESTS


class Unavailable(LabError):
    """The rig (or a bound of the server) cannot serve this now; the message says what to do.
    An e-stop the rig did not confirm carries ``code=ErrorCode.RIG_UNCONFIRMED``."""

    status = 503
    code = ErrorCode.UNAVAILABLE
