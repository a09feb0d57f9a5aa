"""Helpers of the server tests: free ports, polling, real rig and server processes, an HTTP
client.

Not a conftest (so it cannot change other packages' tests); test modules import it.
"""

from __future__ import annotations

import os
import random
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx

PASSWORD = "correct-horse-battery"

_NODE_RUNNER = (
    "import argparse, importlib, sys\n"
    "from backend.cli import COMMANDS\n"
    "name = sys.argv[1]\n"
    "module = importlib.import_module(COMMANDS[name][1] if name in COMMANDS "
    "else f'backend.commands.{name}')\n"
    "parser = argparse.ArgumentParser(prog=f'steerlab {name}')\n"
    "module.add_arguments(parser)\n"
    "sys.exit(module.run(parser.parse_args(sys.argv[2:])))\n"
)
"""`steerlab NAME ARGS` (through the command module even before it is registered)."""


def thread_niceness(pid: int) -> set[int]:
    """The niceness of every thread of process `pid` (Linux /proc, field 19 of stat)."""
    values = set()
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            values.add(int((task / "stat").read_text().rsplit(")", 1)[1].split()[16]))
        except FileNotFoundError:  # a thread that just ended
            continue
    return values


def wait_for(predicate, timeout: float = 10.0, what: str = "the condition", period: float = 0.05):
    """Poll ``predicate`` until it returns something truthy and return that (a functional
    timeout: past ``timeout`` seconds it raises AssertionError naming ``what``)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(period)
    raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")


PORTS_FROM = 20000
"""The lowest port `free_port` hands out."""

_handed_out: set[int] = set()
_choose = random.SystemRandom()  # not `random`'s seeded generator: workers must differ


def _ephemeral_low() -> int:
    """The lowest port of the kernel's ephemeral range (outgoing connections' own ports)."""
    try:
        return int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return 32768


def free_port() -> int:
    """A loopback TCP port that is free now, below the kernel's ephemeral range.

    A port from `bind(("127.0.0.1", 0))` comes from the ephemeral range, the range every
    outgoing connection takes its own local port from: between this call and the server's
    bind, any process's `connect` may take it (seen in the suite as zenoh's "Address
    already in use"). A port below that range is only taken by an explicit bind, so only
    another caller picking the same one at random can clash; this process never hands
    one out twice.
    """
    low = _ephemeral_low()
    for _ in range(500) if low - PORTS_FROM >= 1000 else ():
        port = _choose.randrange(PORTS_FROM, low)
        if port in _handed_out:
            continue
        with socket.socket() as sock:
            try:
                sock.bind(("127.0.0.1", port))
            except OSError:
                continue
        _handed_out.add(port)
        return port
    with socket.socket() as sock:  # no room below the range: the kernel's choice
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def start_process(
    argv: list[str], *, env: dict | None = None, log: Path | None = None, cwd: Path | None = None
) -> subprocess.Popen:
    """Start ``argv`` as a process of its own: in a session of its own (a signal to the
    test's process group does not reach it; :func:`stop` ends it), with ``env`` on top of
    this process's environment and its output appended to the file ``log`` (discarded
    without one)."""
    out = open(log, "ab") if log else subprocess.DEVNULL  # noqa: SIM115 (closed below)
    try:
        return subprocess.Popen(
            argv,
            cwd=cwd,
            env={**os.environ, **(env or {})},
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
    finally:
        if log:
            out.close()  # the process has its own copy


def steerlab(
    name: str, *args: str, env: dict | None = None, log: Path | None = None
) -> subprocess.Popen:
    """Start ``steerlab NAME ARGS`` as a process of its own (:func:`start_process`)."""
    return start_process([sys.executable, "-c", _NODE_RUNNER, name, *args], env=env, log=log)


def stop(process: subprocess.Popen, sig: int = signal.SIGTERM, timeout: float = 10.0) -> None:
    if process.poll() is None:
        process.send_signal(sig)
        try:
            process.wait(timeout)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(5)


def wait_healthy(process: subprocess.Popen, url: str, log: Path, timeout: float = 60.0) -> None:
    """Wait until the server at ``url`` answers ``/api/health`` with 200; raise RuntimeError
    (with the tail of its ``log``) if ``process`` exits first or ``timeout`` [s] passes."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise RuntimeError(f"the server exited:\n{log.read_text()[-3000:]}")
        try:
            if httpx.get(f"{url}/api/health", timeout=1.0).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    stop(process)
    raise RuntimeError(f"the server did not answer /api/health within {timeout:g} s")


