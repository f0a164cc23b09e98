"""The suite's own collection hook (``tests/conftest.py``): a costly module is left out only
when ``-m`` cannot select any of its tests, and the marks it is declared with are the marks
its tests carry."""

from __future__ import annotations

import ast
from pathlib import Path
from types import SimpleNamespace

import pytest

from tests import conftest

ROOT = Path(__file__).resolve().parents[1]


def _marks_in(source: str) -> set[str]:
    """Every ``pytest.mark.X`` the module names (its ``pytestmark`` and its decorators)."""
    return {node.attr for node in ast.walk(ast.parse(source))
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Attribute)
            and node.value.attr == "mark" and isinstance(node.value.value, ast.Name)
            and node.value.value.id == "pytest"}


@pytest.mark.parametrize("module", sorted(conftest.COSTLY_TO_COLLECT))
def test_a_costly_module_is_declared_with_exactly_the_marks_its_tests_carry(module: str) -> None:
    path = ROOT / module
    assert path.is_file(), module
    assert _marks_in(path.read_text()) == set(conftest.COSTLY_TO_COLLECT[module])
    assert not module.startswith(conftest.FLEETS)  # the hooks would add "fleet"
    for folder in path.relative_to(ROOT).parents:  # nor may a conftest add marks of its own
        hooks = ROOT / folder / "conftest.py"
        if folder != Path("tests") and folder != Path(".") and hooks.is_file():
            assert "add_marker" not in hooks.read_text(), hooks


@pytest.mark.parametrize(("expression", "collected"), [
    ("", True), ("fuzz", True), ("not slow and not fleet", True), ("fuzz or safety", True),
    ("safety", False), ("not fuzz", False), ("fuzz and safety", False), ("browser", False),
])
def test_the_fuzz_module_is_left_out_only_when_m_cannot_select_it(expression: str,
                                                                  collected: bool) -> None:
    config = SimpleNamespace(getoption=lambda name, default=None: expression)
    ignored = conftest.pytest_ignore_collect(
        ROOT / "tests" / "security" / "test_fuzz_schemathesis.py", config)  # type: ignore[arg-type]
    assert (ignored is not True) is collected
    assert conftest.pytest_ignore_collect(ROOT / "tests" / "test_waiting.py",
                                          config) is None  # type: ignore[arg-type]


def test_the_marks_are_read_from_decorators_and_pytestmark() -> None:
    source = ("import pytest\npytestmark = [pytest.mark.fuzz, pytest.mark.safety]\n"
              "@pytest.mark.slow\ndef test_x(): pass\n")
    assert _marks_in(source) == {"fuzz", "safety", "slow"}
