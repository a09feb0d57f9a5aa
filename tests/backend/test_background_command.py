"""`steerlab background`: a command started from a shell (its job leads its process group)
runs in a session of its own at the asked autogroup and thread niceness, read back from
/proc; bad arguments are refused before anything starts."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPORT = """
import os, sys, time
with open(sys.argv[1] + ".tmp", "w") as out:
    with open("/proc/self/autogroup") as group:
        out.write(f"{os.getpid()} {os.getsid(0)} {os.nice(0)} {group.read().strip()}")
os.rename(sys.argv[1] + ".tmp", sys.argv[1])
"""


def steerlab_background(*args: str) -> subprocess.CompletedProcess:
    # process_group=0: the job of a shell, leading its own process group
    return subprocess.run(
        [sys.executable, "-m", "backend.cli", "background", *args],
        capture_output=True, text=True, timeout=60, process_group=0,
    )  # fmt: skip


@pytest.mark.skipif(not Path("/proc/self/autogroup").exists(), reason="kernel without autogroup")
def test_a_shell_job_runs_in_a_session_of_its_own_at_the_asked_niceness(tmp_path):
    report = tmp_path / "report"
    done = steerlab_background("--nice", "7", "--", sys.executable, "-c", REPORT, str(report))
    assert done.returncode == 0, done.stderr
    assert "started" in done.stdout and "at nice 7" in done.stdout
    deadline = time.monotonic() + 60
    while not report.exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    pid, sid, nice, *group = report.read_text().split()
    assert pid == sid  # it leads a session of its own
    assert int(sid) != os.getsid(0)
    assert int(nice) == min(19, os.nice(0) + 7)
    assert group[-2:] == ["nice", "7"]  # the session's autogroup niceness


@pytest.mark.parametrize(
    ("args", "code", "says"),
    [
        (("--nice", "25", "--", "true"), 2, "--nice must be in 0..19"),
        (("--",), 2, "name the command"),
        (("--", "no-such-command-here"), 127, "no command 'no-such-command-here'"),
    ],
)
def test_bad_arguments_are_refused_before_anything_starts(args, code, says):
    done = steerlab_background(*args)
    assert done.returncode == code and says in done.stderr
    assert "started" not in done.stdout
