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


def test_make_tests_fleet_phase_runs_exactly_the_fleet_modules(tmp_path: Path) -> None:
    """The second phase names the fleet modules by path (so that it collects only them): the
    same modules as ``tests/conftest.py``'s ``FLEETS``, which marks them ``fleet``; the first
    phase leaves them out by that marker."""
    from tests.conftest import FLEETS

    plan = _plan(tmp_path, "test")
    phases = [line for line in plan if " -m pytest " in line]
    assert len(phases) == 2, plan
    assert '-m "not slow and not fleet"' in phases[0] and not phases[0].endswith(".py")
    assert '-m "fleet and not slow"' in phases[1]
    named = {word.rstrip("/") for word in phases[1].split() if word.startswith("tests/")}
    assert named == {path.rstrip("/") for path in FLEETS}
    assert all((ROOT / path).exists() for path in named)
