"""The submission interlock predicts the closed loop, and the rig supervises it at run time.

Finding 1 of issue 10: the interlock compared only the planned VC with the limit, so gains,
model mismatch or AC/JC could drive the arm far above it. Each attack below is a variant of
that class; a refusal must name the field and say what to change, and a suggested change must
itself be accepted and then run below the limit.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from fastapi.testclient import TestClient

from tests.vsl_lab.conftest import wait_item
from vsl_lab.rig.base import RigLimits, RunSink, SpeedLimit
from vsl_lab.rig.simulated import SimulatedRig
from vsl_lab.services.validation import velocity_limit_rad_s
from vsl_lab.specs import ImpactSpec, MotionSpec

pytestmark = pytest.mark.safety

API = "/api/v1"
LIMIT = velocity_limit_rad_s(0.01, RigLimits())


def _refused(client: TestClient, spec: dict) -> dict:
    r = client.post(f"{API}/queue/items", json=spec)
    assert r.status_code == 422, (spec, r.text)
    return r.json()


@pytest.mark.parametrize("spec, field", [
    # the example, then variants inside the documented gain ranges
    ({"controller": "PDESO", "v_max_rad_s": 1.0, "gains": {"kp": 10000, "kd": 1}}, "gains.kp"),
    ({"controller": "PDESO", "gains": {"kp": 100, "kd": 100}}, "gains"),
    ({"controller": "PDESODF", "gains": {"slow_manifold": "paper"}}, "gains"),
    ({"controller": "PDESODF", "gains": {"alpha1": -0.99}}, "gains"),
    ({"controller": "PD", "gains": {"eso_gains": [10000, 1e8, 1e11]}, "v_max_rad_s": 1.0},
     None),  # PD ignores the ESO: accepted or refused, but never run above the limit
    ({"v_max_rad_s": 1.04}, "v_max_rad_s"),  # VC at the limit overshoots it by 1 %
    ({"kind": "motion", "v_max_rad_s": LIMIT}, "v_max_rad_s"),
])
def test_attacks_through_the_spec_are_refused(client: TestClient, spec: dict,
                                              field: str | None) -> None:
    r = client.post(f"{API}/queue/items", json={"kind": "motion", **spec})
    if field is None and r.status_code == 201:
        ended = wait_item(client, r.json()["id"])
        run = client.get(f"{API}/runs/{ended['run_id']}").json()
        assert run["peak_speed_rad_s"] <= LIMIT
        return
    assert r.status_code == 422, r.text
    paths = [e["path"] for e in r.json()["errors"]]
    assert field is None or any(p.startswith(field) for p in paths), r.json()


def test_the_suggested_speed_is_accepted_and_runs_below_the_limit(client: TestClient) -> None:
    body = _refused(client, {"kind": "motion", "v_max_rad_s": 1.04})
    assert body["errors"][0]["path"] == "v_max_rad_s"
    match = re.search(r"lower v_max_rad_s to ([0-9.]+)", body["message"])
    assert match, body["message"]
    v = float(match.group(1))
    assert 0.9 < v < 1.04
    item = client.post(f"{API}/queue/items", json={"kind": "motion", "v_max_rad_s": v})
    assert item.status_code == 201, item.text
    ended = wait_item(client, item.json()["id"])
    assert ended["state"] == "completed"
    run = client.get(f"{API}/runs/{ended['run_id']}").json()
    assert run["peak_speed_rad_s"] <= LIMIT


def test_seeded_random_specs_never_run_above_the_limit(client: TestClient) -> None:
    """Whatever the interlock accepts runs at or below the limit; whatever it refuses names a
    field of the spec."""
    rng = np.random.default_rng(7)
    fields = set(MotionSpec.model_fields) | {"gains", "imperfections"}
    accepted = []
    for _ in range(12):
        spec = {"kind": "motion", "controller": str(rng.choice(["PD", "PDESO", "PDESODF"])),
                "v_max_rad_s": float(rng.uniform(0.6, 1.04)),
                "a_max_rad_s2": float(rng.uniform(0.5, 50)),
                "j_max_rad_s3": float(rng.uniform(0.5, 500)),
                "target_angle_rad": float(rng.uniform(-3, 3)), "settle_s": 0.2,
                "gains": {"kp": float(rng.uniform(1, 400)), "kd": float(rng.uniform(1, 100))},
                "imperfections": {"nominal_payload_scale": float(rng.uniform(0.5, 2)),
                                  "nominal_inertia_scale": float(rng.uniform(0.5, 2))}}
        r = client.post(f"{API}/queue/items", json=spec)
        if r.status_code == 201:
            accepted.append(r.json()["id"])
        else:
            assert r.status_code == 422, r.text
            assert r.json()["errors"][0]["path"].split(".")[0] in fields, r.json()
    for item_id in accepted:
        ended = wait_item(client, item_id)
        assert ended["state"] == "completed", ended
        run = client.get(f"{API}/runs/{ended['run_id']}").json()
        assert run["peak_speed_rad_s"] <= LIMIT, run


@pytest.mark.parametrize("spec, field", [
    ({"v_max_rad_s": 1e-4}, "v_max_rad_s"),  # a 35-hour move
    ({"target_angle_rad": 12.0, "v_max_rad_s": 0.1, "a_max_rad_s2": 0.01}, "v_max_rad_s"),
    ({"gains": {"kp": 401}}, "gains.kp"),
    ({"imperfections": {"coulomb_friction_nm": 5}}, "imperfections.coulomb_friction_nm"),
    ({"imperfections": {"encoder_counts_per_rev": 12}}, "imperfections.encoder_counts_per_rev"),
    ({"imperfections": {"nominal_payload_scale": 0.1}}, "imperfections.nominal_payload_scale"),
    ({"a_max_rad_s2": 1e3}, "a_max_rad_s2"),
    ({"a_max_rad_s2": 5e-324}, "a_max_rad_s2"),  # found by the fuzzer: a 500 before
    ({"j_max_rad_s3": 5e-324}, "j_max_rad_s3"),
    ({"v_max_rad_s": 5e-324}, "v_max_rad_s"),
])
def test_sizes_gains_and_imperfections_are_bounded(client: TestClient, spec: dict,
                                                   field: str) -> None:
    before = client.get(f"{API}/queue/items").json()["count"]
    body = _refused(client, {"kind": "motion", **spec})
    assert body["errors"][0]["path"] == field, body
    assert client.get(f"{API}/queue/items").json()["count"] == before


def test_the_paper_experiments_still_pass(client: TestClient) -> None:
    for spec in ({"kind": "motion", "controller": c} for c in ("PD", "PDESO", "PDESODF")):
        assert client.post(f"{API}/queue/items", json=spec).status_code == 201
    for v in (0.1, 0.31, 0.5):
        for mode in ("CSL", "VSL"):
            for cov in ("rigid", "foam"):
                # foam at 0.1 m/s peaks at ≈ 2 N: the paper's 5 N would never cut the torque
                # (issue 19), so that impact is run with a 1 N threshold
                threshold = 1.0 if (cov, v) == ("foam", 0.1) else 5.0
                r = client.post(f"{API}/queue/items", json={
                    "kind": "impact", "impact_speed_m_s": v, "link_mode": mode, "covering": cov,
                    "force_threshold_n": threshold})
                assert r.status_code == 201, r.text


class _Sink(RunSink):
    def __init__(self) -> None:
        self.rows: list[np.ndarray] = []
        self.channels: tuple[str, ...] = ()

    def begin(self, channels: tuple[str, ...], sample_rate_hz: float,
              expected_samples: int) -> None:
        self.channels = channels

    def write(self, samples: np.ndarray) -> None:
        self.rows.append(samples)

    def progress(self, fraction: float, live: dict[str, float]) -> None:
        pass


def test_the_simulated_rig_supervises_the_measured_speed() -> None:
    """Told a limit below what the spec reaches, the rig stops the run: failed, with both
    numbers, and the samples up to the stop are kept."""
    rig = SimulatedRig()
    sink = _Sink()
    limit = SpeedLimit(0.8, 0.05)
    out = rig.run(MotionSpec(), sink, lambda: False, limit)
    assert out.status == "failed"
    assert "speed supervisor" in out.error and "0.8000" in out.error and "0.8400" in out.error
    data = np.concatenate(sink.rows)
    qd1 = data[:, sink.channels.index("q1_dot_rad_s")]
    assert float(np.max(np.abs(qd1))) < 0.8 * 1.05 * 1.1
    assert abs(float(qd1[-1])) < 0.05 * limit.trip_rad_s  # at rest
    assert out.metrics["extra"]["supervisor"]["hub_speed_rad_s"] > limit.trip_rad_s


def test_a_rig_refuses_to_start_without_a_speed_limit() -> None:
    sink = _Sink()
    out = SimulatedRig().run(MotionSpec(), sink, lambda: False, None)
    assert out.status == "failed" and "speed limit" in (out.error or "")
    assert not sink.rows
    out = SimulatedRig().run(ImpactSpec(), sink, lambda: False, None)
    assert out.status == "failed" and not sink.rows


def test_an_impact_approach_above_its_limit_is_stopped_before_the_contact() -> None:
    sink = _Sink()
    out = SimulatedRig().run(ImpactSpec(impact_speed_m_s=0.31), sink, lambda: False,
                             SpeedLimit(0.5))
    assert out.status == "failed" and "before the contact" in (out.error or "")


def test_one_submission_cannot_ask_for_hours_of_simulation(client: TestClient) -> None:
    """The interlock simulates every spec, so a batch's total run time is bounded too."""
    long_move = {"kind": "motion", "v_max_rad_s": 0.1, "target_angle_rad": 10.0,
                 "a_max_rad_s2": 0.1, "j_max_rad_s3": 0.1, "settle_s": 10.0}  # ≈ 113 s each
    before = client.get(f"{API}/queue/items").json()["count"]
    r = client.post(f"{API}/queue/batch", json={"items": [long_move] * 70})
    assert r.status_code == 422, r.text
    assert r.json()["errors"][0]["path"] == "items" and "split" in r.json()["message"]
    assert client.get(f"{API}/queue/items").json()["count"] == before


