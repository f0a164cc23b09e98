"""/events against a real server: a revoked token's stream ends, streams have a lifetime after
which the client resumes with Last-Event-ID, and the number of open streams is bounded."""

from __future__ import annotations

import json
import socket
import threading
import time

import httpx
import pytest

from tests.vsl_lab.conftest import auth

API = "/api/v1"


class Reader:
    """Reads one event stream over a raw socket in a thread (HTTP/1.0, so the body is plain
    text until the server closes); ``lines`` grows, ``ended`` is set when the server ends it.
    ``close()`` drops the connection from the client's side at once."""

    def __init__(self, port: int, token: str, **headers: str) -> None:
        self.lines: list[str] = []
        self.status: int | None = None
        self.opened, self.ended = threading.Event(), threading.Event()
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=60)
        extra = "".join(f"{k}: {v}\r\n" for k, v in {**auth(token), **headers}.items())
        self.sock.sendall(f"GET {API}/events HTTP/1.0\r\nHost: x\r\n{extra}\r\n".encode())
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        assert self.opened.wait(30), "the stream did not open"

    def _run(self) -> None:
        buffer = b""
        try:
            while chunk := self.sock.recv(65536):
                buffer += chunk
                if self.status is None and b"\r\n\r\n" in buffer:
                    head, buffer = buffer.split(b"\r\n\r\n", 1)
                    self.status = int(head[9:12])
                    self.opened.set()
                if self.status is not None:
                    *done, buffer = buffer.split(b"\n")
                    self.lines += [line.decode() for line in done]
        except OSError:
            pass
        finally:
            self.opened.set()
            self.ended.set()

    def close(self) -> None:
        try:
            self.sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self.sock.close()


def _token(srv, role: str) -> tuple[int, str]:
    with srv.client() as c:
        r = c.post(f"{API}/tokens", json={"name": f"{role}-stream", "role": role}).json()
        return int(r["id"]), str(r["token"])


@pytest.fixture
def bounded(serve):
    return serve(VSL_LAB_MAX_EVENT_STREAMS="3", VSL_LAB_EVENT_STREAMS_RESERVED="0")


def test_a_revoked_tokens_stream_ends(bounded):
    token_id, token = _token(bounded, "viewer")
    reader = Reader(bounded.port, token)
    assert reader.status == 200
    time.sleep(1.0)
    assert not reader.ended.is_set()
    with bounded.client() as c:
        assert c.delete(f"{API}/tokens/{token_id}").status_code == 200
    assert reader.ended.wait(15), "the stream outlived its token's revocation"
    assert "event: auth" in reader.lines
    with httpx.Client(base_url=bounded.url) as c:  # and it cannot come back
        assert c.get(f"{API}/events", headers=auth(token)).status_code == 401


def test_open_streams_are_bounded_and_slots_come_back(bounded):
    _, token = _token(bounded, "viewer")
    readers = [Reader(bounded.port, token) for _ in range(3)]
    assert [r.status for r in readers] == [200] * 3
    with httpx.Client(base_url=bounded.url, timeout=30) as c:
        with c.stream("GET", f"{API}/events", headers=auth(token)) as full:
            assert full.status_code == 503
            assert int(full.headers["retry-after"]) >= 1
            assert "VSL_LAB_MAX_EVENT_STREAMS" in json.loads(full.read())["message"]
    readers[0].close()  # a client that vanishes without a goodbye frees its slot
    deadline = time.monotonic() + 15
    with httpx.Client(base_url=bounded.url, timeout=30) as c:
        while (r := c.get(f"{API}/events", headers=auth(token),
                          params={"max_seconds": 0.2})).status_code == 503:
            assert time.monotonic() < deadline, "the vanished client's slot never came back"
            time.sleep(0.1)
        assert r.status_code == 200
    for reader in readers[1:]:
        reader.close()


def test_a_stream_ends_after_its_lifetime_and_resumes_with_last_event_id(serve):
    srv = serve(VSL_LAB_EVENT_STREAM_MAX_S="2")
    _, token = _token(srv, "operator")
    with srv.client() as c:
        c.post(f"{API}/queue/pause")
    reader = Reader(srv.port, token)
    assert reader.ended.wait(30), "a stream without max_seconds never ended"
    with srv.client() as c:  # events published while no stream is open
        c.post(f"{API}/queue/resume")
        c.post(f"{API}/queue/pause")
    ids = [int(line[4:]) for line in reader.lines if line.startswith("id: ")]
    last = ids[-1] if ids else 0
    resumed = Reader(srv.port, token, **{"Last-Event-ID": str(last)})
    assert resumed.ended.wait(30)
    data = [line for line in resumed.lines if line.startswith("data: ")]
    assert any('"paused": false' in d for d in data) and any('"paused": true' in d for d in data)
    assert all(int(line[4:]) > last for line in resumed.lines if line.startswith("id: "))
