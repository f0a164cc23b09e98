"""One bridged run as the client receives it: the sample accounting and the time bounds."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any

from vsl_lab.rig.base import RunOutcome, RunSink
from vsl_lab.rig.protocol import ProtocolError, unpack_samples

log = logging.getLogger("vsl_lab.bridge")


def _count(msg: dict[str, Any], name: str) -> int:
    value = msg.get(name)
    if not isinstance(value, int) or isinstance(value, bool) or value < 0:
        raise ProtocolError(f"'{name}' must be an integer ≥ 0, got {value!r}")
    return value


class RunStream:
    """Feeds a run's frames into a sink, records gaps exactly, and says when the run is overdue.

    Bounds, all on the client's clock: the run must end by ``expected / (sample rate × the
    device's real-time speed) × deadline_factor + deadline_margin_s`` after ``started``; while
    it runs, a samples frame must arrive at least every ``progress_timeout_s``; after ``stop``
    the device must send ``finished`` within ``stop_timeout_s``.
    """

    def __init__(self, run_id: str, sink: RunSink, on_live: Callable[[dict[str, float]], None],
                 *, realtime_speed: float, progress_timeout_s: float, stop_timeout_s: float,
                 deadline_factor: float, deadline_margin_s: float) -> None:
        self.run_id, self.sink, self.on_live = run_id, sink, on_live
        self.realtime_speed = realtime_speed
        self.progress_timeout_s, self.stop_timeout_s = progress_timeout_s, stop_timeout_s
        self.deadline_factor, self.deadline_margin_s = deadline_factor, deadline_margin_s
        self.started = False
        self.stop_sent_at: float | None = None
        self.gaps: list[dict[str, Any]] = []
        self.received = 0
        """Sample rows received and written to the sink."""
        self._channels = 0
        self._expected_seq = 0
        self._next_index = 0
        self._deadline = 0.0
        self._budget_s = 0.0
        self._last_samples_at = 0.0

    def overdue(self, now: float | None = None) -> str | None:
        """Why the run must be given up now, or ``None``."""
        now = time.monotonic() if now is None else now
        if self.stop_sent_at is not None:
            if now - self.stop_sent_at > self.stop_timeout_s:
                return (f"the rig did not confirm the stop: no 'finished' within "
                        f"{self.stop_timeout_s:g} s of 'stop'")
            return None
        if not self.started:
            return None
        if now > self._deadline:
            return (f"the run overran its deadline of {self._budget_s:.3g} s (the expected "
                    f"duration × {self.deadline_factor:g} + {self.deadline_margin_s:g} s)")
        if now - self._last_samples_at > self.progress_timeout_s:
            return (f"no progress: no samples from the rig for {self.progress_timeout_s:g} s "
                    f"while the run was running")
        return None

    def feed(self, msg: dict[str, Any]) -> RunOutcome | None:
        """Take one frame of this run; the outcome once it has finished."""
        kind = msg["type"]
        if msg.get("run_id") != self.run_id:
            return None
        if kind == "rejected":
            return RunOutcome("failed", {}, f"the rig refused the run: {msg.get('reason')}")
        if kind == "started":
            self._begin(msg)
        elif kind == "samples":
            self._samples(msg)
        elif kind == "progress":
            live = {k: float(v) for k, v in (msg.get("live") or {}).items()
                    if isinstance(v, int | float)}
            self.on_live(live)
            self.sink.progress(float(msg["fraction"]), live)
        elif kind == "finished":
            return self._finished(msg)
        return None

    def _begin(self, msg: dict[str, Any]) -> None:
        channels = [str(c) for c in msg["channels"]]
        rate, expected = float(msg["sample_rate_hz"]), _count(msg, "expected_samples")
        if not rate > 0:
            raise ProtocolError(f"sample_rate_hz must be > 0, got {rate!r}")
        self.started, self._channels = True, len(channels)
        now = time.monotonic()
        self._budget_s = (expected / rate / self.realtime_speed * self.deadline_factor +
                          self.deadline_margin_s)
        self._deadline, self._last_samples_at = now + self._budget_s, now
        self.sink.begin(tuple(channels), rate, expected)

    def _samples(self, msg: dict[str, Any]) -> None:
        if not self.started:
            raise ProtocolError("samples before 'started'")
        seq, start, n = _count(msg, "seq"), _count(msg, "start_index"), _count(msg, "n")
        if seq < self._expected_seq or start < self._next_index or \
                (seq == self._expected_seq and start != self._next_index):
            raise ProtocolError(f"samples frame seq {seq} at row {start} does not follow seq "
                                f"{self._expected_seq - 1} ending at row {self._next_index}")
        rows = unpack_samples(msg["data"], n, self._channels)
        if seq != self._expected_seq:
            self._gap(seq - self._expected_seq, start)
        self._expected_seq, self._next_index = seq + 1, start + n
        self._last_samples_at = time.monotonic()
        self.sink.write(rows)
        self.received += n

    def _gap(self, frames: int, at_sample: int) -> None:
        self.gaps.append({"after_seq": self._expected_seq - 1, "missing_frames": frames,
                          "at_sample": self._next_index,
                          "missing_samples": at_sample - self._next_index})
        log.warning("run %s: samples frames %d..%d missing (%d rows)", self.run_id,
                    self._expected_seq, self._expected_seq + frames - 1,
                    at_sample - self._next_index)

    def _finished(self, msg: dict[str, Any]) -> RunOutcome:
        n_frames, n_samples = msg.get("n_frames"), msg.get("n_samples")
        if isinstance(n_frames, int) and isinstance(n_samples, int) and \
                n_frames > self._expected_seq and n_samples >= self._next_index:
            self._gap(n_frames - self._expected_seq, n_samples)  # frames lost at the end
        error = msg.get("error")
        if self.gaps:
            lost = sum(g["missing_frames"] for g in self.gaps)
            rows = sum(g["missing_samples"] for g in self.gaps)
            note = f"{lost} samples frame(s) lost ({rows} samples)"
            error = f"{error}; {note}" if error else note
        return RunOutcome(str(msg["status"]), dict(msg.get("metrics") or {}), error, self.gaps)