def test_a_stiff_link_is_allowed_less_speed(client: TestClient) -> None:
    """Found by an attacker: eq. (62) was evaluated at the rig's softest link for every spec;
    a constant 3900 N/m link at VC = 1.03 predicted 1.0429 rad/s, above eq. (62) at 3900 N/m."""
    from vsl.safety import SafetyModel

    stiff = SafetyModel().velocity_limit_rad_s(0.01, 3900.0)
    assert stiff < LIMIT
    body = _refused(client, {"kind": "motion", "stiffness_mode": "constant",
                             "k_constant_n_per_m": 3900.0, "v_max_rad_s": 1.03})
    assert f"{stiff:.4f}" in body["message"]
    ok = client.post(f"{API}/queue/items", json={"kind": "motion", "stiffness_mode": "constant",
                                                  "k_constant_n_per_m": 3900.0,
                                                  "v_max_rad_s": 1.0})
    assert ok.status_code == 201, ok.text
    run = client.get(f"{API}/runs/{wait_item(client, ok.json()['id'])['run_id']}").json()
    assert run["peak_speed_rad_s"] <= stiff


def test_a_bad_item_refuses_a_batch_before_any_simulation(client: TestClient) -> None:
    """Found by an attacker: the interlock simulated 55 long items before reaching the bad
    last one (5 s of CPU for a refusal). The cheap checks of every item come first now."""
    from vsl_lab.services import interlock_prediction

    before = interlock_prediction._interlock.cache_info().misses
    items = [{"kind": "motion", "seed": 1000 + i, "settle_s": 5.0} for i in range(30)]
    r = client.post(f"{API}/queue/batch", json={"items": [*items, {"kind": "motion",
                                                                   "v_max_rad_s": 5.0}]})
    assert r.status_code == 422 and r.json()["errors"][0]["path"] == "items.30.v_max_rad_s"
    assert interlock_prediction._interlock.cache_info().misses == before  # nothing was simulated


