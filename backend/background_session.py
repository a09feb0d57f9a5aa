"""Start a command in a session of its own at a lower CPU priority: how `steerlab run`
starts the services that are not the rig (the server, the 3D view).

With autogroup on (Linux's `kernel.sched_autogroup_enabled`, the default of most
distributions' kernels), the normal scheduler first shares the CPU between sessions, each
weighing as much as a nice-0 thread whatever the niceness of its threads, and only then
between the threads of a session: a service at nice 10 in the rig's session still takes
its CPU out of the rig's share. Here the command gets a session of its own (so its own
autogroup), that autogroup's niceness (`/proc/self/autogroup`, which any user may raise for
their own sessions), the same niceness for its threads (`nice`, for kernels without
autogroup), and the signal `SIGTERM` when the supervisor that started it dies (a session
of its own no longer gets the terminal's Ctrl-C, nor a kill of the supervisor's process
group). Then it execs the command, which keeps this process's id.

    python -m backend.background_session NICE COMMAND [ARG ...]
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
from typing import NoReturn

PR_SET_PDEATHSIG = 1
"""prctl(2) option: the signal this process gets when the thread that started it ends."""


def check_nice(nice: int) -> None:
    """ValueError unless `nice` is a niceness a service or a background session may take."""
    if isinstance(nice, bool) or not isinstance(nice, int) or not 0 <= nice <= 19:
        raise ValueError(f"nice must be in 0..19, got {nice!r}")


def enter_background_session(nice: int, *, end_with_parent: bool = True) -> None:
    """Leave the caller's session for a new one at autogroup (and thread) niceness `nice`;
    `end_with_parent`: to be sent SIGTERM when the parent ends (a supervised service).
    The caller must not lead its process group (setsid(2)): a service started by the
    supervisor does not; `steerlab background` forks first when it does."""
    check_nice(nice)
    if end_with_parent:
        parent = os.getppid()
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
        if os.getppid() != parent:  # the parent ended before the request was made
            raise SystemExit("the supervisor ended while this service started")
    if os.getpid() != os.getsid(0):
        os.setsid()
    try:
        with open("/proc/self/autogroup", "w") as autogroup:
            autogroup.write(str(nice))
    except OSError:
        pass  # a kernel without autogroup: the threads' niceness below is what counts
    os.nice(nice)


def exec_in_background_session(
    nice: int, command: list[str], *, end_with_parent: bool = True
) -> NoReturn:
    """:func:`enter_background_session`, then replace this process by `command`; one that
    cannot be started exits 127, naming it on stderr."""
    enter_background_session(nice, end_with_parent=end_with_parent)
    try:
        os.execvp(command[0], command)
    except OSError as error:
        sys.stderr.write(f"cannot start {command[0]}: {error}\n")
    os._exit(127)


def main(argv: list[str]) -> int:
    if len(argv) < 2:
        raise SystemExit(__doc__.strip().splitlines()[-1].strip())
    exec_in_background_session(int(argv[0]), argv[1:])


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
