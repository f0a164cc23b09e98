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


def test_02_impact_test_prints_the_sweep_and_saves_the_figures(tmp_path):
    out = _run("02_impact_test.py", tmp_path)
    rows = [line.split() for line in out.splitlines()
            if line.startswith(("rigid ", "foam ")) and " at " not in line]
    assert {(r[0], r[1]) for r in rows} == {("rigid", "CSL"), ("rigid", "VSL"),
                                            ("foam", "CSL"), ("foam", "VSL")}
    assert "VSL/CSL" in out
    for name in ("fig15_17_impact_time_series.png", "fig16_18_hic_and_force_vs_speed.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
