"""What the benchmarks that start steerlab processes share: this checkout's ``steerlab``
command, and the tests' recipes for a free loopback port and for starting and stopping a process
(``tests/backend/server_harness.py``)."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "tests" / "backend")]
from server_harness import free_port, start_process, stop  # noqa: E402 (the tests' recipes)

__all__ = ["ROOT", "free_port", "start_process", "steerlab", "stop"]


def steerlab() -> list[str]:
    """The ``steerlab`` command: this checkout's virtual environment's, else the one on PATH."""
    exe = ROOT / ".venv" / "bin" / "steerlab"
    return [str(exe)] if exe.exists() else [shutil.which("steerlab") or "steerlab"]
