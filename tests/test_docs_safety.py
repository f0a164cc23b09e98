"""docs/safety.md names, for every kind × phase, the tests that prove its bounds: each test and
file it names exists, and every kind of run has its rows."""

from __future__ import annotations

import re
from pathlib import Path

from vsl_lab.specs import SPEC_CLASSES

ROOT = Path(__file__).resolve().parents[1]
DOC = (ROOT / "docs" / "safety.md").read_text()


def test_every_test_the_table_names_exists() -> None:
    refs = re.findall(r"`(tests/[\w/]+\.py)(?:::(\w+))?`", DOC)
    assert len(refs) > 10
    for path, name in refs:
        source = (ROOT / path).read_text()
        assert not name or re.search(rf"def {name}\(", source), f"{path}::{name} is gone"


def test_every_kind_has_its_rows() -> None:
    rows = [line.split("|")[1].strip() for line in DOC.splitlines()
            if line.startswith("| ") and not line.startswith("| kind")]
    for kind in SPEC_CLASSES:
        assert kind in rows, f"docs/safety.md has no row for {kind}"
