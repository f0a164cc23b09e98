"""``vsl-lab campaign create|list|show|pause|resume|cancel``: the lab maps a trade-off."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from vsl_lab.cli.remote import _client

ACTIONS = ("create", "list", "show", "pause", "resume", "cancel")


def _number(value: Any) -> str:
    return f"{value:.5g}" if isinstance(value, float) else str(value)


def table(view: dict[str, Any]) -> str:
    """The campaign, its best trials marked ``*``, one line per trial."""
    spec = view["spec"]
    names = [d["field"] for d in spec["space"]]
    objectives = [f"{o['direction'][:3]} {o['metric']}" for o in spec["objectives"]]
    counts = ", ".join(f"{n} {s}" for s, n in view["counts"].items() if n)
    lines = [f"campaign {view['id']} {view['name']!r}: {view['state']}, {view['proposed']} of "
             f"{view['n_trials']} trials ({counts or 'none yet'})",
             f"  {'#':>4} {'state':10s} " + " ".join(f"{n:>14s}" for n in names) + " | "
             + " ".join(f"{o:>24s}" for o in objectives) + " | runs / why"]
    best = set(view["best"])
    for t in view["trials"]:
        values = t["values"] or [None] * len(objectives)
        why = (f"{t['refused_field']}: {t['refused_message']}" if t["refused_field"]
               else t["error"] or ",".join(map(str, t["run_ids"])))
        lines.append(f"{'*' if t['number'] in best else ' '} {t['number']:>4} {t['state']:10s} "
                     + " ".join(f"{_number(t['params'].get(n)):>14s}" for n in names) + " | "
                     + " ".join(f"{_number(v) if v is not None else '-':>24s}" for v in values)
                     + f" | {why[:100]}")
    return "\n".join(lines)


def cmd_campaign(args: argparse.Namespace) -> int:
    with _client(args) as lab:
        if args.action == "list":
            for c in lab.campaigns(limit=args.limit)["items"]:
                print(f"{c['id']:>5} {c['state']:10s} {c['proposed']:>4}/{c['n_trials']:<4} "
                      f"{c['name']}")
            return 0
        if args.target is None:
            sys.exit(f"vsl-lab campaign {args.action} needs "
                     + ("a campaign spec file (JSON)" if args.action == "create"
                        else "a campaign id"))
        if args.action == "create":
            path = Path(args.target)
            try:
                spec = json.loads(path.read_text())
            except (OSError, ValueError) as exc:
                sys.exit(f"cannot read the campaign spec {path}: {exc}")
            view = lab.create_campaign(spec)
            print(f"campaign {view['id']} started: {view['n_trials']} trials")
            if args.wait:
                view = lab.wait_campaign(view["id"])
                print(table(view))
            return 0
        try:
            campaign_id = int(args.target)
        except ValueError:
            sys.exit(f"a campaign id is a number, got {args.target!r}")
        if args.action == "show":
            view = lab.campaign(campaign_id)
        else:
            view = getattr(lab, f"{args.action}_campaign")(campaign_id)
        print(table(view))
    return 0


def add_commands(remote: Any) -> None:
    """Register ``campaign`` (``remote`` makes a sub-parser with --url and --token)."""
    c = remote("campaign", "optimise over a spec's fields: create, list, show, pause, "
                           "resume, cancel")
    c.add_argument("action", choices=ACTIONS)
    c.add_argument("target", nargs="?", default=None,
                   help="create: the campaign spec (JSON file); the others: a campaign id")
    c.add_argument("--wait", action="store_true", help="create: wait, then print the trials")
    c.add_argument("--limit", type=int, default=50, help="list: how many (default 50)")
    c.set_defaults(func=cmd_campaign)
