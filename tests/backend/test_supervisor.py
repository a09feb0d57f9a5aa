"""The supervisor restarts a crashed service, gives up on one that cannot start, runs each
at its niceness and stops everything cleanly (real processes)."""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import time
from pathlib import Path

import pytest
from server_harness import thread_niceness, wait_for

from backend.supervisor import ServiceSpec, Supervisor

SLEEPER = (sys.executable, "-c", "import time\nwhile True: time.sleep(0.05)")
READY = "import os\nos.write(int(os.environ['STEERLAB_READY_FD']), b'1')\n"
"""A child's first lines: it says it is up (as every steerlab service does once it is, with
`controller.health.tell_supervisor_ready`: see the niceness test)."""
UP_SLEEPER = (sys.executable, "-c", READY + "import time\nwhile True: time.sleep(0.05)")


@contextlib.contextmanager
def running(supervisor: Supervisor, poll_interval: float):
    """``supervisor.run`` in a thread for the ``with`` block; stopped and joined after it."""
    thread = threading.Thread(target=supervisor.run, kwargs={"poll_interval": poll_interval})
    thread.start()
    try:
        yield
    finally:
        supervisor.stop()
        thread.join(15)


def test_kill_9_is_restarted_and_reported():
    snapshots = []
    supervisor = Supervisor(
        [ServiceSpec("node", SLEEPER)],
        min_backoff=0.05,
        on_change=snapshots.append,
        log=lambda line: None,
    )
    with running(supervisor, poll_interval=0.02):
        assert wait_for(lambda: supervisor.status["node"].running)
        first_pid = supervisor.status["node"].pid
        os.kill(first_pid, signal.SIGKILL)
        assert wait_for(lambda: supervisor.status["node"].starts == 2)
        assert supervisor.status["node"].pid != first_pid
        assert supervisor.status["node"].last_exit_code == -signal.SIGKILL
        kinds = [event["event"] for event in supervisor.events]
        assert kinds[:3] == ["started", "exited", "restarted"]
        assert snapshots[-1]["services"]["node"]["restarts"] == 1
    assert not supervisor.status["node"].running
    assert supervisor.events[-1]["event"] == "stopped"


def test_back_off_doubles_for_a_crash_loop():
    # it says it is up, then crashes the same way each time: a crash, never given up on
    crasher = (sys.executable, "-c", READY + "raise SystemExit(3)")
    supervisor = Supervisor(
        [ServiceSpec("crasher", crasher)],
        min_backoff=0.05,
        max_backoff=0.2,
        log=lambda line: None,
    )
    with running(supervisor, poll_interval=0.01):
        assert wait_for(lambda: supervisor.status["crasher"].starts >= 4)
    delays = [e["restart_in"] for e in supervisor.events if e["event"] == "exited"]
    assert delays[:3] == [0.05, 0.1, 0.2]
    assert all(e["code"] == 3 for e in supervisor.events if e["event"] == "exited")


def test_stop_sends_sigint_first():
    # A service that exits 0 on SIGINT is never SIGKILLed.
    graceful = (
        sys.executable,
        "-c",
        "import signal, sys, time\n"
        "signal.signal(signal.SIGINT, lambda *a: sys.exit(0))\n"
        "while True: time.sleep(0.05)",
    )
    supervisor = Supervisor([ServiceSpec("graceful", graceful)], log=lambda line: None)
    supervisor.poll()
    assert wait_for(lambda: supervisor.status["graceful"].running)
    time.sleep(0.3)  # let it install its handler
    supervisor.stop_all()
    assert supervisor.status["graceful"].last_exit_code == 0


def test_rejects_bad_service_lists():
    with pytest.raises(ValueError, match="at least one"):
        Supervisor([])
    with pytest.raises(ValueError, match="unique"):
        Supervisor([ServiceSpec("a", SLEEPER), ServiceSpec("a", SLEEPER)])


def test_gives_up_on_a_service_that_fails_at_start_up_twice_the_same_way():
    # a bad setting: the same error, the same exit code, right after each start
    failing = (
        sys.executable,
        "-c",
        "import sys\nprint('Traceback (most recent call last): ...', file=sys.stderr)\n"
        "print('ValueError: password must have at least 8 characters', file=sys.stderr)\n"
        "raise SystemExit(1)",
    )
    lines = []
    supervisor = Supervisor(
        [ServiceSpec("backend", failing), ServiceSpec("node", SLEEPER)],
        min_backoff=0.05,
        log=lines.append,
    )
    with running(supervisor, poll_interval=0.02):
        assert wait_for(lambda: supervisor.status["backend"].gave_up is not None)
        time.sleep(0.3)  # it is not started a third time
        assert supervisor.status["backend"].starts == 2
        assert supervisor.status["node"].running  # the others go on
    reason = supervisor.snapshot()["services"]["backend"]["gave_up"]
    assert "twice" in reason and "exit code 1" in reason
    assert "ValueError: password must have at least 8 characters" in reason
    assert any(
        line.startswith("[supervisor] backend: gave up: failed at start-up") for line in lines
    )


def test_a_different_failure_each_time_is_restarted():
    counter = f"{os.getpid()}-{time.monotonic_ns()}"
    varying = (
        sys.executable,
        "-c",
        "import sys, time\n"
        f"print('attempt', time.monotonic_ns(), {counter!r}, file=sys.stderr)\n"
        "raise SystemExit(1)",
    )
    supervisor = Supervisor(
        [ServiceSpec("flaky", varying)], min_backoff=0.02, max_backoff=0.05, log=lambda line: None
    )
    with running(supervisor, poll_interval=0.01):
        assert wait_for(lambda: supervisor.status["flaky"].starts >= 4)
    assert supervisor.status["flaky"].gave_up is None


