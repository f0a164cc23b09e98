"""The numbered experiment scripts run and print the paper's findings (STYLE.md, habit 12)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(script: str, tmp_path: Path, *args: str) -> str:
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, str(ROOT / "experiments" / script), "--out",
                           str(tmp_path), *args], capture_output=True, text=True, env=env,
                          timeout=600, check=False)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def _motion_rows(out: str) -> dict[str, dict[str, float]]:
    """The table's rows: controller → max |e| [deg], final e [deg], ψ [mm], peak q̇ [rad/s]."""
    rows = {}
    for line in out.splitlines():
        name, _, rest = line.partition("  ")
        cells = rest.split()
        if name.strip() in ("PD", "PDESO", "PDESODF", "PDESODF (eq. 52 as printed)") \
                and len(cells) == 7:
            rows[name.strip()] = {"max_e_deg": float(cells[0]), "final_e_deg": float(cells[2]),
                                  "psi_mm": float(cells[3]), "peak_speed": float(cells[5])}
    return rows


def test_01_motion_test_shows_the_papers_findings(tmp_path):
    """§4.2's findings, asserted on the script's own table: PD without the ESO fails to track
    under friction; PD + ESO and PD + ESO + deflection feedback track to a fraction of a
    degree; deflection feedback lowers ψ; the law as printed (eq. 52) does not track."""
    out = _run("01_motion_test.py", tmp_path, "--seeds", "1")
    rows = _motion_rows(out)
    assert set(rows) == {"PD", "PDESO", "PDESODF", "PDESODF (eq. 52 as printed)"}, out
    assert rows["PD"]["max_e_deg"] > 5.0  # a large tracking error
    for name in ("PDESO", "PDESODF"):
        assert rows[name]["max_e_deg"] < 0.2 and rows[name]["final_e_deg"] < 0.05
        assert rows[name]["peak_speed"] < 1.02  # VC = 1 rad/s held
    assert rows["PDESODF"]["psi_mm"] < rows["PDESO"]["psi_mm"]
    assert rows["PDESODF (eq. 52 as printed)"]["final_e_deg"] > 1.0
    png = tmp_path / "fig14_motion_test.png"
    assert png.stat().st_size > 10_000
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def impact_run(tmp_path_factory):
    out_dir = tmp_path_factory.mktemp("impact")
    return _run("02_impact_test.py", out_dir, "--calibrate", "--fit", "--sensitivity"), out_dir


def _sweep_row(out: str, covering: str, link: str, speed: float) -> dict[str, float]:
    for line in out.splitlines():
        cells = line.split()
        if cells[:2] == [covering, link] and len(cells) == 10 and float(cells[2]) == speed:
            keys = ("hic15", "hic15_first", "peak_force_n", "peak_accel_g", "first_phase_ms",
                    "phases")
            return dict(zip(keys, map(float, cells[3:9]), strict=True))
    raise AssertionError(f"no {covering} {link} row at {speed} m/s in the output")


