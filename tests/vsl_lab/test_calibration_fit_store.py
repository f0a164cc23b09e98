"""A calibration's fit view is simulated once per run and stored (issue 19, finding 6): the
worker stores it as the calibration completes; a missing or stale one (a calibration from
before, a database restored over reused ids) is simulated on the first request only; what is
served equals a fresh re-simulation of the run."""

from __future__ import annotations

import numpy as np
import pytest

from tests.vsl_lab.test_calibrations import _calibrate, _excite
from vsl.identify import MEASURED_CHANNELS, resimulate
from vsl.sim import CHANNELS
from vsl.twin import RigModel
from vsl_lab.db.models import Calibration, Run
from vsl_lab.services.recorded import load_motion_result

API = "/api/v1"


@pytest.fixture
def fitted(client):
    runs = _excite(client, [[600.0]])
    cal = _calibrate(client, run_ids=runs, fit=["coulomb_friction_nm"])
    return client, runs[0], cal


def _view(client, cal, run_id):
    r = client.get(f"{API}/calibrations/{cal['id']}/fit",
                   params={"run_id": run_id, "max_points": 20000})
    assert r.status_code == 200, r.text
    return r.json()


def test_the_fit_is_stored_once_and_served_as_a_fresh_simulation_gives_it(fitted):
    client, run_id, cal = fitted
    lab = client.app.state.lab
    first, again = _view(client, cal, run_id), _view(client, cal, run_id)
    assert lab.fits.computed == 0  # the worker stored it: no request simulated
    assert first["computed_at"] == again["computed_at"]
    with lab.factory() as session:  # the oracle: re-simulate the run here, on both models
        run = session.get(Run, run_id)
        recorded = load_motion_result(session, lab.series, run)
        model = RigModel.from_dict(session.get(Calibration, cal["id"]).model)
        after = resimulate(recorded, model.params,
                           model.apply(recorded.experiment).imperfections)
    assert first["decimate"] == 1
    assert after is not None
    for c in MEASURED_CHANNELS:
        served = np.asarray(first["channels"][c]["calibrated"])
        np.testing.assert_array_equal(served, after[:, CHANNELS.index(c)])


def test_a_missing_or_stale_fit_is_simulated_on_the_first_request_only(fitted):
    client, run_id, cal = fitted
    lab = client.app.state.lab
    path = lab.fits.path(cal["id"], run_id)
    stored = _view(client, cal, run_id)["computed_at"]
    lab.series.fs.rm(path)  # as for a calibration made before fits were stored
    made = _view(client, cal, run_id)["computed_at"]
    assert lab.fits.computed == 1 and made != stored
    assert _view(client, cal, run_id)["computed_at"] == made and lab.fits.computed == 1
    with lab.factory.begin() as session:  # another model under the same id: stale
        row = session.get(Calibration, cal["id"])
        model = dict(row.model)
        model["imperfections"] = {**model["imperfections"], "coulomb_friction_nm": 0.02}
        row.model = model
    assert _view(client, cal, run_id)["computed_at"] != made and lab.fits.computed == 2
