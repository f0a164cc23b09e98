"""The sign-in limiter against a real server: forged X-Forwarded-For does not reset it, and it
never refuses a valid token, so guessing from a shared address cannot block E-STOP."""

from __future__ import annotations

import httpx

from tests.vsl_lab.conftest import ADMIN, auth

API = "/api/v1"
FORGED = ("X-Forwarded-For", "X-Real-IP", "Forwarded", "True-Client-IP", "X-Client-IP")


def _operator(srv) -> str:
    with srv.client() as c:
        r = c.post(f"{API}/tokens", json={"name": "alice", "role": "operator"})
        return str(r.json()["token"])


def _wrong(c: httpx.Client, i: int, forged: bool = True) -> int:
    name = FORGED[i % len(FORGED)]
    address = f"10.{i // 250}.{i % 250}.7"
    value = f"for={address}" if name == "Forwarded" else address
    headers = {**auth(f"vsl_wrong_token_{i:06d}"), **({name: value} if forged else {})}
    return c.get(f"{API}/queue/items", headers=headers).status_code


def test_forged_forwarded_headers_do_not_reset_the_limit(serve):
    srv = serve()
    with httpx.Client(base_url=srv.url, timeout=30) as c:
        codes = [_wrong(c, i) for i in range(60)]
    assert codes[:20] == [401] * 20
    assert codes[20:] == [429] * 40  # one TCP peer, whatever address the headers claim


def test_a_valid_operator_keeps_every_call_and_estop_after_wrong_tokens(serve):
    srv = serve()
    token = _operator(srv)
    with httpx.Client(base_url=srv.url, timeout=30) as c:
        codes = [_wrong(c, i, forged=False) for i in range(25)]
        assert codes[-1] == 429  # the address is throttled for wrong tokens ...
        ok = auth(token)  # ... but never for a valid one, from the same address
        assert c.get(f"{API}/queue", headers=ok).status_code == 200
        stop = c.post(f"{API}/rig/estop", headers=ok)
        assert stop.status_code == 200, stop.text
        assert stop.json()["estopped"] is True
        assert c.post(f"{API}/rig/reset", headers=ok).status_code == 200
        assert c.get(f"{API}/me", headers=auth(ADMIN)).status_code == 200
        assert _wrong(c, 99, forged=False) == 429  # and wrong tokens stay throttled


def test_behind_a_configured_proxy_each_forwarded_client_has_its_own_limit(serve):
    srv = serve(VSL_LAB_FORWARDED_ALLOW_IPS="127.0.0.1")
    with httpx.Client(base_url=srv.url, timeout=30) as c:
        def wrong(client_ip: str) -> int:
            return c.get(f"{API}/queue/items", headers={
                **auth("vsl_wrong_token_000000"), "X-Forwarded-For": client_ip}).status_code

        assert [wrong("10.0.0.1") for _ in range(21)][-1] == 429
        assert wrong("10.0.0.2") == 401  # another client behind the proxy
