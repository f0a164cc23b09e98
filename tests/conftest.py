"""Suite-wide hooks for running under pytest-xdist (``make test`` runs ``-n auto``).

- The numba cache is warmed once, in a subprocess, before the workers start
  (``tests/warm_numba.py``), so that they do not compile the same kernels side by side.
- A test that uses a module- or class-scoped fixture (a server, an emulator or a Dask cluster
  started once for its module) is put in that module's ``xdist_group``: with
  ``--dist loadgroup`` the module's tests run on one worker and the fixture starts once,
  while every other test is spread one by one.
- The tests that run fleets of processes on short leases share one group (``FLEETS``).
- Python bytecode is written and read again even where ``PYTHONDONTWRITEBYTECODE`` is set
  (it is, on this project's machines): otherwise every process the suite starts (servers,
  workers, emulators, CLI calls: hundreds) compiles the lab's modules from source again, and
  every process that collects the suite rewrites the asserts of its 500 modules again.
- After each test, the process-wide calibration cache is detached from that test's database:
  under xdist the order of tests differs from run to run, and a test that reads the model
  without starting an app must not read a database an earlier test dropped.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

sys.dont_write_bytecode = False  # the test modules imported after this one, and
os.environ.pop("PYTHONDONTWRITEBYTECODE", None)  # the processes the tests start


def pytest_configure(config: pytest.Config) -> None:
    if hasattr(config, "workerinput"):  # an xdist worker: the controller has warmed it
        return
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
group and run one after the other, beside the rest of the suite."""


TOGETHER = ("tests/security/test_fuzz_schemathesis.py",)
"""Modules whose last test reads what the others counted (a report): one worker for each."""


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