@pytest.mark.parametrize("contact", [
    {"stiffness": 5e-324, "exponent": 1, "restitution": 5e-324},
    {"stiffness": 1e6, "exponent": 1.5, "restitution": 1e-10},
    {"stiffness": 0.5, "exponent": 1.5, "restitution": 0.5},
])
def test_impact_contacts_the_simulator_cannot_run_are_refused(client: TestClient,
                                                              contact: dict) -> None:
    body = _refused(client, {"kind": "impact", "contact": contact})
    assert body["errors"][0]["path"].startswith("contact."), body


def test_an_impact_run_records_its_peak_speeds(client: TestClient) -> None:
    """The limit of an impact test covers its approach; the rebound after the contact (torque
    cut at the force threshold) is recorded, so that nothing above the limit goes unseen."""
    item = client.post(f"{API}/queue/items", json={"kind": "impact", "link_mode": "CSL"}).json()
    run = client.get(f"{API}/runs/{wait_item(client, item['id'])['run_id']}").json()
    extra = run["metrics_extra"]
    assert run["peak_speed_rad_s"] is not None
    assert extra["approach_peak_speed_rad_s"] <= extra["speed_limit_rad_s"]
    assert run["peak_speed_rad_s"] >= extra["approach_peak_speed_rad_s"]
    series = client.get(f"{API}/runs/{run['id']}/series",
                        params={"channels": "q1_dot_rad_s", "decimate": 1}).json()
    assert max(abs(v) for v in series["channels"]["q1_dot_rad_s"]) == pytest.approx(
        run["peak_speed_rad_s"], rel=1e-6)
