"""Red team, issue 14: ``vsl-lab rig-emulator --truth FILE`` with files it cannot read.

Oracle: argparse's contract the command follows for every other bad truth file: exit status 2
and a message naming --truth, no traceback.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

SECRET = "vsl-lab-test-rig-secret-0123456789"


def _emulator(truth: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "VSL_LAB_RIG_SECRET": SECRET}
    return subprocess.run([sys.executable, "-m", "vsl_lab.cli", "rig-emulator", "--port", "0",
                           "--truth", str(truth)], capture_output=True, text=True, env=env,
                          timeout=60, check=False)


@pytest.mark.parametrize(("content", "defect"), [
    (b'{"params": {"payload_mass_kg": -1}}', False),
    (b'{"params": {"payload_mass_kg": [1]}}', False),
    (b"\xff\xfe\x00", True),
])
def test_a_bad_truth_file_is_a_usage_error(tmp_path: Path, content: bytes, defect: bool) -> None:
    """Was a defect for a file that is not UTF-8 (e.g. saved as UTF-16): RigModel.load catches only
    OSError and JSONDecodeError, so the UnicodeDecodeError escapes as a traceback.
    HOLDS for the others."""
    truth = tmp_path / "truth.json"
    truth.write_bytes(content)
    proc = _emulator(truth)
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-400:])
    assert "--truth" in proc.stderr and "Traceback" not in proc.stderr, proc.stderr[-400:]
