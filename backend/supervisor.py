"""Keep the lab's processes running: start each service, restart it when it dies, stop all.

`steerlab run` builds one `ServiceSpec` per process (backend, sim node, controller node)
and hands them to `Supervisor`. A service that exits is restarted after a back-off that
doubles up to `max_backoff` and resets once the service has stayed up for a while.

Every service is started with a pipe whose write end it finds in `$STEERLAB_READY_FD`
(`controller.health.tell_supervisor_ready`): it writes to it once it is up (its ports
bound, its zenoh session open). A service that exits before that has failed at start-up;
failing at start-up twice in a row the same way (the same exit code and the same last
line on its stderr, e.g. a bad setting's error, a port in use) it is not restarted again:
the supervisor gives up on it and says why. However long a loaded PC takes to import a
node, that is still its start-up; once it has said it is up, any exit is a crash and is
restarted. A service may run at a lower CPU priority than the supervisor, in a session of
its own (`ServiceSpec.nice`, `ServiceSpec.own_session`: `steerlab run` lowers everything
that is not the rig).

Every start, ready, exit and restart is printed and kept in `Supervisor.events`; the optional
`on_change` callback lets the caller publish them (steerlab publishes them on zenoh as
`health/supervisor`, so the console shows a restarted node). Ctrl-C or SIGTERM stops the
services in reverse order: SIGINT first (the nodes zero their torque on it), SIGKILL
after `stop_timeout`.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

from backend.background_session import check_nice
from controller.health import READY_FD_VARIABLE


@dataclass(frozen=True)
class ServiceSpec:
    """One supervised process."""

    name: str
    """Short name shown in logs and health messages, e.g. "backend"."""
    argv: tuple[str, ...]
    """The command line."""
    env: dict[str, str] = field(default_factory=dict)
    """Extra environment variables on top of the supervisor's own."""
    nice: int = 0
    """CPU niceness added to the supervisor's own for this process and all its threads
    (`nice -n`, Linux; 0..19, 0 = the supervisor's priority)."""
    own_session: bool = False
    """Start it in a session of its own at autogroup niceness `nice`
    (`backend.background_session`: with autogroup on, the niceness of a thread only
    counts against the threads of its own session)."""

    def __post_init__(self) -> None:
        try:
            check_nice(self.nice)
        except ValueError as error:
            raise ValueError(f"{self.name}: {error}") from None


@dataclass
class ServiceStatus:
    """What the supervisor knows about one service right now."""

    name: str
    pid: int | None = None
    running: bool = False
    starts: int = 0
    """How often it was started (restarts = starts − 1)."""
    last_exit_code: int | None = None
    started_at: float | None = None
    """time.time() of the latest start."""
    ready: bool = False
    """Whether the latest start has said it is up (`tell_supervisor_ready`)."""
    gave_up: str | None = None
    """Why the supervisor stopped restarting it (None while it does)."""
    startup_failure: tuple[int | None, str] | None = None
    """(exit code, last stderr line) of the latest exit, if it came before the service
    said it was up."""


