"""The locked environment: the lock covers pyproject.toml, the suite runs on the locked set,
and every result records the environment it was made in."""

from __future__ import annotations

import re
import subprocess
import sys
import tomllib
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

from backend.core.environment import (
    RESULT_PACKAGES,
    environment,
    environment_differences,
)

ROOT = Path(__file__).resolve().parents[1]
LOCK = ROOT / "requirements.lock"
# The platform the lock is resolved for (Makefile's LOCK_TARGET).
LOCK_MARKERS = {
    "python_version": "3.11",
    "python_full_version": "3.11.0",
    "sys_platform": "linux",
    "platform_system": "Linux",
    "platform_machine": "x86_64",
    "os_name": "posix",
    "implementation_name": "cpython",
    "platform_python_implementation": "CPython",
    "extra": "",
}


def locked() -> dict[str, str]:
    pins = {}
    for line in LOCK.read_text(encoding="utf-8").splitlines():
        match = re.match(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s\\;]+)", line)
        if match:
            pins[canonicalize_name(match[1])] = match[2]
    return pins


def test_every_pin_has_a_hash() -> None:
    text = LOCK.read_text(encoding="utf-8")
    entries = re.split(r"\n(?=[A-Za-z0-9])", text.split("\n", 2)[2])
    for entry in entries:
        if "==" in entry.split("\n", 1)[0]:
            assert "--hash=sha256:" in entry, entry.split("\n", 1)[0]


def test_lock_covers_every_requirement_of_pyproject() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    requirements = [*project["dependencies"], *project["optional-dependencies"]["dev"]]
    pins = locked()
    stale = []
    for text in requirements:
        requirement = Requirement(text)
        if requirement.marker is not None and not requirement.marker.evaluate(LOCK_MARKERS):
            continue
        pinned = pins.get(canonicalize_name(requirement.name))
        if pinned is None or not requirement.specifier.contains(pinned, prereleases=True):
            stale.append(f"{text} (locked: {pinned})")
    assert not stale, f"requirements.lock is out of date, run `make lock`: {stale}"


def test_suite_runs_on_the_locked_versions() -> None:
    wrong = []
    for name, pinned in locked().items():
        try:
            installed = version(name)
        except PackageNotFoundError:
            installed = None
        if installed != pinned:
            wrong.append(f"{name} {installed} (locked {pinned})")
    assert not wrong, (
        f"this environment is not the locked set ({len(wrong)} differ: {wrong[:8]}); "
        "`make test` installs requirements.lock into .venv/"
    )


def test_environment_names_version_commit_and_numeric_stack() -> None:
    env = environment()
    assert env["steerlab"] == version("steerlab")
    assert set(env["packages"]) == set(RESULT_PACKAGES)
    assert env["packages"]["numpy"] == version("numpy")
    assert env["python"] == ".".join(map(str, sys.version_info[:3]))
    head = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True
    )
    if head.returncode == 0:
        assert env["git_commit"].removesuffix("-dirty") == head.stdout.strip()


def test_differences_are_worded_per_package() -> None:
    env = environment()
    assert environment_differences(env) == []
    older = {**env, "packages": {**env["packages"], "numpy": "1.26.4"}, "python": "3.10.1"}
    differences = environment_differences(older)
    assert any(line.startswith("numpy 1.26.4 (recorded)") for line in differences)
    assert any(line.startswith("Python 3.10.1 (recorded)") for line in differences)
