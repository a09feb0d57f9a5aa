"""Fixtures of the browser tests: a real lab (uvicorn, SQLite file, the two rig nodes over
zenoh); the session's headless Chromium is ``tests/conftest.py``'s ``browser``.

Everything listens on free loopback ports under a rig name of its own, so these tests never
meet another test's (or a running lab's) processes. Screenshots go to
``artifacts/screenshots/`` (git-ignored).
"""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest
from server_harness import free_port

ROOT = Path(__file__).resolve().parents[2]
SCREENSHOTS = ROOT / "artifacts" / "screenshots"
ADMIN_PASSWORD = "browser-test-password"
TRIAL_DURATION = 4.0
"""Simulated length of every drive in these tests [s]."""


@dataclass
class Lab:
    """A running lab: the server's URL and what it was started with."""

    url: str
    viewer_url: str
    """The 3D view's address with its token (as the console's session page links it)."""
    viewer_origin: str
    """The 3D view's origin, e.g. to route its requests away in a test."""
    data_dir: Path
    rig: str
    settings: object
    nodes: dict[str, subprocess.Popen]
    """The rig's node processes by name ("sim", "controller")."""
    node_commands: dict[str, tuple[list[str], Path]]
    """How each node was started (arguments, log), for :meth:`restart`."""
    admin_password: str = ADMIN_PASSWORD

    def restart(self, name: str) -> None:
        """Start rig node ``name`` again (a test that stopped it leaves the shared lab
        whole for the tests after it)."""
        if self.nodes[name].poll() is None:
            return
        args, log = self.node_commands[name]
        self.nodes[name] = _rig_node(args, log)


def _wait_http(url: str, timeout: float, thread: threading.Thread) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if not thread.is_alive():
            raise RuntimeError("the server stopped while starting (see the log above)")
        with contextlib.suppress(httpx.HTTPError):
            if httpx.get(url, timeout=1.0).status_code == 200:
                return
        time.sleep(0.1)
    raise RuntimeError(f"{url} did not answer within {timeout} s")


def _rig_node(args: list[str], log: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    handle = log.open("wb")
    return subprocess.Popen(
        [sys.executable, "-m", "backend.cli", *args],
        cwd=ROOT,
        env=env,
        stdout=handle,
        stderr=subprocess.STDOUT,
    )


@pytest.fixture(scope="session")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Lab]:
    """The server (uvicorn thread, real SQLite file), the 3D view, and the sim + controller
    processes."""
    import uvicorn

    from backend.core.config import ServerSettings, Settings, ViewerSettings, ZenohSettings
    from backend.main import create_app

    data_dir = tmp_path_factory.mktemp("lab")
    rig = f"web{uuid.uuid4().hex[:8]}"
    sim_port, controller_port = free_port(), free_port()
    # the server's socket is bound here and handed to uvicorn: no race for its port
    listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    # accepted connections inherit it; without it every keep-alive answer waits ~40 ms for
    # a delayed ACK (uvicorn sets no-delay only on sockets it binds itself)
    listener.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    listener.bind(("127.0.0.1", 0))
    server_port = listener.getsockname()[1]
    sim_endpoint = f"tcp/127.0.0.1:{sim_port}"
    controller_endpoint = f"tcp/127.0.0.1:{controller_port}"
    rig_args = ["--rig", rig, "--log-level", "WARNING"]
    node_commands = {
        "sim": (
            [
                "sim",
                *rig_args,
                "--listen",
                sim_endpoint,
                "--connect",
                controller_endpoint,
                "--rate",
                "200",
            ],
            data_dir / "sim.log",
        ),
        "controller": (
            [
                "controller",
                *rig_args,
                "--listen",
                controller_endpoint,
                "--connect",
                sim_endpoint,
                "--tick-period",
                "0.005",
                "--watchdog-timeout",
                "0.05",
            ],
            data_dir / "controller.log",
        ),
    }
    nodes = {name: _rig_node(args, log) for name, (args, log) in node_commands.items()}
    settings = Settings(
        data_dir=data_dir,
        admin_password=ADMIN_PASSWORD,
        rig=rig,
        zenoh=ZenohSettings(
            listen=["tcp/127.0.0.1:0"], connect=[sim_endpoint, controller_endpoint]
        ),
        server=ServerSettings(trial_duration=TRIAL_DURATION, trial_grace=0.3),
        viewer=ViewerSettings(enabled=True, port=free_port(), display_port=free_port()),
    )
    from backend.viewer.server import start_viewer

    viewer = start_viewer(settings)
    app = create_app(settings)
    server = uvicorn.Server(
        uvicorn.Config(app, host="127.0.0.1", port=server_port, log_level="warning", lifespan="on")
    )
    thread = threading.Thread(
        target=server.run, kwargs={"sockets": [listener]}, name="uvicorn", daemon=True
    )
    thread.start()
    url = f"http://127.0.0.1:{server_port}"
    try:
        _wait_http(f"{url}/api/health", 60.0, thread)
        yield Lab(
            url=url,
            viewer_url=viewer.url,
            viewer_origin=f"http://127.0.0.1:{settings.viewer.port}/",
            data_dir=data_dir,
            rig=rig,
            settings=settings,
            nodes=nodes,
            node_commands=node_commands,
        )
    finally:
        server.should_exit = True
        thread.join(timeout=15)
        listener.close()
        viewer.stop()
        for node in nodes.values():  # the lab's dict: restarted nodes included
            node.terminate()
        for node in nodes.values():
            try:
                node.wait(timeout=10)
            except subprocess.TimeoutExpired:
                node.kill()


@pytest.fixture(scope="session")
def screenshots() -> Path:
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    return SCREENSHOTS
