"""The ``vsl-lab`` command: its parser and ``main``, and the commands that run in this process
(serve, api, worker, db upgrade/backup/restore, token create); the commands that talk to a
running server (submit, sweep, queue, runs, export, calibrate) are in :mod:`.remote` and
:mod:`.calibrate`."""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from pathlib import Path
from typing import Any

from vsl_lab.cli.calibrate import add_commands as add_calibration_commands
from vsl_lab.cli.campaign import add_commands as add_campaign_commands
from vsl_lab.cli.remote import (
    DEFAULT_COLUMNS,
    cmd_export,
    cmd_queue,
    cmd_runs,
    cmd_submit,
    cmd_sweep,
    run_columns,
)
from vsl_lab.settings import Settings

__all__ = ["DEFAULT_COLUMNS", "main", "parser", "run_columns"]


def _uvicorn(settings: Settings, app: Any, processes: int = 1) -> None:
    import uvicorn

    # forwarded headers only from configured proxies (uvicorn would trust 127.0.0.1 by default)
    proxies = [p.strip() for p in settings.forwarded_allow_ips.split(",") if p.strip()]
    extra: dict[str, Any] = {}
    if processes > 1:  # uvicorn's supervisor imports the app in each process
        app, extra = "vsl_lab.api.app:create_api_app", {"factory": True, "workers": processes}
    uvicorn.run(app, host=settings.host, port=settings.port, log_level=settings.log_level,
                timeout_graceful_shutdown=30, proxy_headers=bool(proxies),
                forwarded_allow_ips=proxies or None, **extra)


