"""Rig: status, e-stop (works at any time), reset."""

from __future__ import annotations

from fastapi import APIRouter

from vsl_lab.api.deps import LabDep, Operator, Viewer
from vsl_lab.schemas import Message, RigStatusPublic
from vsl_lab.services import audit
from vsl_lab.services.validation import velocity_limit_rad_s

router = APIRouter(prefix="/rig", tags=["rig"])


def _status(lab: LabDep) -> RigStatusPublic:
    s = lab.rig.status()
    return RigStatusPublic(mode=s.mode, connected=s.connected, busy=s.busy, estopped=s.estopped,
                           k_link_n_per_m=s.k_link_n_per_m, pressure_pa=s.pressure_pa,
                           detail=s.detail, hic_max=lab.settings.hic_max,
                           velocity_limit_rad_s=velocity_limit_rad_s(lab.settings.hic_max,
                                                                     lab.rig.limits))


@router.get("", response_model=RigStatusPublic)
def status(lab: LabDep, _: Viewer) -> RigStatusPublic:
    return _status(lab)


def _act(lab: LabDep, who: str, action: str) -> RigStatusPublic:
    if action == "estop":
        lab.rig.estop()
    else:
        lab.rig.reset()
    with lab.factory.begin() as session:
        audit.record(session, who, action)
    lab.bus.publish("rig", {"estopped": action == "estop", "by": who})
    lab.worker.notify()
    return _status(lab)


@router.post("/estop", response_model=RigStatusPublic)
def estop(lab: LabDep, who: Operator) -> RigStatusPublic:
    """Stop the rig now (torque off); it refuses new runs until reset."""
    return _act(lab, who.name, "estop")


@router.post("/reset", response_model=RigStatusPublic)
def reset(lab: LabDep, who: Operator) -> RigStatusPublic:
    return _act(lab, who.name, "reset")


@router.get("/limits", response_model=Message)
def limits(lab: LabDep, _: Viewer) -> Message:
    lim = lab.rig.limits
    return Message(message=f"stiffness {lim.k_min_n_per_m:g}–{lim.k_max_n_per_m:g} N/m; "
                           f"impact speed ≤ {lim.max_impact_speed_m_s:g} m/s")
