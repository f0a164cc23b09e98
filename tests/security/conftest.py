"""The in-process app fixtures of tests/vsl_lab, shared here; real servers with extra settings;
a raw HTTP/1.1 client for what httpx will not send (forged, chunked, split, lying)."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

import pytest

from tests.vsl_lab.conftest import (  # noqa: F401
    ServerProcess,
    client,
    database_kind,
    database_url,
    postgres,
    postgres_template,
    settings,
    sqlite_template,
)


@pytest.fixture
def serve(tmp_path: Path) -> Iterator[Callable[..., ServerProcess]]:
    """``serve(VSL_LAB_X="…")`` starts ``vsl-lab serve`` with those settings; stopped after."""
    started: list[ServerProcess] = []

    def start(**env: str) -> ServerProcess:
        n = len(started)
        srv = ServerProcess(tmp_path / f"lab{n}.sqlite3", tmp_path / f"server{n}.log")
        srv.env.update(env)
        started.append(srv)  # first, so that a server that fails to start is stopped too
        srv.start()
        return srv

    yield start
    for srv in started:
        srv.stop()


def raw_request(port: int, head: bytes, pieces: Iterable[bytes] = (),
                pause_s: float = 0.0, timeout_s: float = 30.0) -> tuple[int, bytes]:
    """Send ``head`` and then each of ``pieces`` (in separate TCP segments, ``pause_s`` apart)
    while a thread reads the answer until the server closes the connection (send
    ``Connection: close``); returns its status and body. Sending stops quietly if the server
    closes the connection early (as it should after refusing a body)."""
    sock = socket.create_connection(("127.0.0.1", port), timeout=timeout_s)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    received = bytearray()

    def read() -> None:
        try:
            while chunk := sock.recv(65536):
                received.extend(chunk)
        except OSError:
            pass

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        sock.sendall(head)
        for piece in pieces:
            if pause_s:
                time.sleep(pause_s)
            sock.sendall(piece)
    except OSError:  # refused mid-body: the connection was closed or reset
        pass
    reader.join(timeout_s)  # (no half-close: uvicorn takes EOF for a full close)
    sock.close()
    text = bytes(received)
    assert text.startswith(b"HTTP/1.1 "), text[:200]
    return int(text[9:12]), text.split(b"\r\n\r\n", 1)[-1]


def chunked(body: bytes, size: int) -> Iterator[bytes]:
    """``body`` in the chunked transfer coding, ``size`` bytes a chunk, then the last chunk."""
    for i in range(0, len(body), size):
        part = body[i:i + size]
        yield f"{len(part):x}\r\n".encode() + part + b"\r\n"
    yield b"0\r\n\r\n"