def _logging(settings: Settings) -> None:
    logging.basicConfig(level=settings.log_level.upper(),
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")


def cmd_serve(args: argparse.Namespace) -> int:
    from vsl_lab.api.app import create_app

    settings = Settings()
    _logging(settings)
    app = create_app(settings)
    print(f"VSL Lab on http://{settings.host}:{settings.port} (API docs at /docs)", flush=True)
    _uvicorn(settings, app)
    return 0


def cmd_api(args: argparse.Namespace) -> int:
    from vsl_lab.api.app import create_app

    settings = Settings()
    _logging(settings)
    print(f"VSL Lab API on http://{settings.host}:{settings.port} (API docs at /docs), "
          f"{args.processes} process(es), no worker: start 'vsl-lab worker' too", flush=True)
    _uvicorn(settings, create_app(settings, role="api"), args.processes)
    return 0


def cmd_worker(args: argparse.Namespace) -> int:
    import signal
    import threading

    from vsl_lab.lab import Lab
    from vsl_lab.services.leases import RigTaken

    overrides: dict[str, Any] = {"viewer_enabled": False}
    if args.rig:
        overrides["rig"] = args.rig
    settings = Settings(**overrides)
    _logging(settings)
    if args.nice:
        if settings.rig != "sim":
            print(f"vsl-lab worker: --nice is for a simulated rig only (--rig sim), not for "
                  f"{settings.rig}: a bridged rig's worker runs the rig's control link, which "
                  "must never wait behind other work for the CPU", file=sys.stderr)
            return 2
        os.nice(args.nice)  # batch work: the API's requests get the CPU first
    lab = Lab(settings, role="worker")
    try:
        lab.start()
    except RigTaken as exc:
        lab.stop()
        print(f"vsl-lab worker: {exc}", file=sys.stderr)
        return 3
    assert lab.worker is not None
    print(f"VSL Lab worker {lab.worker.worker_id} on rig {settings.rig} "
          f"(lease {settings.worker_lease_s:g} s, nice {os.nice(0)})", flush=True)
    done = threading.Event()

    def on_signal(signum: int, _frame: Any) -> None:
        done.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    while not done.wait(1.0):
        if lab.worker.let_go_of_rig:  # another worker took the rig while this one hung
            print(f"vsl-lab worker: another worker holds the lease on the rig "
                  f"{settings.rig} now (this one's expired); this worker closed its link "
                  "to the rig and exits", file=sys.stderr)
            lab.stop()
            return 3
    lab.stop()  # a running item is stopped safely and marked aborted
    return 0


def cmd_db_upgrade(_: argparse.Namespace) -> int:
    from vsl_lab.db.migrate import upgrade

    settings = Settings()
    upgrade(settings.database_url)
    print(f"database at {settings.database_url} is up to date")
    return 0


def cmd_db_backup(args: argparse.Namespace) -> int:
    from vsl_lab.db.engine import backup

    settings = Settings()
    from vsl_lab.db.engine import is_postgres

    size = backup(settings.database_url, args.destination)
    if is_postgres(settings.database_url):
        print(f"backed up the PostgreSQL database to {args.destination} ({size} bytes, "
              "pg_dump custom format); restore with 'vsl-lab db restore'")
    else:
        print(f"backed up {settings.database_url} to {args.destination} ({size} pages, "
              "integrity ok); restore with 'vsl-lab db restore' or by pointing "
              "VSL_LAB_DATABASE_URL at the copy")
    from vsl_lab.services.artifacts import backup_beside

    print(backup_beside(settings.series_url, args.destination))
    return 0


def cmd_db_restore(args: argparse.Namespace) -> int:
    from vsl_lab.db.engine import restore
    from vsl_lab.db.migrate import upgrade

    settings = Settings()
    if not args.yes:
        sys.exit("restore replaces the database at VSL_LAB_DATABASE_URL: stop every server "
                 "and worker, then run again with --yes")
    restore(settings.database_url, args.source)
    from vsl_lab.services.artifacts import restore_beside

    print(restore_beside(settings.series_url, args.source))
    upgrade(settings.database_url, artifacts_url=settings.series_url)  # e.g. an older backup
    print(f"restored {args.source} into the database; start the server again")
    return 0


def database_problem(url: str) -> str | None:
    """Why ``url`` is not a database that a server uses (None when it is): it must exist and
    be migrated to this version's schema, as a server leaves it on its first start."""
    import sqlalchemy as sa
    from alembic.runtime.migration import MigrationContext
    from alembic.script import ScriptDirectory

    from vsl_lab.db.engine import normalize_url
    from vsl_lab.db.migrate import alembic_config

    url = normalize_url(url)
    path = url.split("///", 1)[1] if url.startswith("sqlite") and "///" in url else None
    if path is not None and (path in ("", ":memory:") or not Path(path).is_file()):
        return f"no database file {Path(path).resolve() if path else '(in memory)'}"
    heads = set(ScriptDirectory.from_config(alembic_config(url)).get_heads())
    engine = sa.create_engine(url)
    try:
        with engine.connect() as conn:
            current = set(MigrationContext.configure(conn).get_current_heads())
    except sa.exc.SQLAlchemyError as exc:
        reason = str(getattr(exc, "orig", None) or exc).strip().splitlines()[0]
        return f"cannot open the database ({reason})"
    finally:
        engine.dispose()
    if not current:
        return "the database has no VSL Lab schema (no server has used it)"
    if current != heads:
        return (f"the database's schema is at {', '.join(sorted(current))}, not this version's "
                f"{', '.join(sorted(heads))} (run 'vsl-lab db upgrade')")
    return None


def cmd_token_create(args: argparse.Namespace) -> int:
    from vsl_lab.db.engine import make_engine, make_sessionmaker
    from vsl_lab.db.migrate import upgrade
    from vsl_lab.services import audit
    from vsl_lab.services.auth import create_token

    settings = Settings()
    if args.create:
        upgrade(settings.database_url)
    else:
        problem = database_problem(settings.database_url)
        if problem is not None:
            print(f"vsl-lab token create: {problem}: {settings.database_url} "
                  "(VSL_LAB_DATABASE_URL). Give the URL the server uses, or start the server "
                  "once, or pass --create to make this database.", file=sys.stderr)
            return 2
    engine = make_engine(settings.database_url)
    with make_sessionmaker(engine).begin() as session:
        row, secret = create_token(session, args.name or args.role, args.role)
        audit.record(session, "cli", "token_create", str(row.id), role=args.role)
        name, token_id = row.name, row.id
    engine.dispose()
    print(secret)
    print(f"created {args.role} token {name!r} (id {token_id}) in {settings.database_url}; "
          "servers on this database accept it", file=sys.stderr)
    return 0


def _niceness(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = -1
    if not 0 <= value <= 19:
        raise argparse.ArgumentTypeError(f"must be an integer from 0 to 19, got {text!r}")
    return value


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="vsl-lab", description="VSL Lab: server, queue and runs.")
    p.add_argument("--url", default=os.environ.get("VSL_LAB_URL", "http://127.0.0.1:8000"),
                   help="the server of the commands that talk to one (default: $VSL_LAB_URL "
                        "or http://127.0.0.1:8000); also accepted after the command")
    p.add_argument("--token", default=None, help="default: $VSL_LAB_TOKEN; also accepted "
                                                 "after the command")
    sub = p.add_subparsers(dest="command", required=True)
    sub.add_parser("serve", help="run the server: API, one worker and the 3D viewer "
                   "(settings from VSL_LAB_* variables)").set_defaults(func=cmd_serve)
    api = sub.add_parser("api", help="run the API and dashboard only, no worker (any number "
                         "of these on one database)")
    api.add_argument("--processes", type=int, default=1,
                     help="uvicorn worker processes on VSL_LAB_PORT (default 1)")
    api.set_defaults(func=cmd_api)
    wk = sub.add_parser("worker", help="claim and run queued items on a rig (several with "
                        "--rig sim; exactly one per bridged rig)")
    wk.add_argument("--rig", help="sim or bridge://host:port (default: $VSL_LAB_RIG)")
    wk.add_argument("--nice", type=_niceness, default=0, metavar="N",
                    help="simulated rig only: lower this worker's CPU priority by N (1-19, "
                         "os.nice) so that API processes on the same cores answer first")
    wk.set_defaults(func=cmd_worker)
    sub.add_parser("rig-emulator", add_help=False,
                   help="the device side of the bridge: vsl-lab rig-emulator --help")
    db = sub.add_parser("db", help="database maintenance").add_subparsers(dest="db", required=True)
    db.add_parser("upgrade", help="apply pending migrations").set_defaults(func=cmd_db_upgrade)
    bk = db.add_parser("backup", help="online backup to a new file (SQLite: a copy; "
                       "PostgreSQL: pg_dump's custom format)")
    bk.add_argument("destination")
    bk.set_defaults(func=cmd_db_backup)
    rs = db.add_parser("restore", help="replace the database with a backup (servers stopped)")
    rs.add_argument("source")
    rs.add_argument("--yes", action="store_true", help="yes, replace the database")
    rs.set_defaults(func=cmd_db_restore)
    tok = sub.add_parser("token", help="tokens").add_subparsers(dest="token", required=True)
    create = tok.add_parser("create", help="create a token and print it once")
    create.add_argument("--role", choices=("viewer", "operator", "admin"), required=True)
    create.add_argument("--name", help="a label for the token (default: the role)")
    create.add_argument("--create", action="store_true",
                        help="create and migrate the database if it does not exist yet "
                             "(by default it must be one a server has used)")
    create.set_defaults(func=cmd_token_create)

    def remote(name: str, help_: str) -> argparse.ArgumentParser:
        sp = sub.add_parser(name, help=help_)
        # the same options as before the command; SUPPRESS: given here, they override those
        # (argparse would otherwise overwrite a value given before the command with None)
        sp.add_argument("--url", default=argparse.SUPPRESS,
                        help="the server (default: $VSL_LAB_URL or http://127.0.0.1:8000)")
        sp.add_argument("--token", default=argparse.SUPPRESS, help="default: $VSL_LAB_TOKEN")
        return sp

    s = remote("submit", "queue an experiment spec (JSON: one spec, a list, or {items: [...]})")
    s.add_argument("spec")
    s.add_argument("--wait", action="store_true", help="wait for the run(s), with progress")
    s.set_defaults(func=cmd_submit)
    sw = remote("sweep", "queue a sweep of one field: start, start + step, … up to stop")
    sw.add_argument("spec", help="the base experiment: a JSON spec file, or 'motion'/'impact' "
                                 "for the paper's defaults")
    sw.add_argument("--field", required=True, help="e.g. impact_speed_m_s")
    sw.add_argument("--start", type=float, required=True)
    sw.add_argument("--stop", type=float, required=True)
    sw.add_argument("--step", type=float, required=True,
                    help="≠ 0; the values keep its precision (0.1 → 0.3, not 0.30000000000000004)")
    sw.add_argument("--wait", action="store_true", help="wait for the runs, with progress")
    sw.add_argument("--dry-run", action="store_true", help="print the values, queue nothing")
    sw.set_defaults(func=cmd_sweep)
    remote("queue", "show the running and queued items").set_defaults(func=cmd_queue)
    r = remote("runs", "list runs with the filter language")
    r.add_argument("--filter", default="", help="e.g. \"kind = 'impact' and hic15 < 0.01\"")
    r.add_argument("--sort", default="-id")
    r.add_argument("--limit", type=int, default=50, help="rows to show (default 50)")
    r.add_argument("--columns", default="default",
                   help="'default', 'all' (every parameter and metric) or a comma-separated "
                        "list, e.g. id,controller,tip_deflection_rms_mm")
    r.set_defaults(func=cmd_runs)
    e = remote("export", "download a run's time series")
    e.add_argument("run_id", type=int)
    e.add_argument("--format", choices=("csv", "npz"), default="csv")
    e.add_argument("--out")
    e.set_defaults(func=cmd_export)
    add_calibration_commands(remote)
    add_campaign_commands(remote)
    return p


VALUE_OPTIONS = ("--sort", "--filter", "--start", "--stop", "--step", "--fit")
"""Options whose value may start with '-' (``--sort -hic15``)."""


def _joined_values(argv: list[str]) -> list[str]:
    """``--sort -hic15`` as ``--sort=-hic15``: argparse would read ``-hic15`` as an option."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        if argv[i] in VALUE_OPTIONS and i + 1 < len(argv) and argv[i + 1].startswith("-"):
            out.append(f"{argv[i]}={argv[i + 1]}")
            i += 2
            continue
        out.append(argv[i])
        i += 1
    return out


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["rig-emulator"]:  # its own options, parsed by the emulator
        from vsl_lab.rig.emulator import main as emulator_main

        return emulator_main(argv[1:])
    args = parser().parse_args(_joined_values(argv))
    try:
        return int(args.func(args))
    except Exception as exc:  # show a user's error as one line, not a traceback
        from vsl_lab.client import LabError, ServerUnreachable

        if isinstance(exc, ServerUnreachable):
            print(f"vsl-lab: {exc}", file=sys.stderr)
            return 3

        if isinstance(exc, LabError | FileNotFoundError | FileExistsError |
                      json.JSONDecodeError | ValueError):
            print(f"vsl-lab: {exc}", file=sys.stderr)
            for err in getattr(exc, "errors", []):
                print(f"  {err.get('path')}: {err.get('message')}", file=sys.stderr)
            return 2
        raise
