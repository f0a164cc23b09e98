"""Rig: status, e-stop (works at any time), reset."""

from __future__ import annotations

import asyncio
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Annotated

from fastapi import APIRouter, Header, Request

from vsl_lab.api.deps import LabDep, Operator, Viewer, authorize
from vsl_lab.errors import ErrorCode, Unavailable
from vsl_lab.lab import Lab
from vsl_lab.schemas import ErrorBody, Message, RigStatusPublic
from vsl_lab.services import rig_control
from vsl_lab.services.validation import velocity_limit_rad_s

router = APIRouter(prefix="/rig", tags=["rig"])


def _status(lab: LabDep, notes: list[str] | None = None) -> RigStatusPublic:
    s = lab.rig.status()
    return RigStatusPublic(mode=s.mode, connected=s.connected, busy=s.busy, estopped=s.estopped,
                           k_link_n_per_m=s.k_link_n_per_m, pressure_pa=s.pressure_pa,
                           detail=s.detail, hic_max=lab.settings.hic_max,
                           velocity_limit_rad_s=velocity_limit_rad_s(lab.settings.hic_max,
                                                                     lab.rig.limits,
                                                                     lab.models()),
                           queue_held=rig_control.held(lab), notes=notes or [])


@router.get("", response_model=RigStatusPublic)
def status(lab: LabDep, _: Viewer) -> RigStatusPublic:
    return _status(lab)


ESTOP_POOL = ThreadPoolExecutor(max_workers=4, thread_name_prefix="vsl-lab-estop")
"""E-STOPs run on threads of their own: the shared request threadpool may be full of slow
reads (a viewer downloading large series, say), and an e-stop must not wait behind them."""


@router.post("/estop", response_model=RigStatusPublic,
             responses={503: {"model": ErrorBody,
                             "description": "`rig_unconfirmed`: the rig did not confirm"}})
async def estop(request: Request,
                authorization: Annotated[str | None, Header()] = None) -> RigStatusPublic:
    """Stop the rig now (torque off). 200 only when the rig confirmed the stop within
    ``VSL_LAB_ESTOP_TIMEOUT_S``; otherwise 503: use the hardware stop. The queue stays paused
    until an operator resumes it. Needs the operator role."""
    arrived = time.monotonic()  # first thing: every time the answer states counts from here
    lab = request.app.state.lab
    loop = asyncio.get_running_loop()
    return await loop.run_in_executor(ESTOP_POOL, _estop, lab, request, authorization, arrived)


def _estop(lab: Lab, request: Request, authorization: str | None,
           arrived: float) -> RigStatusPublic:
    """The e-stop on its own thread; ``arrived``: when the request reached the route
    (``time.monotonic()``), from which the answer's times are counted."""
    who = authorize(lab, request, authorization, "operator")
    sent_ms = 1000 * (time.monotonic() - arrived)
    result, notes = rig_control.estop(lab, who.name)
    answered_s = time.monotonic() - arrived
    timing = (f"the e-stop went to the rigs {sent_ms:.0f} ms after the request arrived and "
              f"was answered {1000 * answered_s:.0f} ms after it arrived")
    if not result.confirmed:
        raise Unavailable(
            f"the rig did not confirm the stop within {lab.settings.estop_timeout_s:g} s of "
            f"the command, {answered_s:.2f} s after your request arrived ({result.detail}); "
            "USE THE HARDWARE STOP. The queue is paused.",
            [{"path": "rig", "message": result.detail}, {"path": "timing", "message": timing},
             *({"path": "storage", "message": n} for n in notes)],
            code=ErrorCode.RIG_UNCONFIRMED)
    return _status(lab, notes=[result.detail, timing, *notes]).model_copy(
        update={"answered_after_s": answered_s})


@router.post("/reset", response_model=RigStatusPublic)
def reset(lab: LabDep, who: Operator) -> RigStatusPublic:
    """Clear the rig's e-stop. The queue stays paused until ``POST /queue/resume``."""
    notes = rig_control.reset(lab, who.name)
    return _status(lab, notes=["the queue stays paused: resume it to run queued items",
                               *notes])


@router.get("/limits", response_model=Message)
def limits(lab: LabDep, _: Viewer) -> Message:
    lim = lab.rig.limits
    return Message(message=f"stiffness {lim.k_min_n_per_m:g}–{lim.k_max_n_per_m:g} N/m; "
                           f"impact speed ≤ {lim.max_impact_speed_m_s:g} m/s")
