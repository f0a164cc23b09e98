"""``make serve`` installs only what serving needs; ``make test`` the test extras and ESLint
too (make's own plan, ``make -n``, in a copy of the repository's Makefile without a venv)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from tests.vsl_lab.conftest import ROOT


def _plan(tmp_path: Path, target: str) -> list[str]:
    if shutil.which("make") is None:
        pytest.skip("make is not installed")
    (tmp_path / "frontend_static").mkdir(exist_ok=True)
    shutil.copy(ROOT / "Makefile", tmp_path / "Makefile")
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    shutil.copy(ROOT / "frontend_static" / "package-lock.json",
                tmp_path / "frontend_static" / "package-lock.json")
    out = subprocess.run(["make", "-n", target], cwd=tmp_path, capture_output=True, text=True,
                         timeout=60, check=True)
    return out.stdout.splitlines()


def test_make_serve_installs_no_test_extras(tmp_path: Path) -> None:
    plan = _plan(tmp_path, "serve")
    pip = [line for line in plan if "pip install" in line and "-e" in line]
    npm = [line for line in plan if "npm ci" in line]
    assert pip and all("[test]" not in line for line in pip), plan
    assert npm and all("--omit=dev" in line for line in npm), plan
    assert any(line.endswith("vsl-lab serve") for line in plan)


def test_make_test_installs_the_test_extras_and_eslint(tmp_path: Path) -> None:
    plan = _plan(tmp_path, "test")
    assert any("pip install" in line and "'.[test]'" in line for line in plan), plan
    npm = [line for line in plan if "npm ci" in line]
    assert npm and all("--omit=dev" not in line for line in npm), plan
    assert any("pytest" in line for line in plan)


def test_make_test_runs_the_whole_fast_suite_in_one_pytest_with_the_groups(tmp_path: Path) -> None:
    """One pytest over all of ``tests/`` but the ``slow`` tests (nothing else is left out to get
    fast, issue 22), with ``--dist loadgroup``: the groups of ``tests/conftest.py`` (a module's
    shared server on one worker; the fleet tests one after the other) hold only under it. The
    same for ``make test-busy``."""
    for target in ("test", "test-busy"):
        runs = [line for line in _plan(tmp_path, target) if " -m pytest " in line]
        assert len(runs) == 1, runs
        words = runs[0].split()
        assert '-m "not slow"' in runs[0] and "--dist loadgroup" in runs[0], runs[0]
        assert not [w for w in words if w.startswith("tests") or w.startswith("--ignore")], words


def test_the_fleet_tests_are_one_group_on_one_worker(request: pytest.FixtureRequest) -> None:
    """The tests that run fleets of processes on leases of seconds (``FLEETS``) each get the
    ``fleet`` mark and the one xdist group ``fleets``: two of them side by side would starve each
    other's processes on two cores."""
    from tests.conftest import FLEETS, pytest_collection_modifyitems

    # xdist registers its mark; declared here too, for a run with -p no:xdist
    request.config.addinivalue_line("markers", "xdist_group: pytest-xdist's group of a test")

    class Item:
        def __init__(self, nodeid: str) -> None:
            self.nodeid, self.marks = nodeid, []

        def add_marker(self, mark: pytest.MarkDecorator) -> None:
            self.marks.append(mark.mark)

    items = [Item(f"{path.rstrip('/')}{'/test_x.py' if path.endswith('/') else ''}::test_a")
             for path in FLEETS]
    pytest_collection_modifyitems(items)  # type: ignore[arg-type]
    for item in items:
        names = {m.name for m in item.marks}
        groups = {m.args[0] for m in item.marks if m.name == "xdist_group"}
        assert names == {"fleet", "xdist_group"} and groups == {"fleets"}, item.nodeid
    assert all((ROOT / path).exists() for path in FLEETS)
