"""Every mistake of a filter is reported, each at its position: seeded random filters of good
and broken conditions, where the test knows where it put each mistake."""

from __future__ import annotations

import random

import pytest
from fastapi.testclient import TestClient

from vsl_lab import filters
from vsl_lab.errors import Invalid

GOOD = ["hic15 < 20", "kind = 'impact'", "controller in ('PD', 'PDESO')", "tag = 'a'",
        "covering != 'foam'", "seed >= 3", "created_at >= '2026-12-01'"]
# (condition, offset of the mistake inside it, words of the message)
BAD = [("colour = 'red'", 0, "unknown field 'colour'"),
       ("controller = 'PDX'", 13, "controller has no value 'PDX'"),
       ("hic15 < 'high'", 8, "hic15 is a number"),
       ("kind < 'motion'", 5, "compare it with =, != or in"),
       ("covering in ('foam', 'wood')", 21, "covering has no value 'wood'"),
       ("seed = null2", 7, "expected a value"),  # null2 is a word, not a value
       ("kind = motion", 7, "expected a value"),
       ("hic15 <# 3", 7, "unexpected character '#'"),
       ("created_at > 'soon'", 13, "ISO 8601")]


def _filter(rng: random.Random) -> tuple[str, list[tuple[int, str]]]:
    parts, mistakes, pos = [], [], 0
    for i in range(rng.randint(1, 6)):
        if i:
            joiner = rng.choice([" and ", " or "])
            parts.append(joiner)
            pos += len(joiner)
        if rng.random() < 0.5:
            text, at, says = rng.choice(BAD)
            mistakes.append((pos + at, says))
        else:
            text = rng.choice(GOOD)
        parts.append(text)
        pos += len(text)
    return "".join(parts), mistakes


@pytest.mark.parametrize("seed", range(300))
def test_every_mistake_is_named_at_its_position(seed):
    text, mistakes = _filter(random.Random(seed))
    if not mistakes:
        assert filters.parse(text) is not None
        return
    with pytest.raises(Invalid) as exc:
        filters.parse(text)
    errors = exc.value.errors
    assert [e["position"] for e in errors] == [p for p, _ in mistakes], text
    for e, (_, says) in zip(errors, mistakes, strict=True):
        assert e["path"] == "filter" and says in e["message"], (text, e)
        assert f"position {e['position']}" in e["message"], e
    if len(mistakes) > 1:
        assert exc.value.message.startswith(f"{len(mistakes)} errors in the filter: ")
    for _, says in mistakes:
        assert says in exc.value.message


def test_a_broken_list_and_an_unclosed_parenthesis_are_both_named():
    with pytest.raises(Invalid) as exc:
        filters.parse("(kind in ('motion' 'impact') or hic15 < 1 and colour = 1")
    positions = [e["position"] for e in exc.value.errors]
    assert positions == [0, 19, 46], exc.value.message
    assert "never closed" in exc.value.message and "expected ',' or ')'" in exc.value.message


def test_at_most_max_errors_are_listed():
    text = " and ".join(["colour = 1"] * (filters.MAX_ERRORS + 5))
    with pytest.raises(Invalid) as exc:
        filters.parse(text)
    assert len(exc.value.errors) == filters.MAX_ERRORS
    assert exc.value.message.endswith("and 5 more")


def test_the_api_lists_every_error_with_its_position(client: TestClient) -> None:
    r = client.get("/api/v1/runs", params={"filter": "hic15 < 'x' and colour = 1"})
    assert r.status_code == 422
    body = r.json()
    assert [(e["path"], e["position"]) for e in body["errors"]] == [("filter", 8),
                                                                   ("filter", 16)]
    assert body["message"].startswith("2 errors in the filter: 1) hic15 is a number")
