"""A Python client of the lab server, for scripts that run sweeps overnight.

>>> lab = LabClient("http://127.0.0.1:8000", token="vsl_...")      # doctest: +SKIP
>>> item = lab.submit({"kind": "motion", "controller": "PDESO"})   # doctest: +SKIP
>>> run = lab.wait(item["id"])                                     # doctest: +SKIP
>>> t, data = lab.series(run["id"], ["q1_rad", "tip_deflection_m"])  # doctest: +SKIP
"""

from __future__ import annotations

import io
import time
from collections.abc import Callable, Iterator
from typing import Any

import httpx
import numpy as np

from vsl_lab.errors import ErrorCode, code_for_status

FINISHED = ("completed", "failed", "cancelled", "aborted", "interrupted")


class LabError(RuntimeError):
    """An error answer of the server: its HTTP ``status``, its stable ``code`` (one of
    :class:`~vsl_lab.errors.ErrorCode`, listed in ``docs/api.md``: match on it, not on the
    text), the ``message`` for people and the per-field ``errors``.

    >>> try:                                                # doctest: +SKIP
    ...     lab.submit({"kind": "motion", "v_max_rad_s": 50})
    ... except LabError as exc:
    ...     if exc.code == ErrorCode.INTERLOCK_REFUSED: ...
    """

    def __init__(self, status: int, message: str, errors: list[dict[str, Any]],
                 code: str | None = None) -> None:
        super().__init__(f"{status}: {message}")
        self.status, self.message, self.errors = status, message, errors
        self.code: str = str(code or code_for_status(status))
        """The answer's ``code``; from the status for an answer without one (an older
        server, or a proxy in front of it). A plain ``str``, equal to the ``ErrorCode`` of
        the same name, so that a code newer than this client still arrives."""


class ServerUnreachable(ConnectionError):
    """The server did not answer (not running, wrong URL, or the network)."""


