"""Power analyses as background jobs of the server (the console's Plan page).

A job is one `steerlab power` process, started with the study's protocol snapshot, that
writes its progress and report into ``<data_dir>/power/<job id>/``. The job's record
(``job.json``: study, settings, state, process id) lives beside the outputs, so a job
outlives the page that started it (a reload finds it again) and a server restart (a job
whose process is gone is then marked failed, never left "running"). Cancelling stops the
process group (SIGTERM, then SIGKILL).

States: ``running`` → ``done`` | ``failed`` | ``cancelled``.
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import signal
import subprocess
import sys
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import yaml

REPORT_FILES = {
    "power_report.md": "text/markdown; charset=utf-8",
    "power.csv": "text/csv; charset=utf-8",
    "sample_size.csv": "text/csv; charset=utf-8",
    "effect_sizes.csv": "text/csv; charset=utf-8",
    "pool_measures.csv": "text/csv; charset=utf-8",
    "pool_vs_paper.csv": "text/csv; charset=utf-8",
    "power_settings.json": "application/json",
    "figures/power_curves.svg": "image/svg+xml",
    "figures/power_curves.png": "image/png",
    "figures/power_curves.pdf": "application/pdf",
}
"""The files of a finished job that the console may download, with their media types."""
MAX_RUNNING = 1
"""Power jobs running at once (each uses up to two processes; the rig must keep its cores)."""


@dataclass
class PowerJob:
    """The record of one power analysis (``job.json``)."""

    id: str
    study_id: int
    settings: dict
    """participants (text), cohorts, measures, methods, alpha, effect_factor, seed."""
    state: str = "running"
    created: float = field(default_factory=time.time)
    finished: float | None = None
    pid: int | None = None
    error: str | None = None
    started_by: str = ""

    def public(self, folder: Path) -> dict:
        """The record with the progress of a running job and the files of a finished one."""
        progress = {"stage": self.state, "fraction": 1.0 if self.state == "done" else 0.0}
        path = folder / "progress.json"
        if path.is_file():
            with contextlib.suppress(OSError, ValueError):
                progress = json.loads(path.read_text(encoding="utf-8"))
        files = [name for name in REPORT_FILES if (folder / name).is_file()]
        done = self.state == "done"
        return {**asdict(self), "progress": progress, "files": files if done else []}


def command_line(job: PowerJob, folder: Path) -> list[str]:
    """The `steerlab power` command of a job (the protocol snapshot is in its folder)."""
    s = job.settings
    line = [
        sys.executable, "-m", "backend.cli", "power",
        "--protocol", str(folder / "protocol.yaml"),
        "--participants", str(s["participants"]),
        "--cohorts", str(int(s["cohorts"])),
        "--alpha", repr(float(s["alpha"])),
        "--effect-factor", repr(float(s["effect_factor"])),
        "--seed", str(int(s["seed"])),
        "--out", str(folder),
        "--no-progress",
        "--progress-file", str(folder / "progress.json"),
    ]  # fmt: skip
    if s.get("per_sequence"):
        line += ["--per-sequence", str(int(s["per_sequence"]))]
    if s.get("window"):
        line += ["--window", *(repr(float(v)) for v in s["window"])]
    for measure in s.get("measures") or []:
        line += ["--measure", measure]
    for method in s.get("methods") or []:
        line += ["--method", method]
    return line


class PowerJobs:
    """The server's power jobs, kept under ``root`` (``<data_dir>/power``)."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self._lock = threading.RLock()
        """Held while a job's record is read, changed and saved (start, refresh, cancel), so a
        poll that finds a job's process ended while it is being cancelled waits for the cancel
        instead of calling the job failed."""
        self._processes: dict[str, subprocess.Popen] = {}
        self._recover()

    def folder(self, job_id: str) -> Path:
        if not (job_id.isalnum() and len(job_id) <= 32):
            raise KeyError(job_id)
        return self.root / job_id

    def _save(self, job: PowerJob) -> None:
        path = self.folder(job.id) / "job.json"
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(asdict(job), indent=2), encoding="utf-8")
        os.replace(tmp, path)

    def load(self, job_id: str) -> PowerJob:
        path = self.folder(job_id) / "job.json"
        if not path.is_file():
            raise KeyError(job_id)
        return PowerJob(**json.loads(path.read_text(encoding="utf-8")))

    def _recover(self) -> None:
        """Jobs left running by an earlier server whose process is gone become failed."""
        for path in self.root.glob("*/job.json"):
            job = self.load(path.parent.name)
            if job.state == "running" and not _alive(job.pid):
                job.state, job.finished = "failed", time.time()
                job.error = "the server stopped while this analysis ran; start it again"
                self._save(job)

    def for_study(self, study_id: int) -> list[PowerJob]:
        """The study's jobs, newest first (their states refreshed)."""
        jobs = []
        for path in self.root.glob("*/job.json"):
            job = self.refresh(path.parent.name)
            if job.study_id == study_id:
                jobs.append(job)
        return sorted(jobs, key=lambda j: j.created, reverse=True)

    def start(self, study_id: int, protocol_snapshot: dict, settings: dict, actor: str) -> PowerJob:
        """Start a job; ValueError when one is already running (the rig needs its cores)."""
        with self._lock:
            running = [j for j in self._processes if self.refresh(j).state == "running"]
            if len(running) >= MAX_RUNNING:
                raise ValueError(
                    "a power analysis is already running; wait for it or cancel it first"
                )
            job = PowerJob(
                id=secrets.token_hex(8), study_id=study_id, settings=settings, started_by=actor
            )
            folder = self.folder(job.id)
            folder.mkdir(parents=True)
            (folder / "protocol.yaml").write_text(
                yaml.safe_dump(protocol_snapshot, sort_keys=False), encoding="utf-8"
            )
            log = open(folder / "power.log", "wb")  # noqa: SIM115 (the child keeps it)
            process = subprocess.Popen(
                command_line(job, folder),
                stdout=log,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                start_new_session=True,
                cwd=str(Path(__file__).resolve().parents[1]),
            )
            log.close()
            job.pid = process.pid
            self._processes[job.id] = process
            self._save(job)
            return job

    def refresh(self, job_id: str) -> PowerJob:
        """The job's record, updated when its process has ended."""
        with self._lock:
            job = self.load(job_id)
            if job.state != "running":
                return job
            process = self._processes.get(job_id)
            code = process.poll() if process is not None else (None if _alive(job.pid) else -1)
            if code is None:
                return job
            self._processes.pop(job_id, None)
            job.finished = time.time()
            if code == 0 and (self.folder(job_id) / "power_report.md").is_file():
                job.state = "done"
            else:
                job.state = "failed"
                job.error = _failure_reason(self.folder(job_id), code)
            self._save(job)
            return job

    def cancel(self, job_id: str) -> PowerJob:
        """Stop a running job (its process group); a finished job is left as it is."""
        with self._lock:
            job = self.refresh(job_id)
            if job.state != "running":
                return job
            _stop_group(job.pid, self._processes.pop(job_id, None))
            job.state, job.finished, job.error = "cancelled", time.time(), None
            self._save(job)
            return job

    def close(self) -> None:
        """Stop every running job (the server is shutting down)."""
        for job_id in list(self._processes):
            self.cancel(job_id)


def _alive(pid: int | None) -> bool:
    if not pid:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _stop_group(pid: int | None, process: subprocess.Popen | None = None) -> None:
    """SIGTERM the job's process group, SIGKILL it after 5 s. Our own child is reaped as it
    ends (a child that has ended but is not reaped still answers ``kill(pid, 0)``); a job of
    an earlier server is watched by its pid."""
    if not pid:
        return

    def ended() -> bool:
        return process.poll() is not None if process is not None else not _alive(pid)

    for sig, wait in ((signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
        try:
            os.killpg(pid, sig)
        except ProcessLookupError:
            return
        deadline = time.monotonic() + wait
        while time.monotonic() < deadline and not ended():
            time.sleep(0.02)
        if ended():
            return


def _failure_reason(folder: Path, code: int) -> str:
    progress = folder / "progress.json"
    if progress.is_file():
        try:
            error = json.loads(progress.read_text(encoding="utf-8")).get("error")
            if error:
                return str(error)
        except (OSError, ValueError):
            pass
    return f"the analysis stopped with exit code {code}; see power.log in its folder"
