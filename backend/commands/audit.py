"""`steerlab audit verify`: check the audit log's hash chain (exit 1 if it was tampered with).

Recomputes every row's hash in order; an edited row, a deleted or inserted one, or rows cut
off the end are reported with the first entry that does not fit. The head hash it prints
can be noted elsewhere (a lab notebook) to catch a rewrite of the whole chain later.
"""

from __future__ import annotations

import argparse
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", required=True, metavar="ACTION")
    verify = sub.add_parser("verify", help="check the hash chain of the audit log")
    verify.add_argument("--data-dir", default=None, help="database folder (STEERLAB_DATA_DIR)")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from backend.audit import verify_chain
    from backend.core.config import get_settings
    from backend.db import make_engine, make_session_factory, upgrade_database

    settings = get_settings()
    if args.data_dir:
        settings = settings.model_copy(update={"data_dir": Path(args.data_dir)})
    engine = make_engine(settings.resolved_database_url)
    try:
        upgrade_database(engine)
        with make_session_factory(engine)() as db:
            report = verify_chain(db)
    finally:
        engine.dispose()
    if report.ok:
        print(f"audit log intact: {report.entries} entries, head {report.head_hash or '(empty)'}")
        return 0
    print(f"audit log TAMPERED: {report.problem}", file=sys.stderr)
    return 1
