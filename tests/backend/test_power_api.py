"""The power-analysis API over HTTP (real app, real SQLite file, real `steerlab power`
processes): settings validated, one job at a time, cancel, a server restart marks a lost
job failed, files only from a finished job."""

from __future__ import annotations

import time

import pytest
from fastapi.testclient import TestClient

PASSWORD = "power-api-test-password"
SMALL = {"participants": "6,12", "cohorts": 10, "per_sequence": 1, "window": [10, 20],
         "measures": ["median_tlc"], "methods": ["rm_anova"]}  # fmt: skip


@pytest.fixture()
def settings(tmp_path):
    from backend.core.config import ServerSettings, Settings

    return Settings(
        data_dir=tmp_path, admin_password=PASSWORD, server=ServerSettings(rig_link=False)
    )


def login(client) -> dict:
    r = client.post("/api/auth/login", json={"username": "admin", "password": PASSWORD})
    return {"X-CSRF-Token": r.json()["csrf_token"]}


def wait_state(client, job_id, states, timeout=240.0) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = client.get(f"/api/power/{job_id}").json()
        if job["state"] in states:
            return job
        time.sleep(0.25)
    raise AssertionError(f"power job {job_id} did not reach {states}")


def test_power_jobs_over_http(settings) -> None:
    from backend.main import create_app

    with TestClient(create_app(settings), base_url="http://127.0.0.1") as client:
        csrf = login(client)
        study = client.post("/api/studies", json={"name": "Power study"}, headers=csrf).json()
        url = f"/api/studies/{study['id']}/power"
        bad = client.post(url, json={**SMALL, "participants": "48:8"}, headers=csrf)
        assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == ["body", "participants"]
        bad = client.post(url, json={**SMALL, "window": [30, 10]}, headers=csrf)
        assert bad.status_code == 422
        assert client.post(url, json=SMALL).status_code == 403  # no CSRF token

        job = client.post(url, json=SMALL, headers=csrf)
        assert job.status_code == 202, job.text
        job_id = job.json()["id"]
        second = client.post(url, json=SMALL, headers=csrf)
        assert second.status_code == 409 and "already running" in second.text
        assert client.get(f"/api/power/{job_id}/files/power.csv").status_code == 404
        done = wait_state(client, job_id, {"done", "failed"})
        assert done["state"] == "done", done
        assert {row["comparison"] for row in done["sample_size"]} >= {"omnibus", "MAN–REF"}
        report = client.get(f"/api/power/{job_id}/files/power_report.md")
        assert report.status_code == 200 and "Clopper-Pearson" in report.text
        assert client.get(f"/api/power/{job_id}/files/../job.json").status_code == 404
        assert [j["id"] for j in client.get(url).json()] == [job_id]

        running = client.post(url, json={**SMALL, "cohorts": 2000, "per_sequence": 8,
                                         "window": [10, 150]}, headers=csrf).json()  # fmt: skip
        cancelled = client.delete(f"/api/power/{running['id']}", headers=csrf).json()
        assert cancelled["state"] == "cancelled"
        assert client.get(f"/api/power/{running['id']}").json()["state"] == "cancelled"
        lost = client.post(url, json={**SMALL, "cohorts": 2000, "per_sequence": 8,
                                      "window": [10, 150]}, headers=csrf).json()  # fmt: skip

    # The server stopped (and stopped its job); a new server reports it, never "running".
    with TestClient(create_app(settings), base_url="http://127.0.0.1") as client:
        login(client)
        job = client.get(f"/api/power/{lost['id']}").json()
        assert job["state"] in {"cancelled", "failed"}


def test_a_job_whose_server_died_is_marked_failed(tmp_path) -> None:
    """A job left "running" by a killed server (its process gone) is failed on the next start."""
    import json

    from backend.power_jobs import PowerJob, PowerJobs

    (tmp_path / "abcdef0123456789").mkdir()
    orphan = PowerJob(id="abcdef0123456789", study_id=1, settings={}, pid=2**22 + 12345)
    (tmp_path / orphan.id / "job.json").write_text(json.dumps(orphan.__dict__))
    job = PowerJobs(tmp_path).load(orphan.id)
    assert job.state == "failed" and "server stopped" in job.error


def test_a_poll_during_cancel_never_calls_the_job_failed(tmp_path) -> None:
    """The console polls while the experimenter cancels: the poll that finds the stopped
    process (before the cancel has saved its record) must wait for the cancel, not report
    the job "failed" (the page then stops polling on that state)."""
    import threading

    from backend.power_jobs import PowerJobs

    jobs = PowerJobs(tmp_path)
    settings = {"participants": "8:48:4", "cohorts": 2000, "alpha": 0.05, "effect_factor": 1.0,
                "seed": 2018, "per_sequence": 8, "window": [10.0, 150.0],
                "measures": ["median_tlc"], "methods": ["rm_anova"]}  # fmt: skip
    job = jobs.start(1, {"name": "race"}, settings, actor="test")
    seen: list[str] = []
    cancelling = threading.Event()

    def poll() -> None:
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline:
            state = jobs.refresh(job.id).state
            seen.append(state)
            if state != "running" and cancelling.is_set():
                return
            time.sleep(0.002)

    poller = threading.Thread(target=poll)
    poller.start()
    time.sleep(0.3)
    cancelling.set()
    assert jobs.cancel(job.id).state == "cancelled"
    poller.join(timeout=35.0)
    assert "failed" not in seen, seen[-5:]
    assert seen[-1] == "cancelled" and jobs.load(job.id).state == "cancelled"
