"""The rig wire protocol (docs/rig-protocol.md): length-prefixed msgpack frames over TCP."""

from __future__ import annotations

import selectors
import socket
import struct
import threading
import time
from typing import Any

import msgpack
import numpy as np

PROTOCOL_VERSION = 2
MAX_FRAME_BYTES = 1 << 20
"""Largest frame payload either side accepts [bytes]; larger ones close the connection."""
HEADER = struct.Struct(">I")
HEARTBEAT_INTERVAL_S = 0.02
"""Both sides send a heartbeat this often [s]."""
SEND_TIMEOUT_S = 5.0
"""A frame that cannot be handed to the kernel in this long breaks the connection [s]."""

MESSAGE_TYPES = frozenset({
    "challenge", "hello", "welcome", "error", "heartbeat", "status_request", "status",
    "configure", "configured", "start", "started", "rejected", "samples", "progress",
    "finished", "stop", "estop", "estopped", "reset", "fault",
})


class ProtocolError(Exception):
    """A frame that breaks the protocol; the connection is closed after it."""


def encode(message: dict[str, Any]) -> bytes:
    """One frame: a 4-byte big-endian payload length, then the msgpack payload."""
    payload = msgpack.packb(message, use_bin_type=True)
    if len(payload) > MAX_FRAME_BYTES:
        raise ProtocolError(f"frame of {len(payload)} bytes exceeds {MAX_FRAME_BYTES}")
    return HEADER.pack(len(payload)) + payload


def decode(payload: bytes) -> dict[str, Any]:
    """A frame's payload as a message; :class:`ProtocolError` unless a map with a known type."""
    try:
        message = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except (ValueError, msgpack.ExtraData, msgpack.FormatError, msgpack.StackError,
            TypeError) as exc:
        raise ProtocolError(f"undecodable frame: {exc}") from exc
    if not isinstance(message, dict) or message.get("type") not in MESSAGE_TYPES:
        raise ProtocolError(f"a frame must be a map with a known 'type', got "
                            f"{str(message)[:80]!r}")
    return message


class FrameReader:
    """Reads frames from a socket, keeping a partly received frame across timeouts.

    A frame may arrive in any number of pieces with any delay between them; :meth:`read`
    returns ``None`` when no *complete* frame arrived in time and keeps the bytes it has.
    The socket's own timeout is not used for waiting (it bounds the writers' ``sendall``).
    """

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self._buf = bytearray()
        self._selector = selectors.DefaultSelector()
        self._selector.register(sock, selectors.EVENT_READ)

    @property
    def pending_bytes(self) -> int:
        """Bytes of a frame received but not complete yet."""
        return len(self._buf)

    def read(self, timeout_s: float) -> dict[str, Any] | None:
        """The next complete frame, or ``None`` if none completed within ``timeout_s``.

        Raises
        ------
        ProtocolError
            Oversized (as soon as the length is known), undecodable, or not a map with a
            known ``type``.
        ConnectionError
            The peer closed the connection (also mid-frame: a truncated frame).
        """
        deadline = time.monotonic() + timeout_s
        while True:
            message = self._take()
            if message is not None:
                return message
            remaining = deadline - time.monotonic()
            if not self._selector.select(max(0.0, remaining)):
                return None
            try:
                chunk = self.sock.recv(1 << 16)
            except (BlockingIOError, TimeoutError, InterruptedError):
                continue
            if not chunk:
                raise ConnectionError("the peer closed the connection" +
                                      (" inside a frame" if self._buf else ""))
            self._buf += chunk

    def _take(self) -> dict[str, Any] | None:
        if len(self._buf) < HEADER.size:
            return None
        (length,) = HEADER.unpack_from(self._buf)
        if length > MAX_FRAME_BYTES:
            raise ProtocolError(f"announced frame of {length} bytes exceeds {MAX_FRAME_BYTES}")
        end = HEADER.size + length
        if len(self._buf) < end:
            return None
        payload = bytes(self._buf[HEADER.size:end])
        del self._buf[:end]
        return decode(payload)

    def close(self) -> None:
        self._selector.close()


class FrameWriter:
    """Thread-safe writer of frames to a socket.

    A send that fails part-way would leave the peer out of frame sync, so after the first
    failure the writer is broken: it shuts the socket down and every later send raises.
    """

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self._lock = threading.Lock()
        self._broken: str | None = None

    def send(self, message: dict[str, Any]) -> None:
        data = encode(message)
        with self._lock:
            if self._broken is not None:
                raise ConnectionError(f"the connection is broken ({self._broken})")
            try:
                self.sock.sendall(data)
            except OSError as exc:
                self._broken = str(exc) or type(exc).__name__
                try:
                    self.sock.shutdown(socket.SHUT_RDWR)
                except OSError:
                    pass
                raise


def prepare_socket(sock: socket.socket) -> None:
    """Nagle off, and a timeout that only bounds sends (readers wait with a selector)."""
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    sock.settimeout(SEND_TIMEOUT_S)


def pack_samples(samples: np.ndarray) -> bytes:
    return np.ascontiguousarray(samples, dtype="<f4").tobytes()


def unpack_samples(data: bytes, n: int, n_channels: int) -> np.ndarray:
    if not isinstance(data, bytes) or len(data) != 4 * n * n_channels:
        got = len(data) if isinstance(data, bytes) else type(data).__name__
        raise ProtocolError(f"samples frame holds {got} bytes, expected "
                            f"{4 * n * n_channels} for {n} × {n_channels} float32")
    return np.frombuffer(data, dtype="<f4").reshape(n, n_channels)