def test_a_slow_start_that_fails_twice_the_same_way_is_given_up_however_long_it_took():
    # A controller that cannot bind its port on a loaded PC: its imports alone take longer
    # than any fixed start-up window would allow (here 1.5 s, with the window of old at 0).
    slow_failure = (
        sys.executable,
        "-c",
        "import sys, time\ntime.sleep(1.5)\n"
        "print('zenoh.ZError: Can not create a new TCP listener bound to tcp/127.0.0.1:7451',"
        " file=sys.stderr)\nraise SystemExit(1)",
    )
    lines = []
    supervisor = Supervisor(
        [ServiceSpec("controller", slow_failure)], min_backoff=0.05, log=lines.append
    )
    with running(supervisor, poll_interval=0.02):
        assert wait_for(lambda: supervisor.status["controller"].gave_up is not None, timeout=30)
    assert supervisor.status["controller"].starts == 2
    assert "TCP listener bound to tcp/127.0.0.1:7451" in supervisor.status["controller"].gave_up
    assert not any(line.endswith("controller: ready") for line in lines)


def test_ready_is_reported_and_later_exits_are_restarted():
    supervisor = Supervisor(
        [ServiceSpec("node", UP_SLEEPER)], min_backoff=0.05, log=lambda line: None
    )
    with running(supervisor, poll_interval=0.02):
        assert wait_for(lambda: supervisor.status["node"].ready, timeout=30)
        for restarts in (1, 2):  # the same exit twice, after it was up: restarted each time
            os.kill(supervisor.status["node"].pid, signal.SIGKILL)
            assert wait_for(lambda r=restarts: supervisor.status["node"].starts == r + 1)
            assert wait_for(lambda: supervisor.status["node"].ready, timeout=30)
        assert supervisor.status["node"].gave_up is None
        assert supervisor.snapshot()["services"]["node"]["ready"] is True
    kinds = [event["event"] for event in supervisor.events]
    assert kinds[:4] == ["started", "ready", "exited", "restarted"]


def test_each_service_runs_at_its_niceness_with_all_its_threads():
    threads = (
        sys.executable,
        "-c",
        "from controller.health import tell_supervisor_ready\ntell_supervisor_ready()\n"
        "import threading, time\n"
        "threading.Thread(target=time.sleep, args=(60,), daemon=True).start()\n"
        "while True: time.sleep(0.05)",
    )
    supervisor = Supervisor(
        [
            ServiceSpec("rig", threads),
            ServiceSpec("background", threads, nice=7),
            ServiceSpec("apart", threads, nice=6, own_session=True),
        ],
        log=lambda line: None,
    )
    own = os.getpriority(os.PRIO_PROCESS, 0)
    with running(supervisor, poll_interval=0.02):
        assert wait_for(lambda: all(s.ready for s in supervisor.status.values()), timeout=90)
        rig, background, apart = (
            supervisor.status[name].pid for name in ("rig", "background", "apart")
        )
        assert len(list(Path(f"/proc/{background}/task").iterdir())) >= 2
        assert thread_niceness(rig) == {own}
        assert thread_niceness(background) == {min(own + 7, 19)}
        assert thread_niceness(apart) == {min(own + 6, 19)}
        # the pid is the service's own (`nice` and backend.background_session exec it):
        # signals reach it
        for pid in (background, apart):
            assert "time.sleep" in Path(f"/proc/{pid}/cmdline").read_text()
        # the rig and `nice` stay in the supervisor's session; `own_session` has its own,
        # whose autogroup (what the scheduler weighs first) is at the service's niceness
        assert os.getsid(rig) == os.getsid(background) == os.getsid(0)
        assert os.getsid(apart) == apart
        if Path("/proc/self/autogroup").exists():
            assert Path(f"/proc/{apart}/autogroup").read_text().split()[-1] == "6"
            assert (
                Path(f"/proc/{rig}/autogroup").read_text()
                == Path("/proc/self/autogroup").read_text()
            )
    with pytest.raises(ValueError, match=r"nice must be in 0\.\.19"):
        ServiceSpec("x", SLEEPER, nice=20)


def test_a_service_in_its_own_session_ends_with_its_supervisor():
    """A session of its own gets neither the terminal's Ctrl-C nor a kill of the
    supervisor's process group: it is sent SIGTERM when the supervisor dies (kill -9)."""
    script = (
        "import sys\n"
        "from backend.supervisor import ServiceSpec, Supervisor\n"
        f"spec = ServiceSpec('apart', {UP_SLEEPER!r}, nice=3, own_session=True)\n"
        "def tell(snapshot):\n"
        "    print(snapshot['services']['apart']['pid'], flush=True)\n"
        "supervisor = Supervisor([spec], log=lambda line: None, on_change=tell)\n"
        "supervisor.run(poll_interval=0.02)\n"
    )
    import subprocess

    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        child = int(parent.stdout.readline())
        assert wait_for(lambda: os.getsid(child) == child, timeout=30)
    finally:
        parent.kill()
        parent.wait()
    assert wait_for(lambda: not Path(f"/proc/{child}").exists() or _zombie(child), timeout=30)


def _zombie(pid: int) -> bool:
    with contextlib.suppress(FileNotFoundError):
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    return True