def test_02_impact_test_shows_the_papers_findings(impact_run):
    """CALIBRATION GUARD for the printed findings (the contact laws were tuned to produce
    them, see vsl.contact.CONTACTS): rigid: two phases, the first ≈ 4 ms; foam: one phase;
    VSL below CSL; the foam reduction larger than the rigid one; and the figures exist."""
    out, out_dir = impact_run
    rows = {(c, m): _sweep_row(out, c, m, 0.31) for c in ("rigid", "foam")
            for m in ("CSL", "VSL")}
    assert rows["rigid", "CSL"]["phases"] == 2
    assert 3.0 <= rows["rigid", "CSL"]["first_phase_ms"] <= 5.0
    assert rows["foam", "CSL"]["phases"] == rows["foam", "VSL"]["phases"] == 1
    ratio = {c: rows[c, "VSL"]["hic15"] / rows[c, "CSL"]["hic15"] for c in ("rigid", "foam")}
    assert ratio["rigid"] < 1.0 and ratio["foam"] < 1.0
    assert ratio["foam"] < 0.8 * ratio["rigid"]
    assert rows["foam", "VSL"]["peak_force_n"] < rows["foam", "CSL"]["peak_force_n"]
    for name in ("fig15_17_impact_time_series.png", "fig16_18_hic_and_force_vs_speed.png"):
        assert (out_dir / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_calibration_guard_02_search_chooses_the_default_contact_laws(impact_run):
    """CALIBRATION GUARD: the grid search of --calibrate still picks CONTACTS' values."""
    from vsl.contact import CONTACTS

    out, _ = impact_run
    for cov in ("rigid", "foam"):
        law = CONTACTS[cov]
        assert (f"chosen {cov}: n = {law.exponent:g}, k = {law.stiffness:.4g} N/m^n, "
                f"e = {law.restitution:g}") in out


def test_02_fit_bounds_eta_keeps_the_limit_safe_and_omits_the_invalid_foam_fit(impact_run):
    out, _ = impact_run
    assert "η is not identifiable, only bounded" in out
    assert "foam: not shown, eq. 59 is not valid here" in out
    limits = [line for line in out.splitlines() if line.startswith("Simulated impacts reach")]
    assert len(limits) == 2 and all("(safe;" in line and "is below it" in line
                                    for line in limits)
    assert "| rigid restitution" in out and "| foam restitution" in out  # in the sensitivity


def test_03_calibration_recovers_the_hidden_rig_and_tightens_the_interlock(tmp_path):
    """Against a rig with hidden parameters: the identified values are within 1 % of the truth
    with errors that cover it, the calibrated twin predicts a fresh motion test's tracking
    error ≥ 10× better than the nominal one, and eq. (62) with the calibrated payload refuses
    speeds the nominal interlock accepts but the true rig cannot take."""
    out = _run("03_calibration.py", tmp_path)
    params = {}
    for line in out.splitlines():
        cells = line.split()
        if len(cells) == 7 and cells[0].endswith(("_nm", "_kg", "_rad")):
            params[cells[0]] = (float(cells[5].rstrip("%")), float(cells[6]))
    assert set(params) == {"coulomb_friction_nm", "viscous_friction_nms_per_rad",
                           "payload_mass_kg", "link_damping_nms_per_rad"}, out
    for err_percent, z in params.values():
        assert abs(err_percent) < 1.0 and abs(z) < 3.5
    ratio = float(out.split("mrad RMS (")[1].split("×")[0])
    assert ratio >= 10
    decisions = [line.split() for line in out.splitlines()
                 if line.strip()[:4] in ("0.95", "0.98", "1.00", "1.03")]
    assert len(decisions) == 4
    for _v, nominal, calibrated, _, within in decisions:
        assert nominal == "accepts"
        assert calibrated == ("accepts" if within == "yes" else "refuses"), decisions
    assert any(d[4] == "NO" for d in decisions)  # the nominal model lets an unsafe one through
    assert (tmp_path / "calibration_prediction.png").stat().st_size > 10_000


def test_04_second_contact_follows_the_link_stiffness_at_the_impact(tmp_path):
    """The VSL rigid impact's second contact is late with the defaults (eq. 88's K_min at VC)
    and comes at the paper's ≈ 10 ms once the link is still stiff at the contact; the payload
    does not bring it there. The half period π√(m_p/K_L) of the payload on the link is the
    independent scale."""
    import importlib.util
    import math

    spec = importlib.util.spec_from_file_location("e04", ROOT / "experiments" /
                                                  "04_second_contact.py")
    e04 = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(e04)
    csl, _ = e04.second_contact_ms("CSL")
    vsl, k_vsl = e04.second_contact_ms("VSL")
    assert 7.0 <= csl <= 13.0
    half_period_ms = 1e3 * math.pi * math.sqrt(0.08 / k_vsl)
    assert vsl > 40.0 and 0.5 * half_period_ms < vsl < 1.5 * half_period_ms
    stiff, _ = e04.second_contact_ms("VSL", k_min_n_per_m=3000.0)
    assert 7.0 <= stiff <= 13.0
    assert e04.main(["--out", str(tmp_path)]) == 0
    doc = (ROOT / "docs" / "paper-reproduction.md").read_text()
    for line in (tmp_path / "second_contact.md").read_text().splitlines():
        if line.startswith("| ") and not line.startswith("| change"):
            assert line in doc, f"docs/paper-reproduction.md lacks the script's row {line!r}"


def test_05_tradeoff_campaign_shows_vsl_below_csl(tmp_path):
    """The two lab campaigns end, and at an equal HIC15 the VSL front has less ψ than every
    CSL trial where the links differ (the script's own comparison line), with the figure."""
    import re

    out = _run("05_tradeoff_campaign.py", tmp_path, "--trials", "10")
    assert out.count("10 trials complete of 10") == 2, out
    wins, compared = map(int, re.search(r"in (\d+) of (\d+) CSL trials", out).groups())
    assert compared >= 3 and wins == compared, out
    png = tmp_path / "tradeoff_pareto.png"
    assert png.stat().st_size > 10_000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
