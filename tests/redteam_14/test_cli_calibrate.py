"""Red team, issue 14: ``vsl-lab calibrate`` / ``vsl-lab calibrations`` against a real server
process, with bad input. Oracle: a non-zero exit, a one-line message naming what to change, no
traceback."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterator

import pytest

from tests.vsl_lab.conftest import ADMIN, ServerProcess


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    """One server for the module: every test sends a request it must refuse (nothing is
    written), so none sees another's traces."""
    tmp = tmp_path_factory.mktemp("cli-calibrate")
    srv = ServerProcess(tmp / "lab.sqlite3", tmp / "server.log")
    srv.start()
    yield srv
    srv.stop()


def _cli(server, *args: str, token: str = ADMIN) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "VSL_LAB_TOKEN": token}
    return subprocess.run([sys.executable, "-m", "vsl_lab.cli", *args, "--url", server.url],
                          capture_output=True, text=True, env=env, timeout=120, check=False)


@pytest.mark.parametrize(("args", "token", "needle"), [
    (("calibrate", "--runs", "1"), "vsl_not_a_real_token_0123456789abcdef", "token"),
    (("calibrate", "--runs", "1", "--fit", "warp_factor"), ADMIN, "warp_factor"),
    (("calibrate", "--filter", "kind = 'excitation'"), ADMIN, "no completed"),
    (("calibrations", "--activate", "99"), ADMIN, "99"),
    (("calibrations", "--show", "99"), ADMIN, "99"),
])
def test_bad_requests_end_in_a_message(server, args, token, needle):
    """HOLDS: a bad token, an unknown parameter, a filter matching nothing, an unknown id."""
    proc = _cli(server, *args, token=token)
    assert proc.returncode != 0, proc.stdout
    assert needle in proc.stderr and "Traceback" not in proc.stderr, proc.stderr[-500:]


def test_junk_in_runs_names_the_option(server):
    """Was a defect: `vsl-lab calibrate --runs 1,abc` says "invalid literal for int() with base 10:
    'abc'" without naming --runs (int() on the raw text in cmd_calibrate); expected: a usage
    error naming --runs."""
    proc = _cli(server, "calibrate", "--runs", "1,abc")
    assert proc.returncode != 0
    assert "--runs" in proc.stderr and "Traceback" not in proc.stderr, proc.stderr[-500:]