class Supervisor:
    """Run services, restart the ones that die, stop them all on request."""

    def __init__(
        self,
        services: list[ServiceSpec],
        *,
        min_backoff: float = 0.5,
        max_backoff: float = 10.0,
        stable_after: float = 30.0,
        stop_timeout: float = 8.0,
        on_change: Callable[[dict], None] | None = None,
        log: Callable[[str], None] | None = None,
    ) -> None:
        if not services:
            raise ValueError("the supervisor needs at least one service")
        names = [service.name for service in services]
        if len(set(names)) != len(names):
            raise ValueError(f"service names must be unique, got {names}")
        self.services = services
        self.min_backoff = min_backoff
        self.max_backoff = max_backoff
        self.stable_after = stable_after
        self.stop_timeout = stop_timeout
        self.on_change = on_change
        self.log = log or (lambda line: print(line, flush=True))
        self.status = {service.name: ServiceStatus(service.name) for service in services}
        self.events: list[dict] = []
        self._processes: dict[str, subprocess.Popen] = {}
        self._stderr: dict[str, deque[str]] = {}
        self._readers: dict[str, threading.Thread] = {}
        self._ready: dict[str, tuple[threading.Event, threading.Thread]] = {}
        self._backoff = {service.name: min_backoff for service in services}
        self._next_start = dict.fromkeys(names, 0.0)
        self._stopping = threading.Event()

    def snapshot(self) -> dict:
        """The status of every service as plain data (for health messages)."""
        return {
            "services": {
                name: {
                    "pid": status.pid,
                    "running": status.running,
                    "restarts": max(status.starts - 1, 0),
                    "last_exit_code": status.last_exit_code,
                    "started_at": status.started_at,
                    "ready": status.ready,
                    "gave_up": status.gave_up,
                }
                for name, status in self.status.items()
            },
            "events": self.events[-20:],
        }

    def _event(self, name: str, kind: str, **details) -> None:
        event = {"t": time.time(), "service": name, "event": kind, **details}
        self.events.append(event)
        extra = " ".join(
            str(value) if key == "reason" else f"{key}={value}" for key, value in details.items()
        )
        self.log(f"[supervisor] {name}: {kind} {extra}".rstrip())
        if self.on_change is not None:
            self.on_change(self.snapshot())

    def _start(self, service: ServiceSpec) -> None:
        ready_read, ready_write = os.pipe()
        env = {**os.environ, **service.env, READY_FD_VARIABLE: str(ready_write)}
        argv = service.argv
        if service.own_session:
            argv = (sys.executable, "-m", "backend.background_session", str(service.nice), *argv)
        elif service.nice:
            argv = (shutil.which("nice") or "nice", "-n", str(service.nice), *argv)
        # stdout goes to our terminal; stderr too, through a thread that keeps its last lines
        try:
            process = subprocess.Popen(
                argv, env=env, stderr=subprocess.PIPE, pass_fds=(ready_write,)
            )
        except BaseException:
            os.close(ready_read)
            raise
        finally:
            os.close(ready_write)  # the child's copy is the only one: EOF when it exits
        self._processes[service.name] = process
        ready = threading.Event()
        waiter = threading.Thread(
            target=_wait_ready,
            args=(ready_read, ready),
            name=f"{service.name}-ready",
            daemon=True,
        )
        waiter.start()
        self._ready[service.name] = (ready, waiter)
        lines: deque[str] = deque(maxlen=20)
        self._stderr[service.name] = lines
        reader = threading.Thread(
            target=_forward,
            args=(process.stderr, lines),
            name=f"{service.name}-stderr",
            daemon=True,
        )
        reader.start()
        self._readers[service.name] = reader
        status = self.status[service.name]
        status.pid = process.pid
        status.running = True
        status.starts += 1
        status.started_at = time.time()
        status.ready = False
        kind = "started" if status.starts == 1 else "restarted"
        self._event(service.name, kind, pid=process.pid)

    def poll(self) -> None:
        """Restart services that have exited (once their back-off has passed)."""
        now = time.monotonic()
        for service in self.services:
            process = self._processes.get(service.name)
            status = self.status[service.name]
            if process is not None and process.poll() is None:
                if not status.ready and self._ready[service.name][0].is_set():
                    status.ready = True
                    self._event(service.name, "ready")
                if status.started_at and time.time() - status.started_at > self.stable_after:
                    self._backoff[service.name] = self.min_backoff
                continue
            if status.gave_up is not None:
                continue
            if process is not None:
                status.running = False
                status.last_exit_code = process.returncode
                del self._processes[service.name]
                if self._gives_up(service.name, process.returncode):
                    continue
                delay = self._backoff[service.name]
                self._next_start[service.name] = now + delay
                self._backoff[service.name] = min(delay * 2, self.max_backoff)
                self._event(service.name, "exited", code=process.returncode, restart_in=delay)
            if not self._stopping.is_set() and now >= self._next_start[service.name]:
                self._start(service)

    def _gives_up(self, name: str, code: int | None) -> bool:
        """Note an exit; True (and said why) when it repeats a start-up failure."""
        status = self.status[name]
        reader = self._readers.pop(name, None)
        if reader is not None:
            reader.join(2.0)  # the last lines of a dead process are all there
        ready, waiter = self._ready.pop(name)
        waiter.join(2.0)  # a "ready" written just before the exit is read by now
        lines = self._stderr.get(name) or ()
        last = next((line for line in reversed(lines) if line.strip()), "").strip()
        failure = None if ready.is_set() else (code, last)
        repeated = failure is not None and failure == status.startup_failure
        status.startup_failure = failure
        if not repeated:
            return False
        why = last or "no error output"
        status.gave_up = (
            f"failed at start-up twice the same way (exit code {code}): {why}; "
            "fix it and start the lab again"
        )
        self._event(name, "gave up:", reason=status.gave_up)
        return True

    def run(self, poll_interval: float = 0.2) -> None:
        """Supervise until `stop()` is called or SIGINT/SIGTERM arrives."""
        self._install_signal_handlers()
        try:
            while not self._stopping.is_set():
                self.poll()
                self._stopping.wait(poll_interval)
        finally:
            self.stop_all()

    def stop(self) -> None:
        self._stopping.set()

    def stop_all(self) -> None:
        """Stop every service: SIGINT, then SIGKILL after ``stop_timeout``."""
        self._stopping.set()
        for service in reversed(self.services):
            process = self._processes.pop(service.name, None)
            if process is None:
                continue
            if process.poll() is None:  # Ctrl-C in a terminal may have reached it already
                process.send_signal(signal.SIGINT)
                try:
                    process.wait(self.stop_timeout)
                except subprocess.TimeoutExpired:
                    process.kill()
                    process.wait()
            status = self.status[service.name]
            status.running = False
            status.last_exit_code = process.returncode
            self._event(service.name, "stopped", code=process.returncode)

    def _install_signal_handlers(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, lambda *_: self.stop())


def _forward(stream, lines: deque[str]) -> None:
    """Copy a child's stderr to ours line by line, keeping the last ones."""
    with stream:
        for raw in iter(stream.readline, b""):
            sys.stderr.buffer.write(raw)
            sys.stderr.flush()
            lines.append(raw.decode("utf-8", "replace").rstrip("\n"))


def _wait_ready(descriptor: int, ready: threading.Event) -> None:
    """Set `ready` when the child writes to its ready pipe; return at its EOF (it exited)."""
    try:
        if os.read(descriptor, 1):
            ready.set()
    finally:
        os.close(descriptor)


def steerlab_command(*args: str) -> tuple[str, ...]:
    """The argv that runs a steerlab subcommand with this interpreter."""
    return (sys.executable, "-m", "backend.cli", *args)
