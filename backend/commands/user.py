"""`steerlab user`: accounts (add, list, passwd, role, disable), each change audited.

Roles: administrator (accounts and everything), experimenter (runs sessions), analyst
(reads studies and exports only). The audit entries name the operating-system user
(``cli:<user>``).
"""

from __future__ import annotations

import argparse
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--data-dir", default=None, help="database folder (STEERLAB_DATA_DIR)")
    secret = argparse.ArgumentParser(add_help=False)
    secret.add_argument(
        "--password-stdin",
        action="store_true",
        help="read the password from standard input instead of prompting",
    )
    sub = parser.add_subparsers(dest="action", required=True, metavar="ACTION")
    add = sub.add_parser("add", help="add an account", parents=[common, secret])
    add.add_argument("name")
    add.add_argument(
        "--role",
        choices=["administrator", "experimenter", "analyst"],
        default="experimenter",
        help="what the account may do (default experimenter)",
    )
    sub.add_parser("list", help="list the accounts", parents=[common])
    passwd = sub.add_parser("passwd", help="set a new password", parents=[common, secret])
    passwd.add_argument("name")
    role = sub.add_parser("role", help="change an account's role", parents=[common])
    role.add_argument("name")
    role.add_argument("role", choices=["administrator", "experimenter", "analyst"])
    disable = sub.add_parser(
        "disable", help="disable an account (its logins end)", parents=[common]
    )
    disable.add_argument("name")


def _password(args: argparse.Namespace) -> str:
    if args.password_stdin:
        return sys.stdin.readline().rstrip("\n")
    import getpass

    first = getpass.getpass("password: ")
    if getpass.getpass("again: ") != first:
        raise ValueError("the passwords differ")
    return first


def cli_actor() -> str:
    import getpass

    try:
        return f"cli:{getpass.getuser()}"
    except (KeyError, OSError):  # no name for this uid (a container)
        import os

        return f"cli:uid{os.getuid()}"


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from sqlalchemy import select

    from backend import auth
    from backend.audit import audit
    from backend.core.config import get_settings
    from backend.db import make_engine, make_session_factory, session_scope, upgrade_database
    from backend.models import Experimenter, LoginSession

    settings = get_settings()
    if args.data_dir:
        settings = settings.model_copy(update={"data_dir": Path(args.data_dir)})
    engine = make_engine(settings.resolved_database_url)
    upgrade_database(engine)
    factory = make_session_factory(engine)
    try:
        with session_scope(factory) as db:
            if args.action == "list":
                for e in db.scalars(select(Experimenter).order_by(Experimenter.username)):
                    print(f"{e.username}\t{e.role}\t{'active' if e.is_active else 'disabled'}")
                return 0
            if args.action == "add":
                auth.create_experimenter(db, args.name, _password(args), args.role)
                audit(db, cli_actor(), "user.add", f"user:{args.name}", role=args.role)
                print(f"added {args.role} {args.name!r}")
                return 0
            experimenter = db.scalar(select(Experimenter).where(Experimenter.username == args.name))
            if experimenter is None:
                raise ValueError(f"no experimenter {args.name!r}")
            if args.action == "role":
                experimenter.role = args.role
                audit(db, cli_actor(), "user.update", f"user:{args.name}", role=args.role)
                print(f"role: {args.name!r} is now {args.role}")
                return 0
            if args.action == "passwd":
                password = _password(args)
                problem = auth.password_problem(password, args.name)
                if problem:
                    raise ValueError(problem)
                experimenter.password_hash = auth.hash_password(password)
                audit(db, cli_actor(), "user.update", f"user:{args.name}", credential_reset=True)
            else:
                experimenter.is_active = False
                audit(db, cli_actor(), "user.update", f"user:{args.name}", active=False)
            for login in db.scalars(
                select(LoginSession).where(LoginSession.experimenter_id == experimenter.id)
            ):
                login.revoked = True
            print(f"{args.action}: {args.name!r} done")
            return 0
    except ValueError as error:
        print(f"steerlab user: {error}", file=sys.stderr)
        return 2
    finally:
        engine.dispose()
