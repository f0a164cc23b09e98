"""The interlock remembers each sampled closed loop's spectral radius (``_spectral_radius``):
the remembered value is the core's, and a changed controller, stiffness or gain is computed
anew, so an unstable loop is refused even right after its stable twin was accepted."""

import random

from vsl.control import ControllerGains
from vsl.stability import closed_loop_spectral_radius
from vsl_lab.services import interlock_prediction

API = "/api/v1"


def _random_gains(rng: random.Random) -> ControllerGains:
    return ControllerGains(kp=rng.uniform(1, 400), kd=rng.uniform(1, 100),
                           eso_gains=(rng.uniform(100, 1e4), rng.uniform(1e4, 1e8),
                                      rng.uniform(1e6, 1e11)),
                           alpha1=rng.uniform(-0.9, 10), alpha2=rng.uniform(0.1, 100),
                           slow_manifold=rng.choice(["paper", "with_disturbance"]))


def test_the_remembered_spectral_radius_is_the_cores():
    rng = random.Random(12)
    for _ in range(25):
        args = (rng.choice(["PD", "PDESO", "PDESODF"]), rng.uniform(140, 3900),
                rng.choice([1000.0, 2000.0]), _random_gains(rng))
        expected = closed_loop_spectral_radius(*args)
        assert interlock_prediction._spectral_radius(*args) == expected
        assert interlock_prediction._spectral_radius(*args) == expected  # and from the cache


def test_an_unstable_loop_is_refused_after_its_stable_twin_was_accepted(client):
    stable = {"kind": "impact", "record_s": 0.05, "controller": "PDESODF"}
    unstable = {**stable, "gains": {"slow_manifold": "paper"}}  # diverges at K_L = 3900 N/m
    for _ in range(2):
        ok = client.post(f"{API}/queue/items", json=stable)
        assert ok.status_code == 201, ok.text
        bad = client.post(f"{API}/queue/items", json=unstable)
        assert bad.status_code == 422, bad.text
        error = bad.json()["errors"][0]
        assert error["path"] == "gains" and "unstable at K_L = 3900" in error["message"]
    motion = client.post(f"{API}/queue/items", json={
        "kind": "motion", "controller": "PDESODF", "stiffness_mode": "constant",
        "k_constant_n_per_m": 3900.0, "gains": {"slow_manifold": "paper"}})
    assert motion.status_code == 422 and motion.json()["errors"][0]["path"] == "gains"
    softer = client.post(f"{API}/queue/items", json={
        "kind": "motion", "controller": "PDESODF", "stiffness_mode": "constant",
        "k_constant_n_per_m": 1000.0, "gains": {"slow_manifold": "paper"}})
    assert softer.status_code == 201, softer.text  # stable at 1000 N/m (test_stability)
