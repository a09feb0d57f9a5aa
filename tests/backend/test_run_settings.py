"""`steerlab run` with a bad setting: one line naming the setting and the rule, exit 2, and
no service started (before: the backend crash-looped with a traceback)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest


def steerlab_run(tmp_path: Path, **env: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "backend.cli", "run", "--no-demo"],
        env={**os.environ, "STEERLAB_DATA_DIR": str(tmp_path / "data"), **env},
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.mark.parametrize(
    ("env", "line"),
    [
        (
            {"STEERLAB_ADMIN_PASSWORD": "abc123"},
            "steerlab: bad setting STEERLAB_ADMIN_PASSWORD: the password needs at least 12 "
            "characters",
        ),
        (
            {"STEERLAB_SERVER__TRIAL_GRACE": "-1"},
            "steerlab: bad setting STEERLAB_SERVER__TRIAL_GRACE: Input should be greater than "
            "or equal to 0",
        ),
        (
            {"STEERLAB_PORT": "8123", "STEERLAB_VIEWER__PORT": "8123"},
            "steerlab: bad setting STEERLAB_VIEWER__PORT: must differ from the backend's port 8123",
        ),
        (
            {"STEERLAB_VIEWER__DISPLAY_PORT": "8080"},
            "steerlab: bad setting STEERLAB_VIEWER__DISPLAY_PORT: must differ from the "
            "backend's port 8000 and the 3D view's port 8080",
        ),
        (
            {"STEERLAB_LAB__BACKGROUND_NICE": "20"},
            "steerlab: bad setting STEERLAB_LAB__BACKGROUND_NICE: Input should be less than or "
            "equal to 19",
        ),
        (
            {"STEERLAB_ZENOH__CONNECT": '["192.168.1.10:7447"]'},
            "steerlab: bad setting STEERLAB_ZENOH__CONNECT: endpoint '192.168.1.10:7447' needs "
            "the form PROTOCOL/ADDRESS, e.g. tcp/127.0.0.1:7447",
        ),
    ],
)
def test_a_bad_setting_stops_run_before_any_service(tmp_path: Path, env, line) -> None:
    result = steerlab_run(tmp_path, **env)
    assert result.returncode == 2, result.stderr
    assert result.stderr.strip() == line
    assert "Traceback" not in result.stderr
    assert "[supervisor]" not in result.stdout  # nothing was started
    assert not (tmp_path / "data").exists()  # nor a first-login password written


def test_run_with_a_router_makes_every_service_its_authenticated_client(tmp_path: Path) -> None:
    """`steerlab run --router tls/0.0.0.0:7447`: the router listens on every interface, and
    the lab's own services reach it on loopback (a name its certificate has) as clients that
    log in; the router itself is started first, with the name the rig PC dials."""
    import argparse
    import json

    from backend.commands.run import add_arguments, build_services
    from backend.core.config import Settings

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    argv = ["--router", "tls/0.0.0.0:7447", "--router-name", "lab.example", "--no-demo"]
    args = parser.parse_args(argv)
    settings = Settings(data_dir=tmp_path, viewer={"enabled": True})
    specs = build_services(args, settings, "a-long-enough-password")
    assert [spec.name for spec in specs] == ["router", "backend", "viewer", "sim", "controller"]
    router, *clients = specs
    assert router.argv[-4:] == ("--listen", "tls/0.0.0.0:7447", "--tls-name", "lab.example")
    for spec in clients:
        assert spec.env["STEERLAB_ZENOH__MODE"] == "client"
        assert json.loads(spec.env["STEERLAB_ZENOH__CONNECT"]) == ["tls/127.0.0.1:7447"]
        assert spec.env["STEERLAB_ZENOH__AUTH"] == "true"


def test_run_gives_its_rig_nodes_a_realtime_priority_when_asked(tmp_path: Path) -> None:
    """`steerlab run --realtime-priority 10`: the sim and controller nodes get it, and
    nothing else (docs/rig.md, "What a lab PC should do")."""
    import argparse

    from backend.commands.run import add_arguments, build_services
    from backend.core.config import Settings

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    settings = Settings(data_dir=tmp_path, viewer={"enabled": True})
    args = parser.parse_args(["--realtime-priority", "10", "--no-demo"])
    specs = {spec.name: spec for spec in build_services(args, settings, "a-long-password")}
    for name, spec in specs.items():
        given = "--realtime-priority" in spec.argv
        assert given == (name in ("sim", "controller")), name
        if given:
            assert spec.argv[spec.argv.index("--realtime-priority") + 1] == "10"
    plain = parser.parse_args(["--no-demo"])
    specs = build_services(plain, settings, "a-long-password")
    assert not any("--realtime-priority" in spec.argv for spec in specs)


def test_run_lowers_the_priority_of_everything_but_the_rig(tmp_path: Path) -> None:
    """The server and the 3D view run `lab.background_nice` (10) nicer than the supervisor
    (with `lab.background_session` each in a session of its own, at that autogroup
    niceness); the rig (sim, controller, and the router that carries their messages) at its own
    priority. `--background-nice` overrides the setting. (The niceness of the running
    processes: `tests/system/test_faults.py`, `tests/backend/test_supervisor.py`.)"""
    import argparse

    from backend.commands.run import add_arguments, build_services
    from backend.core.config import Settings

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    settings = Settings(data_dir=tmp_path, viewer={"enabled": True})
    args = parser.parse_args(["--router", "tcp/127.0.0.1:7447", "--no-demo"])
    specs = build_services(args, settings, "a-long-password")
    nice = {spec.name: spec.nice for spec in specs}
    assert nice == {"router": 0, "backend": 10, "viewer": 10, "sim": 0, "controller": 0}
    assert not any(spec.own_session for spec in specs)  # all in the supervisor's session
    apart = Settings(data_dir=tmp_path, viewer={"enabled": True}, lab={"background_session": True})
    specs = build_services(args, apart, "a-long-password")
    assert {spec.name for spec in specs if spec.own_session} == {"backend", "viewer"}
    args = parser.parse_args(["--background-nice", "3", "--no-demo"])
    nice = {spec.name: spec.nice for spec in build_services(args, settings, "a-long-password")}
    assert nice == {"backend": 3, "viewer": 3, "sim": 0, "controller": 0}
    quiet = Settings(data_dir=tmp_path, lab={"background_nice": 0, "background_session": True})
    args = parser.parse_args(["--no-demo"])
    assert {spec.nice for spec in build_services(args, quiet, "a-long-password")} == {0}
    assert not any(spec.own_session for spec in build_services(args, quiet, "a-long-password"))
