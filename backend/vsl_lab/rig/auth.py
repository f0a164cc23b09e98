"""Authentication of the rig link: a shared secret and a mutual challenge–response handshake.

The device sends a fresh random nonce (``challenge``); the client answers in ``hello`` with its
own nonce and HMAC-SHA256(secret, client label ‖ device nonce ‖ client nonce); only then does
the device take the control lock and answer ``welcome`` with HMAC-SHA256(secret, device label ‖
client nonce ‖ device nonce), which the client checks before it uses the connection. Byte for
byte in docs/rig-protocol.md, "Authentication". The secret never travels; a recorded handshake
is useless against a new nonce.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import secrets
import time
from pathlib import Path
from typing import Any

from vsl_lab.rig.protocol import PROTOCOL_VERSION, FrameReader, FrameWriter, ProtocolError

SECRET_ENV = "VSL_LAB_RIG_SECRET"
SECRET_FILE_ENV = "VSL_LAB_RIG_SECRET_FILE"
MIN_SECRET_BYTES = 16
NONCE_BYTES = 32
HANDSHAKE_TIMEOUT_S = 2.0
"""The whole handshake (challenge to welcome) must complete within this [s]."""
CLIENT_LABEL = b"vsl-rig/2 client\x00"
DEVICE_LABEL = b"vsl-rig/2 device\x00"
_WHITESPACE = b" \t\r\n"


class Refused(ProtocolError):
    """The peer failed the handshake; ``code`` is the ``error`` frame's code."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code


def load_secret(value: str | None, path: str | os.PathLike[str] | None,
                value_name: str = SECRET_ENV, file_name: str = SECRET_FILE_ENV) -> bytes:
    """The shared secret from a value or a file (trailing spaces, tabs and newlines removed).

    Raises
    ------
    ValueError
        Neither or both given, the file unreadable, or fewer than 16 bytes.
    """
    if value and path:
        raise ValueError(f"set either {value_name} or {file_name}, not both")
    if path:
        try:
            raw = Path(path).read_bytes()
        except OSError as exc:
            raise ValueError(f"cannot read the rig secret file {file_name}={path}: "
                             f"{exc.strerror or exc}") from exc
        where = f"the file {path}"
    elif value:
        raw, where = value.encode(), value_name
    else:
        raise ValueError(f"no rig secret configured: set {file_name} to a file that holds it "
                         f"(or {value_name}); make one with: python -c \"import secrets; "
                         f"print(secrets.token_hex(32))\"")
    secret = raw.rstrip(_WHITESPACE)
    if len(secret) < MIN_SECRET_BYTES:
        raise ValueError(f"the rig secret in {where} has {len(secret)} bytes; it needs at least "
                         f"{MIN_SECRET_BYTES} (e.g. 64 hex digits from secrets.token_hex(32))")
    return secret


def client_proof(secret: bytes, device_nonce: bytes, client_nonce: bytes) -> bytes:
    return hmac.new(secret, CLIENT_LABEL + device_nonce + client_nonce, hashlib.sha256).digest()


def device_proof(secret: bytes, device_nonce: bytes, client_nonce: bytes) -> bytes:
    return hmac.new(secret, DEVICE_LABEL + client_nonce + device_nonce, hashlib.sha256).digest()


def _nonce(message: dict[str, Any], name: str = "nonce") -> bytes:
    value = message.get(name)
    if not isinstance(value, bytes) or len(value) != NONCE_BYTES:
        raise Refused("auth", f"'{name}' must be {NONCE_BYTES} bytes (msgpack bin)")
    return value


def _matches(expected: bytes, got: Any) -> bool:
    return isinstance(got, bytes) and hmac.compare_digest(expected, got)


def _next(reader: FrameReader, deadline: float, what: str) -> dict[str, Any]:
    message = reader.read(max(0.0, deadline - time.monotonic()))
    if message is None:
        raise Refused("auth", f"no {what} within {HANDSHAKE_TIMEOUT_S:g} s")
    return message


# -- device side -----------------------------------------------------------------------------
def send_challenge(writer: FrameWriter) -> bytes:
    """Send a fresh ``challenge``; returns its nonce."""
    nonce = secrets.token_bytes(NONCE_BYTES)
    writer.send({"type": "challenge", "protocol": PROTOCOL_VERSION, "nonce": nonce})
    return nonce


def check_hello(reader: FrameReader, secret: bytes, device_nonce: bytes,
                deadline: float) -> tuple[dict[str, Any], bytes]:
    """Wait for ``hello`` and check its version and proof; returns it and the client's nonce.

    Raises :class:`Refused` (``version`` or ``auth``) or :class:`ProtocolError`.
    """
    hello = _next(reader, deadline, "hello")
    if hello["type"] != "hello":
        raise Refused("auth", f"expected hello, got {hello['type']!r}")
    if hello.get("protocol") != PROTOCOL_VERSION:
        raise Refused("version", f"this rig speaks protocol {PROTOCOL_VERSION}, "
                                 f"got {hello.get('protocol')!r}")
    client_nonce = _nonce(hello)
    if not _matches(client_proof(secret, device_nonce, client_nonce), hello.get("proof")):
        raise Refused("auth", "authentication failed: the proof does not match this rig's "
                              "challenge and secret")
    return hello, client_nonce


# -- client side -----------------------------------------------------------------------------
def client_handshake(reader: FrameReader, writer: FrameWriter, secret: bytes, client: str,
                     timeout_s: float = HANDSHAKE_TIMEOUT_S) -> dict[str, Any]:
    """Answer the device's challenge and check its proof; returns the ``welcome``.

    Raises
    ------
    Refused
        The device refused us (its ``error`` code), or failed to prove it knows the secret.
    ProtocolError
        A protocol version mismatch or an unexpected frame.
    """
    deadline = time.monotonic() + timeout_s
    challenge = _next(reader, deadline, "challenge from the rig")
    _raise_if_error(challenge)
    if challenge["type"] != "challenge" or challenge.get("protocol") != PROTOCOL_VERSION:
        raise ProtocolError(f"protocol version mismatch: the rig speaks "
                            f"{challenge.get('protocol')!r}, this server {PROTOCOL_VERSION}")
    device_nonce = _nonce(challenge)
    client_nonce = secrets.token_bytes(NONCE_BYTES)
    writer.send({"type": "hello", "protocol": PROTOCOL_VERSION, "client": client,
                 "nonce": client_nonce,
                 "proof": client_proof(secret, device_nonce, client_nonce)})
    welcome = _next(reader, deadline, "welcome from the rig")
    _raise_if_error(welcome)
    if welcome["type"] != "welcome" or welcome.get("protocol") != PROTOCOL_VERSION:
        raise ProtocolError(f"protocol version mismatch: the rig speaks "
                            f"{welcome.get('protocol')!r}, this server {PROTOCOL_VERSION}")
    if not _matches(device_proof(secret, device_nonce, client_nonce), welcome.get("proof")):
        raise Refused("auth", "the rig did not prove that it knows the shared secret; "
                              "not using it")
    return welcome


def _raise_if_error(message: dict[str, Any]) -> None:
    if message["type"] == "error":
        raise Refused(str(message.get("code")), f"the rig refused the connection "
                                                f"({message.get('code')}): "
                                                f"{message.get('message')}")
