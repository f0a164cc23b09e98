"""Red team, issue 14: ``LabClient.wait_calibration`` (and so ``vsl-lab calibrate --wait``) on
a calibration that ended ``interrupted`` (its worker died; the status d918ac7 introduced).

Real server process; the row is written as ``_items_ended`` writes it. Oracle: the status is
final, so the wait must end at once with an error naming it.
"""

from __future__ import annotations

import pytest

from tests.vsl_lab.conftest import ADMIN
from vsl_lab.client import LabClient, LabError
from vsl_lab.db.engine import make_engine, make_sessionmaker
from vsl_lab.db.models import Calibration


def test_waiting_on_an_interrupted_calibration_ends(server):
    """Was a defect: wait_calibration
    treats only completed/failed/cancelled as final, so it polls an
    interrupted calibration until its timeout (3600 s by default: the CLI hangs an hour) and
    then raises TimeoutError. Fix: end on "interrupted" too (client.FINISHED has it)."""
    factory = make_sessionmaker(make_engine(server.env["VSL_LAB_DATABASE_URL"]))
    with factory.begin() as s:
        cal = Calibration(created_by="redteam", status="interrupted", run_ids=[1],
                          fit=["coulomb_friction_nm"], result={}, active=False,
                          error="the worker stopped while this ran")
        s.add(cal)
        s.flush()
        cal_id = int(cal.id)
    with LabClient(server.url, ADMIN) as lab, pytest.raises(LabError) as ended:
        lab.wait_calibration(cal_id, timeout_s=3.0, poll_s=0.2)
    assert "interrupted" in str(ended.value)
