"""The server on PostgreSQL (`STEERLAB_DATABASE_URL`): the migrations build the schema and a
study runs its first steps, against a throwaway PostgreSQL server this test starts itself
(Debian's postgresql package; skipped where it is not installed)."""

from __future__ import annotations

import glob
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from server_harness import free_port

from backend.core.config import ServerSettings, Settings
from backend.main import create_app

PASSWORD = "postgres-test-password"


def _server_binaries() -> Path | None:
    initdb = shutil.which("initdb") or next(
        iter(sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"), reverse=True)), None
    )
    return Path(initdb).resolve().parent if initdb else None


@pytest.fixture
def postgres_url():
    binaries = _server_binaries()
    if binaries is None:
        pytest.skip("PostgreSQL server binaries (Debian's postgresql) are not installed")
    # Not under tmp_path: pytest's folders are private to root, the server runs as postgres.
    folder = Path(tempfile.mkdtemp(prefix="steerlab-pg-"))
    as_user: list[str] = []
    if os.geteuid() == 0:  # initdb refuses to run as root: use the postgres account
        if shutil.which("runuser") is None:
            pytest.skip("running as root without runuser to drop to the postgres account")
        shutil.chown(folder, "postgres")
        as_user = ["runuser", "-u", "postgres", "--"]
    data = folder / "data"
    port = free_port()
    run = {"check": True, "capture_output": True, "text": True}
    subprocess.run([*as_user, str(binaries / "initdb"), "-D", str(data), "-A", "trust"], **run)
    options = f"-p {port} -k {folder} -c listen_addresses=127.0.0.1 -c fsync=off"
    pg_ctl = [*as_user, str(binaries / "pg_ctl"), "-D", str(data), "-w"]
    subprocess.run([*pg_ctl, "-o", options, "-l", str(folder / "log"), "start"], **run)
    try:
        subprocess.run(
            [*as_user, str(binaries / "createdb"), "-h", "127.0.0.1", "-p", str(port), "steerlab"],
            **run,
        )
        yield f"postgresql+psycopg://postgres@127.0.0.1:{port}/steerlab"
    finally:
        subprocess.run([*pg_ctl, "-m", "immediate", "stop"], capture_output=True, check=False)
        shutil.rmtree(folder, ignore_errors=True)


def test_study_on_postgresql(postgres_url, tmp_path):
    settings = Settings(
        data_dir=tmp_path / "data",
        database_url=postgres_url,
        admin_password=PASSWORD,
        server=ServerSettings(rig_link=False),
    )
    for restart in range(2):  # the second start finds the schema migrated already
        with TestClient(create_app(settings)) as client:
            login = client.post("/api/auth/login", json={"username": "admin", "password": PASSWORD})
            assert login.status_code == 200, login.text
            csrf = {"X-CSRF-Token": login.json()["csrf_token"]}
            if restart == 0:
                study = client.post("/api/studies", json={"name": "pg study"}, headers=csrf)
                assert study.status_code == 201, study.text
                for k in range(13):
                    added = client.post(
                        "/api/studies/1/participants", json={"code": f"P{k + 1:02d}"}, headers=csrf
                    )
                    assert added.status_code == 201, added.text
            participants = client.get("/api/studies/1/participants").json()
            assert [p["sequence_index"] for p in participants] == [*range(12), 0]
            session_id = participants[0]["session_id"]
            if restart == 0:
                assert client.post(f"/api/sessions/{session_id}/consent", headers=csrf).is_success
                demographics = {"age": 24, "gender": "female", "licence_years": 5}
                answer = client.post(
                    f"/api/sessions/{session_id}/demographics", json=demographics, headers=csrf
                )
                assert answer.is_success, answer.text
            view = client.get(f"/api/sessions/{session_id}").json()
            assert view["current_step"]["kind"] == "trial"
            assert view["demographics"]["age"] == 24
