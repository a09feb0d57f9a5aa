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
