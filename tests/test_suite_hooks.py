"""The suite's own hooks (``tests/conftest.py``): a costly module is left out only when ``-m``
cannot select any of its tests, the marks it is declared with are the only marks of this suite
its source names, and ``pytest -n N`` keeps the suite's xdist groups."""

from __future__ import annotations

import re
from pathlib import Path
from types import SimpleNamespace

import pytest

from tests import conftest

ROOT = Path(__file__).resolve().parents[1]
FUZZ = ROOT / "tests" / "security" / "test_fuzz_schemathesis.py"


def _named_marks(source: str, marks: set[str]) -> set[str]:
    """Which of ``marks`` the source names anywhere, as a word: ``pytest.mark.safety``,
    ``mark.safety`` after ``from pytest import mark``, ``getattr(pytest.mark, "safety")``,
    ``Mark("safety", ...)``, even a comment (which makes this check fail on the safe side)."""
    return {m for m in marks if re.search(rf"\b{re.escape(m)}\b", source)}


def test_the_suite_marks_are_pyprojects() -> None:
    assert {"fuzz", "safety", "slow", "fleet", "browser"} <= conftest.suite_marks()
    assert not {"hypothesis", "xdist_group", "parametrize"} & conftest.suite_marks()


@pytest.mark.parametrize("module", sorted(conftest.COSTLY_TO_COLLECT))
def test_a_costly_module_names_no_mark_of_the_suite_but_its_declared_ones(module: str) -> None:
    path = ROOT / module
    assert path.is_file(), module
    declared = set(conftest.COSTLY_TO_COLLECT[module])
    assert _named_marks(path.read_text(), set(conftest.suite_marks())) == declared, (
        f"{module} names marks of the suite it is not declared with in conftest.py's "
        "COSTLY_TO_COLLECT: declare them there (or the module drops out of `pytest -m` runs "
        "that select them)")
    assert not module.startswith(conftest.FLEETS)  # the hooks would add "fleet"
    for folder in path.relative_to(ROOT).parents:  # nor may a conftest add marks of its own
        hooks = ROOT / folder / "conftest.py"
        if folder not in (Path("tests"), Path(".")) and hooks.is_file():
            assert "add_marker" not in hooks.read_text(), hooks


@pytest.mark.parametrize("source", [
    "import pytest\n@pytest.mark.safety\ndef test_x(): pass\n",
    "from pytest import mark\n@mark.safety\ndef test_x(): pass\n",
    "import pytest\npytestmark = getattr(pytest.mark, 'safety')\n",
    "import pytest\npytestmark = pytest.MarkDecorator(pytest.Mark('safety', (), {}))\n",
])
def test_a_safety_mark_is_seen_however_it_is_spelled(source: str) -> None:
    assert _named_marks(source, {"fuzz", "safety", "slow"}) == {"safety"}


@pytest.mark.parametrize(("expression", "collected"), [
    ("", True), ("fuzz", True), ("not slow and not fleet", True), ("fuzz or safety", True),
    # marks that are not the suite's: hypothesis's own, the conftest's xdist_group
    ("hypothesis", True), ("xdist_group", True), ("safety or hypothesis", True),
    ("not hypothesis", True),
    ("safety", False), ("not fuzz", False), ("fuzz and safety", False), ("browser", False),
    ("safety and hypothesis", False), ("fuzz(key=1)", False),
])
def test_the_fuzz_module_is_left_out_only_when_m_cannot_select_it(expression: str,
                                                                  collected: bool) -> None:
    config = SimpleNamespace(getoption=lambda name, default=None: expression)
    ignored = conftest.pytest_ignore_collect(FUZZ, config)  # type: ignore[arg-type]
    assert (ignored is not True) is collected
    assert conftest.pytest_ignore_collect(ROOT / "tests" / "test_waiting.py",
                                          config) is None  # type: ignore[arg-type]


@pytest.mark.parametrize(("args", "dist", "want"), [
    ((), "load", "loadgroup"),  # `pytest -n 2`: xdist made it "load"
    (("--dist", "load"), "load", "load"), (("--dist=each",), "each", "each"),
    ((), "no", "no"),
])
def test_pytest_n_alone_keeps_the_groups(args: tuple[str, ...], dist: str, want: str,
                                         monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("PYTEST_ADDOPTS", raising=False)
    config = SimpleNamespace(invocation_params=SimpleNamespace(args=("-n", "2", *args)),
                             option=SimpleNamespace(dist=dist, numprocesses=None),
                             getoption=lambda name, default=None: None)
    conftest.pytest_configure(config)  # type: ignore[arg-type]
    assert config.option.dist == want
