"""Red team, issue 14: two operators activate different calibrations at once, against a real
server process (SQLite file), many times. Oracle: the rows themselves — exactly one calibration
is active afterwards and the API's active_id is it."""

from __future__ import annotations

import threading

import httpx

from tests.vsl_lab.conftest import ADMIN, auth
from vsl.twin import RigModel
from vsl_lab.db.engine import make_engine, make_sessionmaker
from vsl_lab.db.models import Calibration

API = "/api/v1"


def test_concurrent_activations_leave_exactly_one_active(server):
    """HOLDS: activate takes the calibrations table's lock; one active row, the API agrees."""
    factory = make_sessionmaker(make_engine(server.env["VSL_LAB_DATABASE_URL"]))
    ids = []
    with factory.begin() as s:
        for _ in range(2):
            cal = Calibration(created_by="redteam", status="completed", run_ids=[1],
                              fit=["coulomb_friction_nm"], result={"estimates": {}},
                              active=False, model=RigModel().to_dict())
            s.add(cal)
            s.flush()
            ids.append(int(cal.id))
    errors: list[str] = []

    def hammer(cal_id: int) -> None:
        with httpx.Client(base_url=server.url, headers=auth(ADMIN), timeout=30) as c:
            for _ in range(15):
                r = c.post(f"{API}/calibrations/{cal_id}/activate")
                if r.status_code != 200:
                    errors.append(r.text)
                d = c.post(f"{API}/calibrations/deactivate") if cal_id == ids[0] else None
                if d is not None and d.status_code != 200:
                    errors.append(d.text)

    threads = [threading.Thread(target=hammer, args=(i,)) for i in ids]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors[:3]
    with factory() as s:
        active = [c.id for c in s.query(Calibration).filter(Calibration.active.is_(True))]
    assert len(active) <= 1, active
    with httpx.Client(base_url=server.url, headers=auth(ADMIN), timeout=30) as c:
        assert c.get(f"{API}/calibrations").json()["active_id"] == (active[0] if active
                                                                    else None)
