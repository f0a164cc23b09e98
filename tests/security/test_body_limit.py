"""The request-body bound holds on the bytes received, however the body is framed: chunked,
split into small TCP segments, or under a Content-Length that lies (real server process)."""

from __future__ import annotations

import json
import random

import pytest

from tests.security.conftest import chunked, raw_request
from tests.vsl_lab.conftest import ADMIN

API = "/api/v1"
LIMIT = 1_000_000
# a valid spec padded with whitespace to 4 MB: the old limit let it through and queued it
BIG = json.dumps({"kind": "impact"}).encode() + b" " * (4 * LIMIT)


def _head(path: str, *extra: str) -> bytes:
    lines = [f"POST {path} HTTP/1.1", "Host: 127.0.0.1", f"Authorization: Bearer {ADMIN}",
             "Content-Type: application/json", "Connection: close", *extra]
    return ("\r\n".join(lines) + "\r\n\r\n").encode()


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    from tests.vsl_lab.conftest import ServerProcess

    path = tmp_path_factory.mktemp("body")
    srv = ServerProcess(path / "lab.sqlite3", path / "server.log")
    try:
        srv.start()
        with srv.client() as c:
            c.post(f"{API}/queue/pause")
        yield srv
    finally:
        srv.stop()


def _queued(server) -> int:
    with server.client() as c:
        return int(c.get(f"{API}/queue/items").json()["count"])


@pytest.mark.parametrize("chunk", [65536, 4096, 997])
def test_a_chunked_body_over_the_limit_gets_413(server, chunk):
    before = _queued(server)
    status, body = raw_request(server.port, _head(f"{API}/queue/items",
                                                  "Transfer-Encoding: chunked"),
                               chunked(BIG, chunk))
    assert status == 413, body[:300]
    answer = json.loads(body)
    assert str(LIMIT) in answer["message"] and answer["errors"][0]["path"] == "body"
    assert _queued(server) == before


def test_a_chunked_body_split_at_random_points_and_delayed_gets_413(server):
    rng = random.Random(7)
    stream = b"".join(chunked(BIG[: LIMIT + 50_000], 3000))
    cuts = sorted(rng.sample(range(1, len(stream)), 300))
    pieces = [stream[a:b] for a, b in zip([0, *cuts], [*cuts, len(stream)], strict=True)]
    status, _ = raw_request(server.port, _head(f"{API}/queue/batch",
                                               "Transfer-Encoding: chunked"),
                            pieces, pause_s=0.001)
    assert status == 413


@pytest.mark.parametrize("declared", ["100", "1000000", "0"])
def test_a_lying_content_length_does_not_let_a_chunked_body_through(server, declared):
    """Content-Length beside Transfer-Encoding: chunked (request smuggling's classic) is
    either refused by the HTTP parser or bounded by the bytes read; never 2xx."""
    before = _queued(server)
    status, _ = raw_request(server.port, _head(f"{API}/queue/items", f"Content-Length: "
                                               f"{declared}", "Transfer-Encoding: chunked"),
                            chunked(BIG, 65536))
    assert status in (400, 413)
    assert _queued(server) == before


def test_a_content_length_above_the_limit_is_refused_before_the_body(server):
    status, body = raw_request(server.port, _head(f"{API}/queue/items",
                                                  f"Content-Length: {len(BIG)}"))
    assert status == 413 and b"at most" in body


def test_bodies_within_the_limit_still_work_in_every_framing(server):
    small = json.dumps({"kind": "impact"}).encode() + b" " * (LIMIT - 100)
    before = _queued(server)
    status, _ = raw_request(server.port, _head(f"{API}/queue/items",
                                               "Transfer-Encoding: chunked"),
                            chunked(small, 8192))
    assert status == 201
    status, _ = raw_request(server.port, _head(f"{API}/queue/items",
                                               f"Content-Length: {len(small)}"), [small])
    assert status == 201
    assert _queued(server) == before + 2