class LabClient:
    """Talks to a VSL Lab server at ``url`` with a bearer ``token``."""

    def __init__(self, url: str = "http://127.0.0.1:8000", token: str | None = None,
                 timeout_s: float = 30.0) -> None:
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self.url = url.rstrip("/")
        self._http = httpx.Client(base_url=self.url + "/api/v1", headers=headers,
                                  timeout=timeout_s)

    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> LabClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _call(self, method: str, path: str, **kwargs: Any) -> httpx.Response:
        try:
            response = self._http.request(method, path, **kwargs)
        except httpx.TransportError as exc:
            reason = str(exc) or type(exc).__name__
            raise ServerUnreachable(f"cannot reach the VSL Lab server at {self.url} ({reason}); "
                                    "is it running? (vsl-lab serve; or set VSL_LAB_URL / --url)"
                                    ) from exc
        if response.status_code >= 400:
            try:
                body = response.json()
            except ValueError:
                body = None
            if not isinstance(body, dict):
                body = {"message": response.text}
            code = body.get("code")
            raise LabError(response.status_code, str(body.get("message", "")),
                           body.get("errors") or [], code if isinstance(code, str) else None)
        return response

    # queue ---------------------------------------------------------------------------
    def submit(self, spec: dict[str, Any]) -> dict[str, Any]:
        """Queue one experiment spec; returns the queue item."""
        return self._call("POST", "/queue/items", json=spec).json()

    def submit_batch(self, specs: list[dict[str, Any]]) -> list[dict[str, Any]]:
        """Queue several specs, all or none."""
        return self._call("POST", "/queue/batch", json={"items": specs}).json()["items"]

    def item(self, item_id: int) -> dict[str, Any]:
        return self._call("GET", f"/queue/items/{item_id}").json()

    def queue(self) -> list[dict[str, Any]]:
        return self._call("GET", "/queue/items").json()["items"]

    def wait(self, item_id: int, timeout_s: float = 3600.0, poll_s: float = 0.2,
             progress: Callable[[float], None] | None = None) -> dict[str, Any]:
        """Wait until the item ends; returns its run (raises if it did not complete)."""
        deadline = time.monotonic() + timeout_s
        while True:
            item = self.item(item_id)
            if progress is not None:
                progress(float(item["progress"]))
            if item["state"] in FINISHED:
                if item["state"] != "completed":
                    raise LabError(409, f"item {item_id} ended {item['state']}: {item['error']}",
                                   [], ErrorCode.NOT_COMPLETED)
                return self.run(item["run_id"])
            if time.monotonic() > deadline:
                raise TimeoutError(f"item {item_id} still {item['state']} after {timeout_s} s")
            time.sleep(poll_s)

    # runs ----------------------------------------------------------------------------
    def run(self, run_id: int) -> dict[str, Any]:
        return self._call("GET", f"/runs/{run_id}").json()

    def runs(self, filter: str = "", sort: str = "-id", limit: int | None = None,
             page_size: int = 500) -> Iterator[dict[str, Any]]:
        """Every run matching ``filter`` (the server's filter language), page by page."""
        cursor, seen = None, 0
        while True:
            params: dict[str, Any] = {"filter": filter, "sort": sort, "limit": page_size}
            if cursor:
                params["cursor"] = cursor
            page = self._call("GET", "/runs", params=params).json()
            for run in page["items"]:
                yield run
                seen += 1
                if limit is not None and seen >= limit:
                    return
            cursor = page["next_cursor"]
            if not cursor:
                return

    def runs_page(self, filter: str = "", sort: str = "-id", limit: int = 50
                  ) -> tuple[list[dict[str, Any]], int]:
        """The first ``limit`` runs matching ``filter`` (up to 1000) and how many match in all."""
        page = self._call("GET", "/runs", params={"filter": filter, "sort": sort,
                                                  "limit": limit}).json()
        return page["items"], int(page["count"])

    def registry(self) -> dict[str, Any]:
        """Every run metric and spec parameter with its label, unit and kinds."""
        return self._call("GET", "/registry").json()

    def expand_sweep(self, base: dict[str, Any], field: str, start: float, stop: float,
                     step: float) -> list[dict[str, Any]]:
        """The specs of a sweep of ``field`` (values rounded to the step's precision), to give
        to :meth:`submit_batch`; the server refuses a bad sweep naming the field."""
        return self._call("POST", "/sweeps/expand", json={
            "base": base, "field": field, "start": start, "stop": stop, "step": step,
        }).json()["items"]

    def series(self, run_id: int, channels: list[str] | None = None,
               t_start: float | None = None, t_end: float | None = None,
               decimate: int = 1) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Time [s] and channels of a run as numpy arrays (fetched as NPZ)."""
        params: dict[str, Any] = {"format": "npz", "decimate": decimate}
        if channels:
            params["channels"] = ",".join(channels)
        if t_start is not None:
            params["t_start"] = t_start
        if t_end is not None:
            params["t_end"] = t_end
        raw = self._call("GET", f"/runs/{run_id}/series", params=params).content
        with np.load(io.BytesIO(raw)) as npz:
            data = {k: npz[k] for k in npz.files}
        return data.pop("t_s"), data

    def export(self, run_id: int, fmt: str = "csv") -> bytes:
        return self._call("GET", f"/runs/{run_id}/series", params={"format": fmt}).content

    # rig -----------------------------------------------------------------------------
    def rig(self) -> dict[str, Any]:
        return self._call("GET", "/rig").json()

    def estop(self) -> dict[str, Any]:
        return self._call("POST", "/rig/estop").json()

    def reset(self) -> dict[str, Any]:
        return self._call("POST", "/rig/reset").json()

    # calibrations --------------------------------------------------------------------
    def calibrate(self, filter: str | None = None, fit: list[str] | None = None,
                  run_ids: list[int] | None = None, note: str | None = None
                  ) -> dict[str, Any]:
        """Queue a calibration of the rig model from the runs a filter (or ids) select."""
        body = {k: v for k, v in {"filter": filter, "fit": fit, "run_ids": run_ids,
                                  "note": note}.items() if v is not None}
        return self._call("POST", "/calibrations", json=body).json()

    def calibration(self, cal_id: int) -> dict[str, Any]:
        return self._call("GET", f"/calibrations/{cal_id}").json()

    def calibrations(self, limit: int = 50) -> dict[str, Any]:
        """``{"count", "items", "active_id"}``, newest first."""
        return self._call("GET", "/calibrations", params={"limit": limit}).json()

    def wait_calibration(self, cal_id: int, timeout_s: float = 3600.0, poll_s: float = 0.5,
                         progress: Callable[[float], None] | None = None) -> dict[str, Any]:
        """Wait until the calibration ends; returns it (raises if it did not complete)."""
        deadline = time.monotonic() + timeout_s
        while True:
            cal = self.calibration(cal_id)
            if progress is not None and cal["item_id"] is not None:
                progress(float(self.item(cal["item_id"])["progress"]))
            if cal["status"] in ("completed", "failed", "cancelled", "interrupted"):
                if cal["status"] != "completed":
                    raise LabError(409, f"calibration {cal_id} ended {cal['status']}: "
                                        f"{cal['error']}", [], ErrorCode.NOT_COMPLETED)
                return cal
            if time.monotonic() > deadline:
                raise TimeoutError(f"calibration {cal_id} still {cal['status']} after "
                                   f"{timeout_s} s")
            time.sleep(poll_s)

    def activate_calibration(self, cal_id: int) -> dict[str, Any]:
        """Make it the rig's model (the interlock and the simulated rig use it)."""
        return self._call("POST", f"/calibrations/{cal_id}/activate").json()

    def deactivate_calibration(self) -> dict[str, Any]:
        return self._call("POST", "/calibrations/deactivate").json()

    # campaigns ----------------------------------------------------------------------
    def create_campaign(self, spec: dict[str, Any]) -> dict[str, Any]:
        """Start a campaign (``POST /campaigns``): the lab proposes, gates, queues and tells
        its trials from then on."""
        return self._call("POST", "/campaigns", json=spec).json()

    def campaign(self, campaign_id: int) -> dict[str, Any]:
        """State, counts, ``best`` (trial numbers: the best or the Pareto front), trials."""
        return self._call("GET", f"/campaigns/{campaign_id}").json()

    def campaigns(self, limit: int = 50) -> dict[str, Any]:
        """``{"count", "items"}``, newest first."""
        return self._call("GET", "/campaigns", params={"limit": limit}).json()

    def pause_campaign(self, campaign_id: int) -> dict[str, Any]:
        return self._call("POST", f"/campaigns/{campaign_id}/pause").json()

    def resume_campaign(self, campaign_id: int) -> dict[str, Any]:
        return self._call("POST", f"/campaigns/{campaign_id}/resume").json()

    def cancel_campaign(self, campaign_id: int) -> dict[str, Any]:
        return self._call("POST", f"/campaigns/{campaign_id}/cancel").json()

    def wait_campaign(self, campaign_id: int, timeout_s: float = 3600.0, poll_s: float = 0.5,
                      progress: Callable[[dict[str, Any]], None] | None = None
                      ) -> dict[str, Any]:
        """Wait until the campaign is no longer running (completed, paused or cancelled)."""
        deadline = time.monotonic() + timeout_s
        while True:
            view = self.campaign(campaign_id)
            if progress is not None:
                progress(view)
            if view["state"] != "running":
                return view
            if time.monotonic() > deadline:
                raise TimeoutError(f"campaign {campaign_id} still running after {timeout_s} s "
                                   f"({view['proposed']} of {view['n_trials']} trials)")
            time.sleep(poll_s)

    def motion_result(self, run_id: int) -> Any:
        """A stored motion or excitation run as ``vsl.sim.MotionResult``, e.g. to run
        ``vsl.identify.identify`` on this machine."""
        from pydantic import TypeAdapter

        from vsl.params import RigParams
        from vsl.sim import CHANNELS, MotionExperiment, MotionResult, motion_metrics
        from vsl.stepper import MotionStepper
        from vsl_lab.specs import ExperimentSpec, to_core

        run = self.run(run_id)
        exp = to_core(TypeAdapter(ExperimentSpec).validate_python(run["spec"]))
        if not isinstance(exp, MotionExperiment):
            raise LabError(422, f"run {run_id} is an {run['kind']} run, not a motion run",
                           [{"path": "run_id", "message": "a motion or excitation run"}],
                           ErrorCode.INVALID)
        _, channels = self.series(run_id, list(CHANNELS))
        data = np.column_stack([channels[c] for c in CHANNELS]).astype(np.float32)
        traj = MotionStepper(exp).trajectory
        return MotionResult(exp, traj, float(run["sample_rate_hz"]), data,
                            motion_metrics(data.astype(np.float64), traj),
                            controller_params=RigParams())
