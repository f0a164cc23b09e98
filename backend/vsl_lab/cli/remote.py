"""The ``vsl-lab`` commands that talk to a running server: submit, sweep, queue, runs, export."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

from vsl_lab import registry

PROGRESS = "{desc}: {percentage:3.0f}%|{bar}| [{elapsed}<{remaining}]"
"""tqdm's bar for a percentage: no rate (tqdm's would read "2.31%/s"), the time left instead."""


def _client(args: argparse.Namespace) -> Any:
    from vsl_lab.client import LabClient

    token = args.token or os.environ.get("VSL_LAB_TOKEN")
    if not token:
        sys.exit("give a token with --token or VSL_LAB_TOKEN (see 'vsl-lab token create')")
    return LabClient(args.url, token)


def _queue_and_wait(lab: Any, specs: Any, wait: bool) -> None:
    items = lab.submit_batch(specs) if isinstance(specs, list) else [lab.submit(specs)]
    for it in items:
        print(f"queued item {it['id']} ({it['kind']}) at position {it['position']}")
    if not wait:
        return
    from tqdm import tqdm

    for it in items:
        with tqdm(total=100, desc=f"item {it['id']}", bar_format=PROGRESS) as bar:
            def show(fraction: float, bar: Any = bar) -> None:
                bar.update(round(100 * fraction) - bar.n)

            run = lab.wait(it["id"], progress=show)
        print(f"run {run['id']}: {run['status']}  " + "  ".join(
            f"{m.name}={run[m.name]:.4g}" for m in registry.METRICS
            if run["kind"] in m.kinds and run.get(m.name) is not None))


def cmd_submit(args: argparse.Namespace) -> int:
    spec = json.loads(Path(args.spec).read_text())
    with _client(args) as lab:
        specs = spec["items"] if isinstance(spec, dict) and "items" in spec else spec
        _queue_and_wait(lab, specs, args.wait)
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    base = json.loads(Path(args.spec).read_text()) if args.spec.endswith(".json") else \
        {"kind": args.spec}
    with _client(args) as lab:
        specs = lab.expand_sweep(base, args.field, args.start, args.stop, args.step)
        print(f"{args.field} = " + ", ".join(f"{s[args.field]:g}" for s in specs))
        if args.dry_run:
            return 0
        _queue_and_wait(lab, specs, args.wait)
    return 0


def cmd_queue(args: argparse.Namespace) -> int:
    with _client(args) as lab:
        items = lab.queue()
    if not items:
        print("the queue is empty")
    for it in items:
        print(f"{it['id']:>6}  {it['state']:<9} pos={it['position'] or '-':<4} {it['kind']:<7}"
              f" {100 * it['progress']:5.1f}%  by {it['submitted_by']}")
    return 0


DEFAULT_COLUMNS = ("id", "status", "kind", "controller", "covering", "link_mode",
                   "impact_speed_m_s", "hic15", "peak_force_n", "tip_deflection_rms_mm",
                   "tracking_error_max_rad")


def run_columns(spec: str) -> tuple[str, ...]:
    """The columns ``vsl-lab runs --columns`` names: ``default``, ``all`` (every parameter and
    metric of the registry) or a comma-separated list of registry names."""
    known = ("id", "status", "kind", *registry.PARAMETER_NAMES, *registry.METRIC_NAMES)
    if spec == "default":
        return DEFAULT_COLUMNS
    if spec == "all":
        return known
    chosen = tuple(c.strip() for c in spec.split(",") if c.strip())
    unknown = [c for c in chosen if c not in known]
    if unknown or not chosen:
        raise ValueError(f"unknown columns {unknown}; choose from default, all, or "
                         f"{', '.join(known)}")
    return chosen


def _cell(value: Any) -> str:
    if value is None:
        return "-"
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def cmd_runs(args: argparse.Namespace) -> int:
    columns = run_columns(args.columns)
    with _client(args) as lab:
        rows, total = lab.runs_page(args.filter, args.sort, limit=args.limit)
    cells = [[_cell(r.get(c)) for c in columns] for r in rows]
    widths = [max([len(c), *(len(row[k]) for row in cells)]) for k, c in enumerate(columns)]
    print("  ".join(f"{c:>{w}}" for c, w in zip(columns, widths, strict=True)))
    for row in cells:
        print("  ".join(f"{v:>{w}}" for v, w in zip(row, widths, strict=True)))
    shown = f"; showing the first {len(rows)} (--limit)" if len(rows) < total else ""
    print(f"{total} run(s) match{shown}")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    with _client(args) as lab:
        data = lab.export(args.run_id, args.format)
    out = Path(args.out or f"run-{args.run_id}.{args.format}")
    out.write_bytes(data)
    print(f"wrote {out} ({len(data)} bytes)")
    return 0
