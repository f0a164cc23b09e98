"""Safety in every phase of every run (issue 19, findings 1–3), on both sides of the rig link.

1. An impact whose torque cut would not come from its force threshold within
   ``CUT_WITHIN_S`` of the first contact is refused at submission, naming the field and a
   value that works; the rig itself cuts the torque by time or angle after the contact
   (checked on the emulator process over real TCP, the lab's interlock bypassed).
2. Every field of every kind is checked against the rig's limits on both sides: the server's
   ``check_spec`` and the emulator's start refuse a stiffness outside the range, by name.
3. Sweeps offer each kind its own fields.
"""

from __future__ import annotations

import re
import time
from dataclasses import replace

import pytest
from fastapi.testclient import TestClient

from tests.vsl_lab.conftest import wait_item
from tests.vsl_lab.rig_peers import Emulator, RawClient
from vsl.impact import ImpactExperiment, simulate_impact
from vsl.params import RigParams
from vsl.twin import RigModel
from vsl_lab.errors import Invalid
from vsl_lab.rig.base import RigLimits
from vsl_lab.rig.limit_checks import STIFFNESS_SUFFIX
from vsl_lab.services.impact_interlock import CUT_WITHIN_S
from vsl_lab.services.validation import ActiveModel, check_spec, interlock, speed_limit_for
from vsl_lab.specs import SPEC_CLASSES, ImpactSpec, to_core

API = "/api/v1"
pytestmark = pytest.mark.safety


def _refusal(client: TestClient, spec: dict) -> tuple[str, str]:
    r = client.post(f"{API}/queue/items", json=spec)
    assert r.status_code == 422, (spec, r.text)
    error = r.json()["errors"][0]
    return error["path"], error["message"]


# -- 1. the impact after its contact -----------------------------------------------------------
@pytest.mark.parametrize("spec", [
    {"force_threshold_n": 1000},                                  # the example
    {"covering": "foam", "force_threshold_n": 7.0},               # foam peaks at ≈ 6.6 N
    {"covering": "foam", "impact_speed_m_s": 0.1},                # too slow for 5 N
    {"link_mode": "CSL", "covering": "rigid", "force_threshold_n": 300.0},
])
def test_an_impact_whose_threshold_is_never_reached_is_refused_with_a_value_that_works(
        client: TestClient, spec: dict) -> None:
    body = {"kind": "impact", **spec}
    path, message = _refusal(client, body)
    assert path == "force_threshold_n", message
    # the independent truth: the core's own prediction of this impact never crosses it
    exp = to_core(ImpactSpec(**spec))
    assert simulate_impact(exp).metrics.peak_force_n <= exp.force_threshold_n
    works = float(re.search(r"set force_threshold_n to ([0-9.e+-]+) N", message).group(1))
    r = client.post(f"{API}/queue/items", json={**body, "force_threshold_n": works})
    assert r.status_code == 201, r.text
    ended = wait_item(client, r.json()["id"])
    assert ended["state"] == "completed", ended
    run = client.get(f"{API}/runs/{ended['run_id']}").json()
    assert run["metrics_extra"]["torque_cut_by"] == "force_threshold"
    assert run["metrics_extra"]["torque_cut_s"] <= CUT_WITHIN_S


def test_a_late_cut_is_refused_naming_the_delay(client: TestClient) -> None:
    path, message = _refusal(client, {"kind": "impact", "detection_delay_s": 0.05})
    assert path == "detection_delay_s", message


def test_the_papers_four_impact_tests_are_accepted_and_cut_by_the_threshold(
        client: TestClient) -> None:
    for link_mode in ("CSL", "VSL"):
        for covering in ("rigid", "foam"):
            r = client.post(f"{API}/queue/items", json={
                "kind": "impact", "link_mode": link_mode, "covering": covering})
            assert r.status_code == 201, r.text
            ended = wait_item(client, r.json()["id"])
            run = client.get(f"{API}/runs/{ended['run_id']}").json()
            assert run["metrics_extra"]["torque_cut_by"] == "force_threshold", (link_mode, covering)


def test_a_force_above_the_rigs_bound_is_refused() -> None:
    spec = ImpactSpec(impact_speed_m_s=0.5)
    peak = simulate_impact(to_core(spec)).metrics.peak_force_n
    check_spec(spec, RigLimits(max_contact_force_n=2 * peak), 0.01)  # accepted
    with pytest.raises(Invalid) as refused:
        check_spec(spec, RigLimits(max_contact_force_n=0.9 * peak), 0.01)
    assert refused.value.errors[0]["path"] == "impact_speed_m_s"


