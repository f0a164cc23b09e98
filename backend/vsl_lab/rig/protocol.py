"""The rig wire protocol (docs/rig-protocol.md): length-prefixed msgpack frames over TCP."""

from __future__ import annotations

import socket
import struct
import threading
from typing import Any

import msgpack
import numpy as np

PROTOCOL_VERSION = 1
MAX_FRAME_BYTES = 1 << 20
"""Largest frame payload either side accepts [bytes]; larger ones close the connection."""
HEADER = struct.Struct(">I")
HEARTBEAT_INTERVAL_S = 0.02
"""Both sides send a heartbeat this often [s]."""

MESSAGE_TYPES = frozenset({
    "hello", "welcome", "error", "heartbeat", "status_request", "status", "configure",
    "configured", "start", "started", "rejected", "samples", "progress", "finished", "stop",
    "estop", "reset", "fault",
})


class ProtocolError(Exception):
    """A frame that breaks the protocol; the connection is closed after it."""


def encode(message: dict[str, Any]) -> bytes:
    """One frame: a 4-byte big-endian payload length, then the msgpack payload."""
    payload = msgpack.packb(message, use_bin_type=True)
    if len(payload) > MAX_FRAME_BYTES:
        raise ProtocolError(f"frame of {len(payload)} bytes exceeds {MAX_FRAME_BYTES}")
    return HEADER.pack(len(payload)) + payload


def _recv_exact(sock: socket.socket, n: int) -> bytes:
    chunks, got = [], 0
    while got < n:
        chunk = sock.recv(n - got)
        if not chunk:
            raise ConnectionError("the peer closed the connection" +
                                  (" inside a frame" if got else ""))
        chunks.append(chunk)
        got += len(chunk)
    return b"".join(chunks)


def read_frame(sock: socket.socket) -> dict[str, Any]:
    """Read one frame (blocking, subject to the socket's timeout) and check its shape.

    Raises
    ------
    ProtocolError
        Oversized, undecodable, or not a map with a known ``type``.
    ConnectionError
        The peer closed the connection (also mid-frame: a truncated frame).
    socket.timeout
        Nothing arrived within the socket's timeout (only before a frame starts matters).
    """
    (length,) = HEADER.unpack(_recv_exact(sock, HEADER.size))
    if length > MAX_FRAME_BYTES:
        raise ProtocolError(f"announced frame of {length} bytes exceeds {MAX_FRAME_BYTES}")
    payload = _recv_exact(sock, length)
    try:
        message = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except (ValueError, msgpack.ExtraData, msgpack.FormatError, msgpack.StackError,
            TypeError) as exc:
        raise ProtocolError(f"undecodable frame: {exc}") from exc
    if not isinstance(message, dict) or message.get("type") not in MESSAGE_TYPES:
        raise ProtocolError(f"a frame must be a map with a known 'type', got "
                            f"{str(message)[:80]!r}")
    return message


class FrameWriter:
    """Thread-safe writer of frames to a socket."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self._lock = threading.Lock()

    def send(self, message: dict[str, Any]) -> None:
        data = encode(message)
        with self._lock:
            self.sock.sendall(data)


def pack_samples(samples: np.ndarray) -> bytes:
    return np.ascontiguousarray(samples, dtype="<f4").tobytes()


def unpack_samples(data: bytes, n: int, n_channels: int) -> np.ndarray:
    if len(data) != 4 * n * n_channels:
        raise ProtocolError(f"samples frame holds {len(data)} bytes, expected "
                            f"{4 * n * n_channels} for {n} × {n_channels} float32")
    return np.frombuffer(data, dtype="<f4").reshape(n, n_channels)
