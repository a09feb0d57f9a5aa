"""`steerlab background`: start heavy work beside the rig in a session of its own.

    steerlab background [--nice 10] -- chromium http://127.0.0.1:8000/console

For the browser that shows the console and the 3D view (the heaviest process beside the
rig on a PC without a GPU) or any other heavy job on the rig's PC. With autogroup on (most
Linux distributions' kernels), the normal scheduler shares the CPU between sessions first,
and `nice -n 10 chromium` changes nothing for the rig; a session of its own at a lower
autogroup niceness does, and needs no rights (docs/rig.md, "Sessions count first"). The
command keeps running when the terminal closes (it has no terminal of its own); started
from a shell, steerlab prints the command's process id and returns at once.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--nice", type=int, default=10,
        help="autogroup and thread niceness of the command's session, 0-19 (default 10)",
    )  # fmt: skip
    parser.add_argument(
        "command", nargs=argparse.REMAINDER,
        help="the command and its arguments (after --), e.g. -- chromium URL",
    )  # fmt: skip


def run(args: argparse.Namespace) -> int:
    from backend.background_session import check_nice, exec_in_background_session

    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    if not command:
        print("steerlab background: name the command to start, e.g. -- chromium", file=sys.stderr)
        return 2
    try:
        check_nice(args.nice)
    except ValueError as error:
        print(f"steerlab background: --{error}", file=sys.stderr)
        return 2
    if shutil.which(command[0]) is None:
        print(f"steerlab background: no command {command[0]!r} found", file=sys.stderr)
        return 127
    if os.getpgrp() == os.getpid():  # a shell's job leads its group, and setsid refuses that
        child = os.fork()
        if child:
            print(f"steerlab background: started {command[0]} (pid {child}) at nice {args.nice}")
            return 0
    exec_in_background_session(args.nice, command, end_with_parent=False)