def test_the_calibrated_model_is_asked_too() -> None:
    """A lighter payload than the nominal strikes softer: a threshold the nominal foam impact
    crosses may never be crossed on the calibrated arm, and the interlock says so."""
    light = replace(RigParams(), payload_mass_kg=0.05)
    spec = ImpactSpec(covering="foam", force_threshold_n=6.0)
    exp = to_core(spec)
    assert simulate_impact(exp).metrics.peak_force_n > 6.0  # nominal: crossed
    assert simulate_impact(exp, light).metrics.peak_force_n <= 6.0  # calibrated: never
    limit = speed_limit_for(spec, RigLimits(), 0.01).hub_rad_s
    assert interlock(spec, limit, ActiveModel()) is None
    problem = interlock(spec, limit, ActiveModel(7, RigModel(params=light)))
    assert problem is not None and problem[0] == "force_threshold_n", problem
    assert "calibration 7" in problem[1]


# -- both sides of the rig link ----------------------------------------------------------------
@pytest.fixture(scope="module")
def emulator(tmp_path_factory: pytest.TempPathFactory):
    emu = Emulator(tmp_path_factory.mktemp("emulator") / "emulator.log")
    emu.start()
    yield emu
    emu.stop()


def _start(emulator: Emulator, spec: dict, run_id: str, hub_rad_s: float = 1.2) -> dict:
    """Start ``spec`` on the emulator as an authenticated client (no lab, no interlock);
    the first answer to the start: ``rejected``, or the ``finished`` of the run."""
    client = RawClient(emulator.port, timeout_s=30)
    try:
        assert client.authenticate()["type"] == "welcome"
        client.start_heartbeats()
        client.send({"type": "start", "run_id": run_id, "spec": spec,
                     "speed_limit": {"hub_rad_s": hub_rad_s, "margin": 0.05}})
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            message = client.read()
            if message["type"] in ("rejected", "finished", "error"):
                return message
        raise AssertionError(f"no answer to the start of {run_id} in 120 s")
    finally:
        client.close()


def test_the_emulator_cuts_the_torque_of_an_impact_that_never_reaches_its_threshold(
        emulator: Emulator) -> None:
    """The rig's own bound after the contact: the interlock would refuse this spec, but an
    authenticated client can still send it; the device cuts the torque within contact_cut_s."""
    spec = {"kind": "impact", "force_threshold_n": 1000}
    done = _start(emulator, spec, "press")
    assert done["type"] == "finished" and done["status"] == "completed", done
    extra = done["metrics"]["extra"]
    assert extra["torque_cut_by"] == "contact_time"
    assert extra["torque_cut_s"] <= ImpactExperiment().contact_cut_s + 1 / 2000 + 1e-9


def _stiffness_fields() -> list[tuple[str, str, object]]:
    """(kind, field, out-of-range value) for every link-stiffness field of every kind."""
    cases = []
    for kind, cls in SPEC_CLASSES.items():
        for name, info in cls.model_fields.items():
            if name.endswith(STIFFNESS_SUFFIX):
                default = info.get_default(call_default_factory=True)
                value = [1e5] * len(default) if isinstance(default, list) else 1e5
                cases.append((kind, name, value))
    return cases


def test_every_kind_has_a_stiffness_field_to_check() -> None:
    kinds = {kind for kind, _, _ in _stiffness_fields()}
    assert kinds == set(SPEC_CLASSES)
    assert ("excitation", "stiffness_levels_n_per_m") in {(k, n) for k, n, _ in
                                                          _stiffness_fields()}


@pytest.mark.parametrize("kind, name, value", _stiffness_fields())
def test_every_stiffness_field_of_every_kind_is_refused_on_both_sides(
        emulator: Emulator, kind: str, name: str, value: object) -> None:
    spec = SPEC_CLASSES[kind](**{name: value})
    with pytest.raises(Invalid) as server:
        check_spec(spec, RigLimits(), 0.01, simulate=False)
    assert server.value.errors[0]["path"].startswith(name)
    answer = _start(emulator, {"kind": kind, name: value}, f"k-{kind}-{name}")
    assert answer["type"] == "rejected", answer
    assert name in answer["reason"]


# -- 3. sweeps per kind ------------------------------------------------------------------------
def test_each_kind_sweeps_its_own_fields(client: TestClient) -> None:
    r = client.post(f"{API}/sweeps/expand", json={
        "base": {"kind": "excitation"}, "field": "multisine_s", "start": 1, "stop": 2,
        "step": 1})
    assert r.status_code == 200, r.text
    assert [item["multisine_s"] for item in r.json()["items"]] == [1, 2]
    r = client.post(f"{API}/sweeps/expand", json={
        "base": {"kind": "excitation"}, "field": "impact_speed_m_s", "start": 0.1,
        "stop": 0.2, "step": 0.1})
    assert r.status_code == 422
    message = r.json()["errors"][0]["message"]
    for offered in ("multisine_s", "f_max_hz", "rest_s", "v_max_rad_s"):
        assert offered in message
    assert "impact_speed_m_s" not in message.split("sweep one of:")[1]