class Rig:
    """`steerlab sim` and `steerlab controller` on private loopback ports."""

    def __init__(self, log_dir: Path) -> None:
        self.sim_endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.controller_endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.sim = steerlab(
            "sim",
            "--listen",
            self.sim_endpoint,
            "--connect",
            self.controller_endpoint,
            "--log-level",
            "WARNING",
            log=log_dir / "sim.log",
        )
        self.controller = steerlab(
            "controller",
            "--listen",
            self.controller_endpoint,
            "--connect",
            self.sim_endpoint,
            "--log-level",
            "WARNING",
            log=log_dir / "controller.log",
        )

    @property
    def connect_args(self) -> list[str]:
        return [
            "--connect",
            self.sim_endpoint,
            "--connect",
            self.controller_endpoint,
            "--listen",
            "tcp/127.0.0.1:0",
        ]

    def close(self) -> None:
        stop(self.sim)
        stop(self.controller)


class Server:
    """`steerlab serve` on a free port, talking HTTP like a browser would."""

    def __init__(self, data_dir: Path, zenoh_args: list[str], env: dict | None = None) -> None:
        self.data_dir = data_dir
        self.zenoh_args = zenoh_args
        self.env = {"STEERLAB_ADMIN_PASSWORD": PASSWORD, **(env or {})}
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.process: subprocess.Popen | None = None

    @classmethod
    def for_rig(cls, rig, folder: Path, env: dict | None = None) -> Server:
        """A server linked to ``rig`` (``Rig`` or the system tests' ``KillableRig``), its data
        in ``folder/data``, a drive's end awaited 0.3 s (``STEERLAB_SERVER__TRIAL_GRACE``)."""
        data_dir = folder / "data"
        data_dir.mkdir(parents=True, exist_ok=True)
        grace = {"STEERLAB_SERVER__TRIAL_GRACE": "0.3"}
        return cls(data_dir, rig.connect_args, env={**grace, **(env or {})})

    def start(self, timeout: float = 60.0) -> None:
        """Start the server; if another process took its free port in the meantime (the
        rig's zenoh listeners pick ephemeral ports too), again on a new one (``url``
        follows), at most three times."""
        for attempt in range(3):
            self.process = steerlab(
                "serve",
                "--port",
                str(self.port),
                "--data-dir",
                str(self.data_dir),
                *self.zenoh_args,
                env=self.env,
                log=self.data_dir / "server.log",
            )
            try:
                wait_healthy(self.process, self.url, self.data_dir / "server.log", timeout)
                return
            except RuntimeError as error:
                if "address already in use" not in str(error) or attempt == 2:
                    raise
            self.port = free_port()
            self.url = f"http://127.0.0.1:{self.port}"

    def kill(self) -> None:
        """Crash the server (SIGKILL: no clean shutdown at all)."""
        stop(self.process, signal.SIGKILL)

    def close(self) -> None:
        if self.process is not None:
            stop(self.process)


class Api:
    """An experimenter's browser: session cookie plus the CSRF header on writes."""

    def __init__(self, url: str, username: str = "admin", password: str = PASSWORD) -> None:
        self.client = httpx.Client(base_url=url, timeout=30.0)
        response = self.client.post(
            "/api/auth/login", json={"username": username, "password": password}
        )
        response.raise_for_status()
        self.csrf = response.json()["csrf_token"]

    def get(self, path: str, **kwargs) -> httpx.Response:
        return self.client.get(path, **kwargs)

    def post(self, path: str, json: dict | None = None, **kwargs) -> httpx.Response:
        return self.client.post(path, json=json, headers={"X-CSRF-Token": self.csrf}, **kwargs)

    def ok(self, method: str, path: str, json: dict | None = None) -> dict:
        response = self.get(path) if method == "GET" else self.post(path, json)
        if response.status_code >= 400:
            raise AssertionError(f"{method} {path} -> {response.status_code}: {response.text}")
        return response.json()

    def admit(self, session_id: int, demographics: dict | None = None) -> dict:
        """Record a participant's consent and demographics (default: 25 years, 5 years'
        licence, gender not said), the steps before the first drive."""
        self.ok("POST", f"/api/sessions/{session_id}/consent")
        return self.ok(
            "POST",
            f"/api/sessions/{session_id}/demographics",
            demographics or {"age": 25, "gender": "prefer_not_to_say", "licence_years": 5},
        )
