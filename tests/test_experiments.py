"""The numbered experiment scripts run and say what the paper says (STYLE.md, habit 12)."""

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _run(script: str, tmp_path: Path, *args: str) -> str:
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, str(ROOT / "experiments" / script), "--out",
                           str(tmp_path), *args], capture_output=True, text=True, env=env,
                          timeout=600, check=False)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def test_01_motion_test_prints_the_table_and_saves_the_figure(tmp_path):
    out = _run("01_motion_test.py", tmp_path, "--seeds", "1")
    rows = {line.split()[0]: line for line in out.splitlines()
            if line.startswith(("PD ", "PDESO ", "PDESODF "))}
    assert set(rows) == {"PD", "PDESO", "PDESODF"}
    assert "ψ [mm]" in out
    png = tmp_path / "fig14_motion_test.png"
    assert png.stat().st_size > 10_000
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
