"""``vsl-lab calibrate`` and ``vsl-lab calibrations``: the rig model from its own runs."""

from __future__ import annotations

import argparse
from typing import Any

from vsl_lab.cli.remote import PROGRESS, _client


def _table(cal: dict[str, Any]) -> str:
    res = cal.get("result") or {}
    est, err, start = res.get("estimates", {}), res.get("stderr", {}), res.get("initial", {})
    prev = (cal.get("previous") or {}).get("estimates", {})
    kind = (f"contact law of the {cal.get('covering')} covering" if cal.get("kind") == "contact"
            else f"motion, {cal.get('method') or 'closed_loop'}")
    lines = [f"calibration {cal['id']} ({kind}): {cal['status']}"
             f"{' (active)' if cal.get('active') else ''}, runs {cal['run_ids']}"]
    if cal.get("error"):
        lines.append(f"  error: {cal['error']}")
    if est or res.get("not_identifiable"):
        lines.append(f"  {'parameter':32s} {'nominal':>11s} {'previous':>11s} {'estimate':>11s}"
                     f" {'± stderr':>10s}")
        for name in cal["fit"]:
            if name in est:
                p = f"{prev[name]:11.5g}" if name in prev else f"{'-':>11s}"
                lines.append(f"  {name:32s} {start.get(name, float('nan')):11.5g} {p} "
                             f"{est[name]:11.5g} {err[name]:10.2g}")
            else:
                why = res.get("not_identifiable", {}).get(name, "")
                lines.append(f"  {name:32s} not identifiable: {why}")
        for c, after in res.get("residual_rms", {}).items():
            lines.append(f"  residual RMS {c:20s} {res['initial_residual_rms'][c]:.4g} → "
                         f"{after:.4g}")
    return "\n".join(lines)


def run_ids(text: str) -> list[int]:
    """``--runs 1,2,5``."""
    try:
        ids = [int(i) for i in text.split(",") if i.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--runs takes comma-separated run ids, e.g. 3,4,7; got {text!r}") from None
    if not ids:
        raise argparse.ArgumentTypeError("--runs needs at least one run id")
    return ids


def cmd_calibrate(args: argparse.Namespace) -> int:
    fit = [f.strip() for f in args.fit.split(",") if f.strip()] if args.fit else None
    ids = args.runs
    with _client(args) as lab:
        cal = lab.calibrate(filter=args.filter, fit=fit, run_ids=ids, note=args.note,
                            method=args.method, kind="contact" if args.contact else None,
                            covering=args.contact)
        print(f"queued calibration {cal['id']} (queue item {cal['item_id']}) on runs "
              f"{cal['run_ids']}, fitting {', '.join(cal['fit'])}")
        if not (args.wait or args.activate):
            return 0
        from tqdm import tqdm

        with tqdm(total=100, desc=f"calibration {cal['id']}", bar_format=PROGRESS) as bar:
            def show(fraction: float) -> None:
                bar.update(round(100 * fraction) - bar.n)

            cal = lab.wait_calibration(cal["id"], progress=show)
        print(_table(lab.calibration(cal["id"])))
        if args.activate:
            lab.activate_calibration(cal["id"])
            print(f"calibration {cal['id']} is now the rig's model")
    return 0


def cmd_calibrations(args: argparse.Namespace) -> int:
    with _client(args) as lab:
        if args.deactivate:
            lab.deactivate_calibration()
            print("the rig's nominal model is in use")
            return 0
        if args.activate is not None:
            lab.activate_calibration(args.activate)
            print(f"calibration {args.activate} is now the rig's model")
            return 0
        if args.show is not None:
            print(_table(lab.calibration(args.show)))
            return 0
        listed = lab.calibrations()
    if not listed["items"]:
        print("no calibrations yet (vsl-lab calibrate --filter ...)")
    for cal in listed["items"]:
        mark = "*" if cal["id"] == listed["active_id"] else " "
        print(f"{mark}{cal['id']:>5}  {cal['status']:<9} runs {len(cal['run_ids']):>2}  "
              f"{','.join(cal['fit'])}  by {cal['created_by']}")
    print(f"{listed['count']} calibration(s); * active"
          if listed["active_id"] is not None else f"{listed['count']} calibration(s); "
          "the nominal model is in use")
    return 0


def add_commands(remote: Any) -> None:
    """Register the commands (``remote`` makes a sub-parser with --url and --token)."""
    c = remote("calibrate", "identify the rig's parameters from stored runs (in a worker)")
    c.add_argument("--filter", default=None,
                   help="runs to fit, e.g. \"kind = 'excitation' and tag = 'rig-2'\"")
    c.add_argument("--runs", default=None, type=run_ids, help="or: comma-separated run ids")
    c.add_argument("--fit", default=None, help="comma-separated parameters (default: Coulomb "
                   "and viscous friction, payload mass, link damping)")
    c.add_argument("--note", default=None)
    c.add_argument("--method", default=None, choices=("closed_loop", "output_error"),
                   help="how a motion calibration fits: closed_loop (the controller re-simulated) "
                   "or output_error (the open-loop plant on the recorded torque); default: "
                   "output_error if any run was recorded under PDESO/PDESODF")
    c.add_argument("--contact", default=None, choices=("rigid", "foam"), metavar="COVERING",
                   help="fit this covering's contact law (stiffness, exponent, restitution) "
                   "from its impact runs instead of the plant")
    c.add_argument("--wait", action="store_true", help="wait, with progress, and print it")
    c.add_argument("--activate", action="store_true",
                   help="wait, then make it the rig's model")
    c.set_defaults(func=cmd_calibrate)
    ls = remote("calibrations", "list calibrations, show one, or choose the active one")
    ls.add_argument("--show", type=int, default=None, metavar="ID")
    ls.add_argument("--activate", type=int, default=None, metavar="ID")
    ls.add_argument("--deactivate", action="store_true", help="back to the nominal model")
    ls.set_defaults(func=cmd_calibrations)
