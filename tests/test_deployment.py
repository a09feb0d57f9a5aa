"""docker-compose.yml and the Dockerfile, checked as far as a machine without Docker can:
the file parses, names its services, ports and volumes, every command it runs is a valid
`steerlab` command line, and its environment is understood by the settings."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest
import yaml

from backend.cli import build_parser
from backend.core.config import Settings

ROOT = Path(__file__).resolve().parents[1]


def _substitute(text: str) -> str:
    """Compose's ${VAR:-default} / ${VAR:?message} with no VAR set."""
    text = re.sub(r"\$\{[A-Z_]+:-([^}]*)\}", r"\1", text)
    return re.sub(r"\$\{[A-Z_]+:\?[^}]*\}", "a-long-enough-secret", text)


@pytest.fixture(scope="module")
def compose():
    return yaml.safe_load(_substitute((ROOT / "docker-compose.yml").read_text()))


def test_services_ports_and_volumes(compose):
    services = compose["services"]
    assert set(services) == {"zenoh-router", "backend", "rig"}
    router = services["zenoh-router"]
    assert router["command"][:3] == ["router", "--listen", "tls/0.0.0.0:7447"]  # TLS + auth
    assert "7447:7447" in router["ports"]
    for name in ("zenoh-router", "backend", "rig"):  # one lab CA and password set
        assert any(v.startswith("zenoh-credentials:") for v in services[name]["volumes"])
    assert {"8000:8000", "8080:8080"} <= set(services["backend"]["ports"])
    assert any(v.endswith(":/data") for v in services["backend"]["volumes"])
    assert set(compose["volumes"]) >= {"steerlab-data"}
    for name in ("zenoh-router", "backend", "rig"):
        assert services[name]["build"] == "."
    for name in ("backend", "rig"):
        assert "healthcheck" in services[name]
        assert services[name]["depends_on"]["zenoh-router"]["condition"] == "service_healthy"
    assert "healthcheck" in router


def test_every_command_is_a_valid_steerlab_command_line(compose):
    parser = build_parser()
    commands = []
    for service in compose["services"].values():
        if "build" in service:
            commands.append(service["command"])
        test = service.get("healthcheck", {}).get("test", [])
        if test[:2] == ["CMD", "steerlab"]:
            commands.append(test[2:])
    assert len(commands) >= 3
    for argv in commands:
        parser.parse_args(argv)  # SystemExit on an unknown command or option


def test_environment_is_understood_by_the_settings(compose, monkeypatch):
    for name in ("backend", "rig"):
        environment = compose["services"][name]["environment"]
        for key, value in environment.items():
            monkeypatch.setenv(key, str(value))
        settings = Settings()
        assert settings.zenoh.mode == "client"
        assert settings.zenoh.connect == ["tls/zenoh-router:7447"]
        assert settings.zenoh.credentials_dir == Path("/credentials")
        assert settings.data_dir == Path("/data")


def test_dockerfile_copies_what_exists_and_runs_steerlab():
    dockerfile = (ROOT / "Dockerfile").read_text().splitlines()
    for line in dockerfile:
        if line.startswith("COPY "):
            for source in shlex.split(line)[1:-1]:
                assert (ROOT / source).exists(), source
    assert 'ENTRYPOINT ["steerlab"]' in dockerfile
