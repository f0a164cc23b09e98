"""Calibrations of the rig model: create (queued to a worker), list, inspect, activate."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Query, status
from pydantic import BaseModel, ConfigDict, Field

from vsl_lab.api.deps import ExpensiveViewer, Id, LabDep, Operator, SessionDep, Viewer
from vsl_lab.schemas import Message
from vsl_lab.services import calibration, calibration_fit

router = APIRouter(prefix="/calibrations", tags=["calibrations"])


class CalibrationRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    filter: str | None = Field(None, max_length=2000, description=(
        "runs to fit, in the runs filter language (completed motion and excitation runs "
        "only), e.g. \"kind = excitation and tags contains rig-2\""))
    run_ids: list[Annotated[int, Field(ge=1, le=2**62)]] | None = Field(
        None, max_length=calibration.MAX_RUNS, description="or: the runs' ids")
    fit: list[str] | None = Field(None, max_length=32, description=(
        "parameters to identify (RigParams / plant Imperfections fields); default: Coulomb "
        "and viscous friction, payload mass, link damping"))
    holdout_run_ids: list[Annotated[int, Field(ge=1, le=2**62)]] | None = Field(
        None, max_length=calibration.MAX_RUNS, description=(
            "runs the fit does not see, to score the model on beside the nominal one (of the "
            "selected runs, or others); default: the last selected run when there are two "
            "or more; [] holds none out"))
    note: str | None = Field(None, max_length=2000)
    kind: Literal["motion", "contact"] = Field("motion", description=(
        "motion: the plant from motion or excitation runs; contact: a covering's contact law "
        "(stiffness, exponent, restitution) from its impact runs"))
    method: Literal["closed_loop", "output_error"] | None = Field(None, description=(
        "how a motion calibration fits: closed_loop (each run's controller re-simulated) or "
        "output_error (the open-loop plant driven by the recorded torque, not biased by an "
        "ESO's use of the sensors' noise); default: output_error when any run was recorded "
        "under PDESO or PDESODF, closed_loop otherwise"))
    covering: Literal["rigid", "foam"] | None = Field(None, description=(
        "the covering whose contact law a contact calibration fits (required for kind "
        "contact)"))


class CalibrationPublic(BaseModel):
    id: int
    status: str = Field(description="queued, running, completed, failed, cancelled or "
                                    "interrupted (its worker stopped)")
    created_at: datetime
    created_by: str
    item_id: int | None = Field(description="the queue item that runs it")
    filter: str | None
    run_ids: list[int] = Field(description="every run it uses: fitted and held out")
    holdout_run_ids: list[int] = Field(description="the runs held out of the fit (scored)")
    fit_run_ids: list[int] = Field(description="the runs fitted")
    fit: list[str]
    note: str | None
    kind: str = Field("motion", description="motion or contact")
    method: str | None = Field(None, description=(
        "a motion calibration's fit: closed_loop or output_error (null for contact)"))
    covering: str | None = Field(None, description="a contact calibration's covering")
    finished_at: datetime | None
    error: str | None
    active: bool
    activated_at: datetime | None
    activated_by: str | None
    result: dict[str, Any] = Field(description=(
        "estimates and stderr (SI units of each field), initial values, not_identifiable "
        "(name → reason), residual_rms and initial_residual_rms per channel, correlation, "
        "evaluations, weights; the verdict: lack_of_fit, lack_of_fit_test, noise_sigma and "
        "noise_ratio (residual / σ) per channel, warnings; holdout: run_ids, rms_calibrated "
        "and rms_nominal per channel, worse_channels, worse_than_nominal (null: none held "
        "out)"))
    model: dict[str, Any] | None = Field(description="the identified rig model")
    activation_problems: list[str] = Field(default_factory=list, description=(
        "why activating it needs ?force=true: a lack of fit, held-out runs predicted worse "
        "than by the nominal model ([]: none)"))
    previous: dict[str, Any] | None = Field(None, description=(
        "the previous completed calibration's estimates and stderr, to compare"))


class CalibrationList(BaseModel):
    count: int
    items: list[CalibrationPublic]
    active_id: int | None


class FitView(BaseModel):
    calibration_id: int
    run_id: int
    t_s: list[float] = Field(description="sample times [s]")
    decimate: int
    computed_at: datetime = Field(description=(
        "when the models' predictions were simulated (once per calibration and run, then "
        "stored)"))
    channels: dict[str, dict[str, Any]] = Field(description=(
        "per measured channel: measured, nominal (model before), calibrated (model after), "
        "residual (measured − calibrated), rms_nominal, rms_calibrated; channel units"))


@router.post("", response_model=CalibrationPublic, status_code=status.HTTP_201_CREATED)
def create(body: CalibrationRequest, lab: LabDep, who: Operator) -> CalibrationPublic:
    """Queue a calibration: a worker re-simulates the runs and fits the parameters."""
    cal = calibration.create(lab.factory, lab.bus, who.name, filter_text=body.filter,
                             run_ids=body.run_ids, fit=body.fit, note=body.note,
                             holdout_run_ids=body.holdout_run_ids, kind=body.kind,
                             method=body.method, covering=body.covering)
    return CalibrationPublic.model_validate(calibration.public(cal))


@router.get("", response_model=CalibrationList)
def list_calibrations(session: SessionDep, _: ExpensiveViewer,
                      limit: int = Query(50, ge=1, le=500)) -> CalibrationList:
    rows, count, active = calibration.list_recent(session, limit)
    return CalibrationList(count=count, active_id=active,
                           items=[CalibrationPublic.model_validate(calibration.public(c))
                                  for c in rows])


class FittableParameter(BaseModel):
    name: str = Field(description="a RigParams or plant Imperfections field (unit in its name)")
    nominal: float = Field(description="the nominal value, where a fit starts")
    default: bool = Field(description="in the default fit")
    part: str = Field(description="params or imperfections")


@router.get("/parameters", response_model=list[FittableParameter])
def parameters(_: Viewer) -> list[FittableParameter]:
    """What a calibration may fit."""
    return [FittableParameter.model_validate(p) for p in calibration.fittable()]


@router.get("/{cal_id}", response_model=CalibrationPublic)
def get_calibration(cal_id: Id, session: SessionDep, _: Viewer) -> CalibrationPublic:
    cal = calibration.get(session, cal_id)
    return CalibrationPublic.model_validate(
        calibration.public(cal, calibration.previous_of(session, cal)))


@router.get("/{cal_id}/fit", response_model=FitView)
def fit(cal_id: Id, session: SessionDep, lab: LabDep, _: ExpensiveViewer,
        run_id: int = Query(ge=1, le=2**62),
        max_points: int = Query(2000, ge=10, le=20000)) -> FitView:
    """Measured against model (before and after) for one of the calibration's runs; the
    models' predictions are simulated once and stored."""
    cal = calibration.get(session, cal_id)
    return FitView.model_validate(calibration_fit.view(session, lab.fits, cal, run_id,
                                                       max_points))


@router.post("/{cal_id}/activate", response_model=CalibrationPublic)
def activate(cal_id: Id, lab: LabDep, who: Operator,
             force: bool = Query(False, description=(
                 "activate although its fit shows a lack of fit or it predicts held-out runs "
                 "worse than the nominal model (audited)"))) -> CalibrationPublic:
    """Make this calibration the rig's model: the interlock and the simulated rig use it.
    Refused (409, saying why) when its verdicts advise against it, unless ``force``."""
    return CalibrationPublic.model_validate(calibration.public(
        calibration.activate(lab.factory, cal_id, who.name, force=force, cache=lab.models)))


@router.post("/deactivate", response_model=Message)
def deactivate(lab: LabDep, who: Operator) -> Message:
    """Back to the nominal model."""
    calibration.deactivate(lab.factory, who.name, cache=lab.models)
    return Message(message="the rig's nominal model is in use")
