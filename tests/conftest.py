"""Suite-wide hooks for running under pytest-xdist (``make test`` runs ``-n auto``).

- The numba cache is warmed once, in a subprocess, before the workers start
  (``tests/warm_numba.py``), so that they do not compile the same kernels side by side.
- A test that uses a module- or class-scoped fixture (a server, an emulator or a Dask cluster
  started once for its module) is put in that module's ``xdist_group``: with
  ``--dist loadgroup`` the module's tests run on one worker and the fixture starts once,
  while every other test is spread one by one.
- The tests that run fleets of processes on short leases share one group (``FLEETS``): they
  run one after the other on one worker, beside the rest of the suite on the other.
- A module that is costly to collect is not collected when ``-m`` cannot select any of its
  tests (``COSTLY_TO_COLLECT``: the schemathesis module, left out of ``pytest -m safety``).
- Python bytecode is written and read again even where ``PYTHONDONTWRITEBYTECODE`` is set
  (it is, on this project's machines): otherwise every process the suite starts (servers,
  workers, emulators, CLI calls: hundreds) compiles the lab's modules from source again, and
  every process that collects the suite rewrites the asserts of its 500 modules again.
- Hypothesis has no deadline: its default (200 ms per example) is a wall-clock assert, and
  an example that first loads a compiled kernel from numba's cache (0.2-0.4 s) or runs on a
  busy machine failed it.
- After each test, the process-wide calibration cache is detached from that test's database:
  under xdist the order of tests differs from run to run, and a test that reads the model
  without starting an app must not read a database an earlier test dropped.
"""

from __future__ import annotations

import functools
import itertools
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from hypothesis import settings

ROOT = Path(__file__).resolve().parents[1]

settings.register_profile("vsl-lab", deadline=None)
settings.load_profile("vsl-lab")  # no wall-clock deadline per example (see the list above)

sys.dont_write_bytecode = False  # the test modules imported after this one, and
os.environ.pop("PYTHONDONTWRITEBYTECODE", None)  # the processes the tests start


def _dist_given(config: pytest.Config) -> bool:
    args = [*config.invocation_params.args, *os.environ.get("PYTEST_ADDOPTS", "").split()]
    return any(a == "--dist" or a.startswith("--dist=") for a in args)


def pytest_configure(config: pytest.Config) -> None:
    if hasattr(config, "workerinput"):  # an xdist worker: the controller has warmed it
        return
    if getattr(config.option, "dist", "no") == "load" and not _dist_given(config):
        # `pytest -n N` alone means xdist's --dist load, which ignores the groups below
        config.option.dist = "loadgroup"
    if not config.getoption("numprocesses", None) or config.getoption("collectonly"):
        return
    env = {**os.environ}
    backend = str(ROOT / "backend")
    env["PYTHONPATH"] = os.pathsep.join(p for p in (env.get("PYTHONPATH"), backend) if p)
    subprocess.run([sys.executable, "-m", "tests.warm_numba"], cwd=ROOT, env=env, check=True,
                   timeout=600)


FLEETS = ("tests/redteam_12/", "tests/vsl_lab/test_processes.py",
          "tests/reliability/test_kill_loop.py")
"""Tests that run several server and worker processes on short leases (seconds): two of them
side by side on two cores starve each other's processes into lost leases, so they share one
group and run one after the other, beside the rest of the suite (``make test`` runs them in its
one pytest; until 6d14acf they ran alone after it, ``-n 0``, which cost about 1.5 minutes)."""


TOGETHER = ("tests/security/test_fuzz_schemathesis.py",)
"""Modules whose last test reads what the others counted (a report): one worker for each."""


COSTLY_TO_COLLECT = {"tests/security/test_fuzz_schemathesis.py": frozenset({"fuzz"})}
"""Modules whose collection is costly, with the only marks of this suite (``pyproject.toml``'s
markers) that their tests carry (``test_suite_hooks.py`` reads each module to check it): the
schemathesis module starts a lab and builds its ~10,000 cases when it is collected (about 9 s
of CPU in each xdist worker). :func:`pytest_ignore_collect` leaves such a module out when
``-m`` cannot select any of its tests (``pytest -m safety``)."""


@functools.cache
def suite_marks() -> frozenset[str]:
    """The marks this suite declares (``pyproject.toml``; plugins add their own, e.g.
    hypothesis's and xdist's ``xdist_group``)."""
    with (ROOT / "pyproject.toml").open("rb") as f:
        markers = tomllib.load(f)["tool"]["pytest"]["ini_options"]["markers"]
    return frozenset(line.split(":", 1)[0].strip() for line in markers)


def pytest_ignore_collect(collection_path: Path, config: pytest.Config) -> bool | None:
    path = collection_path.resolve()
    marks = COSTLY_TO_COLLECT.get(path.relative_to(ROOT).as_posix()) \
        if path.is_relative_to(ROOT) else None
    expression = config.getoption("markexpr", "")
    if marks is None or not expression:
        return None
    from _pytest.mark.expression import Expression  # pytest's own -m grammar

    compiled = Expression.compile(expression)
    named: set[str] = set()
    compiled.evaluate(lambda name, /, **kwargs: named.add(name) or False)
    # marks that are not this suite's (hypothesis's, xdist_group, a plugin's) may be on the
    # module's tests or not: leave the module out only if no combination of them selects it
    unknown = sorted(named - suite_marks())
    for present in itertools.product((False, True), repeat=len(unknown)):
        extra = {name for name, on in zip(unknown, present, strict=True) if on}
        if compiled.evaluate(functools.partial(_has, marks | extra)):
            return None
    return True


def _has(marks: frozenset[str] | set[str], name: str, /, **kwargs: object) -> bool:
    return name in marks and not kwargs


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if item.nodeid.startswith(TOGETHER):
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::", 1)[0]))
            continue
        if item.nodeid.startswith(FLEETS):
            item.add_marker(pytest.mark.fleet)
            item.add_marker(pytest.mark.xdist_group("fleets"))
            continue
        info = getattr(item, "_fixtureinfo", None)
        if info is None:
            continue
        scopes = {d.scope for defs in info.name2fixturedefs.values() for d in defs}
        if scopes & {"module", "class", "package"}:
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::", 1)[0]))


