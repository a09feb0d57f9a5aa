"""The `steerlab` command line: one subcommand per lab task.

Each subcommand is registered in `COMMANDS` as (help text, module path). Its module in
`backend/commands/` is thin: `add_arguments(parser)` declares the options and `run(args)`
does the work, importing heavy packages only inside `run`, so a rig PC never imports the
web server and `steerlab --help` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import sys

COMMANDS: dict[str, tuple[str, str]] = {
    "run": ("Run the whole lab on this machine, supervised", "backend.commands.run"),
    "rig-health": ("Check that the rig's nodes report health", "backend.commands.rig_health"),
    "router": ("A zenoh router for a lab of several machines", "backend.commands.router"),
    "serve": ("The experiment server (API) on 127.0.0.1:8000", "backend.commands.serve"),
    "user": ("Accounts: add, list, passwd, role, disable", "backend.commands.user"),
    "audit": ("Audit log: verify its hash chain", "backend.commands.audit"),
    "analyze": ("Statistics, Table 1 and plots from a measures table", "backend.commands.analyze"),
    "sim": ("The rig's real-time simulation node", "backend.commands.sim"),
    "controller": ("The rig's guidance controller node", "backend.commands.controller"),
    "view": ("The viser 3D view: live rig, driver's view, replay", "backend.commands.view"),
    "simulate": ("The whole study in silico with simulated drivers", "backend.commands.simulate"),
    "power": ("Power and sample size from the simulated cohort", "backend.commands.power"),
    "calibrate": ("Fit the simulated cohort to the paper's Table 1", "backend.commands.calibrate"),
    "road": ("Roads as OpenDRIVE: export and import .xodr", "backend.commands.road"),
    "wordings": ("Questionnaire wordings of the lab: template, check", "backend.commands.wordings"),
    "background": (
        "Start heavy work beside the rig (the browser) in a session of its own",
        "backend.commands.background",
    ),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="steerlab", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (help_text, module_path) in COMMANDS.items():
        module = importlib.import_module(module_path)
        command_parser = sub.add_parser(name, help=help_text, description=help_text)
        module.add_arguments(command_parser)
        command_parser.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    from pydantic import ValidationError

    args = build_parser().parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt:  # a Ctrl-C before the command installed its signal handlers
        return 130
    except ValidationError as error:  # a bad STEERLAB_* setting: say which, no traceback
        from backend.core.setting_checks import describe_validation_error

        for line in describe_validation_error(error):
            print(f"steerlab: bad setting {line}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
