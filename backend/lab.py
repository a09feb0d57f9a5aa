"""The trial runner: starts, follows and ends trials on the rig, and records them.

Every start command carries a fresh run token; a status or telemetry batch of the active
run that does not carry it (forged, or stray from another lab) is refused: counted
(`refused`, shown in the live readout), alerted once per run and key, and written to the
audit log as counts per key, reason and sender (the zenoh session it names as its source),
not a row per message.

One server drives one rig (``settings.rig``). A trial run goes

    start command → ``starting`` → (rig status running) ``running``
    → rig status finished → ``finished`` (the trial is completed, the session moves on)
    → rig status stopped/aborted/error, or no rig answer → ``ended_early`` (kept, marked;
      the experimenter repeats the trial or accepts the partial one)

Telemetry arriving while a run is active goes to its file through the
:class:`~backend.recorder.Recorder`. A run's end is handled ``trial_grace`` seconds after the
rig reports it, so that telemetry still in flight is kept, and later while the recording has
not yet reached the final status's time and rows still come (a server short of CPU works off
its telemetry after the status, although the rig sends the last rows first), for at most
``TELEMETRY_CATCH_UP`` seconds; a recording that ends short all the same is marked in the
run's health (``missing_end_s``). At start-up :meth:`Lab.recover`
finalises every half-written file and marks runs the previous process left open as
``ended_early`` / ``interrupted``.

A rig node that stops reporting health for ``NODE_TIMEOUT`` seconds during a confirmed run
(killed, crashed, cut off) raises a critical alert at once; a lost sim ends the run right
away (``sim_lost``: no more telemetry will come). A guided drive whose final status says it
went longer than ``server.unguided_limit`` without a fresh torque from the controller (the
sim's ``unguided_time``, which also catches a controller that died too late for the
health timeout) ends as ``controller_lost`` (ended early, so that the experimenter repeats
it); one whose torque the controller's safety layer forced to zero for longer than that
(e-stop, watchdog, invalid input: the sim's ``forced_zero_time``) ends as
``guidance_zeroed``. A manual drive needs no controller and stands. No drive starts
while a rig node reports an emergency stop, or while one sent from this server is not yet
reset (:meth:`Lab.start_blocker`).

``Lab`` itself is the shell: threads, the lock, the rig link and the database sessions. What
it decides comes from pure parts — ``backend.trial_launch`` (what a run is),
``backend.run_monitor`` (how it goes and ends, and the alerts' wording),
``backend.rig_readout`` (what the rig last said, the start blocker, the live readout) — and
what it stores goes through ``backend.trial_runs`` and ``backend.sessions``.
"""

from __future__ import annotations

import dataclasses
import logging
import queue
import secrets
import threading
import time
import uuid
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from backend import run_health, sessions, trial_runs
from backend.audit import audit
from backend.core.config import Settings
from backend.core.environment import environment
from backend.core.version import software_version
from backend.db import session_scope
from backend.errors import ConflictError, NotFoundError
from backend.guidance_watch import GuidanceWatch
from backend.models import Trial
from backend.recorder import Recorder
from backend.rig_readout import RigReadout
from backend.run_monitor import RunMonitor
from backend.trial_launch import plan_launch
from controller.messages import Health, Telemetry, TrialCommand, TrialStatus
from controller.zenoh_session import UNNAMED_SENDER

__all__ = ["Lab"]

log = logging.getLogger(__name__)

RIG_ACTIONS = ("stop", "abort", "estop", "reset")

TELEMETRY_CATCH_UP = 30.0
"""Longest a run's end waits for its recording to reach the final status's time [s]."""

TELEMETRY_STALLED = 5.0
"""An ending run stops waiting for its recording after this long without new rows [s]."""

CATCH_UP_POLL = 0.1
"""How often an ending run looks whether its recording has caught up [s]."""


class Lab:
    """Trial control and live readouts for one rig."""

    def __init__(
        self,
        settings: Settings,
        factory: sessionmaker[Session],
        *,
        connect_rig: bool = True,
    ) -> None:
        self.settings = settings
        self.factory = factory
        self.recorder = Recorder(settings.data_dir)
        self.readout = RigReadout()
        """What the rig last said (pure; fed by the callbacks below)."""
        self.guidance_watch = GuidanceWatch()
        """Alarms while the active guided drive runs without guidance torque."""
        self._lock = threading.RLock()
        self._active: RunMonitor | None = None
        self._timers: list[threading.Timer] = []
        self._stop = threading.Event()
        self._watchdog: threading.Thread | None = None
        # The emergency stop's bookkeeping (audit, alert) waits here for a thread that
        # already runs: starting one per stop made the event loop wait until the OS first
        # ran it, up to hundreds of ms on a loaded PC.
        self._estop_records: queue.SimpleQueue = queue.SimpleQueue()
        self._estop_recorder = threading.Thread(
            target=self._record_estops, name="estop-record", daemon=True
        )
        self._estop_recorder.start()
        self.rig_link = None
        if connect_rig:
            from backend.rig_link import RigLink

            self.rig_link = RigLink(
                settings.zenoh,
                settings.rig,
                on_status=self.on_status,
                on_telemetry=self.on_telemetry,
                on_health=self.on_health,
            )

    @property
    def health(self) -> dict[str, tuple[Health, float]]:
        """Node → (its last health report, when it arrived [monotonic s])."""
        return self.readout.health

    @property
    def refused(self):
        """Rig messages refused, by (key, reason, sender) [count]."""
        return self.readout.refused

    # -- lifecycle ------------------------------------------------------------------------

    def start(self) -> None:
        """Recover what a previous process left, then join the rig network."""
        self.recover()
        if self.rig_link is not None:
            self.rig_link.open()
        self._watchdog = threading.Thread(target=self._watch, name="lab-watchdog", daemon=True)
        self._watchdog.start()

    def close(self) -> None:
        self._stop.set()
        for timer in self._timers:
            timer.cancel()
        if self._watchdog is not None:
            self._watchdog.join(timeout=2.0)
        self._estop_records.put(None)  # after the stops still queued
        self._estop_recorder.join(timeout=10.0)
        with self._lock:
            active = self._active
        if active is not None:
            # the server goes down mid-trial: keep what was recorded, mark it
            self._end_run(active, "interrupted", "the server stopped during the trial")
        if self.rig_link is not None:
            self.rig_link.close()

    def recover(self) -> None:
        """Finalise half-written telemetry and close runs a previous process left open."""
        recovered = {str(p) for p in self.recorder.recover_all()}
        with session_scope(self.factory) as db:
            trial_runs.recover_open_runs(db, self.recorder, recovered)

    # -- commands ---------------------------------------------------------------------------

    def start_trial(
        self,
        trial_id: int,
        actor: str,
        duration: float | None = None,
        rerun_reason: str | None = None,
    ) -> int:
        """Start the planned trial ``trial_id`` (or, with ``rerun_reason``, drive again one
        already driven: ``backend.sessions.require_startable``); returns the new run's id."""
        rig_link = self._require_rig_link()
        with self._lock:
            blocker = self.start_blocker()
            if blocker is not None:
                raise ConflictError(blocker)
            if self._active is not None:
                raise ConflictError(f"trial {self._active.rig_trial_id} is still on the rig")
            status = self.readout.status
            if status is not None and status.state == "running":
                raise ConflictError(
                    f"the rig is running trial {status.trial_id}; abort it first (/api/rig/abort)"
                )
            with session_scope(self.factory) as db:
                trial = db.get(Trial, trial_id)
                if trial is None:
                    raise NotFoundError(f"no trial {trial_id}")
                ps = trial.session
                sessions.require_startable(ps, trial, rerun_reason)
                protocol, _ = sessions.context(ps)
                launch = plan_launch(
                    protocol,
                    trial,
                    len(trial.runs) + 1,
                    duration=(
                        duration or self.settings.server.trial_duration or protocol.trial.duration
                    ),
                    run_token=secrets.token_hex(16),
                    id_suffix=uuid.uuid4().hex[:8],
                    software={"software_version": software_version(), "environment": environment()},
                )
                run = trial_runs.create_run(
                    db,
                    trial,
                    launch,
                    self.settings.rig,
                    actor,
                    self.recorder,
                    rerun_reason=rerun_reason,
                )
                run_id, session_id = run.id, ps.id
            self._active = RunMonitor(
                run_id,
                launch.rig_trial_id,
                session_id,
                time.monotonic(),
                guided=launch.drive.guided,
                run_token=launch.command.run_token,
                counters_before=run_health.node_counters(dict(self.health)),
                refused_before=sum(self.refused.values()),
            )
            self.guidance_watch.clear()
        rig_link.send(launch.command)
        return run_id

    def command(self, action: str, actor: str) -> None:
        """Send stop, abort, estop or reset to the rig (for the running trial, if any)."""
        active = self.publish_command(action)
        self.record_command(action, actor, active)

    def publish_command(self, action: str) -> RunMonitor | None:
        """Only the rig message of :meth:`command` (no database): returns the run it was for."""
        if action not in RIG_ACTIONS:
            raise ValueError(f"unknown rig action {action!r}")
        rig_link = self._require_rig_link()
        with self._lock:
            active = self._active
            if active is not None and active.requested != "session_stop":
                active.requested = action
            self.readout.observe_command(action)
        rig_link.send(TrialCommand(action=action, trial_id=active.rig_trial_id if active else None))
        return active

    def record_command(self, action: str, actor: str, active: RunMonitor | None) -> None:
        """The audit entry (and for an emergency stop the alert) of a sent command."""
        with session_scope(self.factory) as db:
            audit(db, actor, f"rig.{action}", f"run:{active.run_id}" if active else "rig")
            if action == "estop":
                session_id = active.session_id if active else None
                sessions.add_alert(db, session_id, "estop", f"Emergency stop by {actor}.")

    def estop_now(self, actor: str) -> None:
        """The emergency stop on the caller's thread at once; its bookkeeping queued for a
        thread of its own (nothing here waits for a thread or the database)."""
        active = self.publish_command("estop")
        self._estop_records.put((actor, active))

    def _record_estops(self) -> None:
        while (record := self._estop_records.get()) is not None:
            actor, active = record
            try:
                self.record_command("estop", actor, active)
            except Exception:  # the stop itself was sent; the log says why its record failed
                log.exception("recording an emergency stop failed")

    def abort_for_session(self, session_id: int, actor: str) -> None:
        """Abort the rig's trial if it belongs to ``session_id`` (session stopped)."""
        with self._lock:
            active = self._active
            if active is not None and active.session_id == session_id:
                active.requested = "session_stop"
        if active is not None and active.session_id == session_id:
            self.command("abort", actor)

    def _require_rig_link(self):
        if self.rig_link is None:
            raise ConflictError("this server has no rig link (server.rig_link is off)")
        return self.rig_link

    # -- rig callbacks (zenoh threads) --------------------------------------------------------

    def _refuse(self, key: str, reason: str, active: RunMonitor | None, sender: str) -> None:
        """Count a refused rig message; the first of a run raises an alert. The audit log
        gets the counts per key, reason and sender (`_audit_refusals`), not a row per
        message. `sender`: the zenoh session the message names as its source."""
        with self._lock:
            alert = self.readout.refuse(key, reason, sender, active.run_id if active else None)
        if alert:
            log.warning("refused %s for run %s: %s", key, active.rig_trial_id, reason)
            with session_scope(self.factory) as db:
                sessions.add_alert(
                    db,
                    active.session_id,
                    "rig_message_refused",
                    active.refusal_message(key, reason, sender),
                )

    def _audit_refusals(self) -> None:
        with self._lock:
            new = self.readout.unaudited_refusals()
        if not new:
            return
        with session_scope(self.factory) as db:
            for (key, reason, sender), count in new.items():
                audit(db, "system", "rig.refused", key, reason=reason, sender=sender, count=count)

    def on_status(self, status: TrialStatus, sender: str = UNNAMED_SENDER) -> None:
        with self._lock:
            active = self._active
        if (
            active is not None
            and status.trial_id == active.rig_trial_id
            and status.run_token != active.run_token
        ):
            self._refuse("trial/status", "wrong run token", active, sender)
            return
        now = time.monotonic()
        with self._lock:
            self.readout.observe_status(status, now)
            active = self._active
            if active is None or not active.concerns(status):
                return
            if active.guided and status.state == "running":
                self.guidance_watch.observe(now, status)
            decision = active.on_status(status)
            if decision == "confirmed":
                with session_scope(self.factory) as db:
                    trial_runs.confirm_run(db, active.run_id)
            elif decision == "ended":
                end_state, message = active.outcome(status, self.settings.server.unguided_limit)
                self._end_run_later(active, end_state, message)

    def on_telemetry(self, batch: Telemetry, sender: str = UNNAMED_SENDER) -> None:
        with self._lock:
            active = self._active
        if active is not None and batch.run_token != active.run_token:
            self._refuse("telemetry", "wrong run token", active, sender)
            return
        with self._lock:
            self.readout.observe_telemetry(batch, time.monotonic())
            active = self._active
            if active is not None and not self.readout.other_trial_running(active.rig_trial_id):
                self.recorder.write(batch)

    def on_health(self, health: Health) -> None:
        self.readout.observe_health(health, time.monotonic())

    # -- ending ----------------------------------------------------------------------------

    def _end_run_later(self, active: RunMonitor, end_state: str, message: str) -> None:
        """End the run ``trial_grace`` s from now, so that telemetry in flight is kept, or
        once the recording reaches the final status's time, if that is later (at most
        ``TELEMETRY_CATCH_UP`` s later)."""
        give_up = time.monotonic() + self.settings.server.trial_grace + TELEMETRY_CATCH_UP
        self._later(self.settings.server.trial_grace, active, end_state, message, give_up)

    def _later(
        self, delay: float, active: RunMonitor, end_state: str, message: str, give_up: float
    ) -> None:
        timer = threading.Timer(
            delay, self._end_run_when_recorded, args=(active, end_state, message, give_up)
        )
        timer.daemon = True
        self._timers = [t for t in self._timers if t.is_alive()]
        self._timers.append(timer)
        timer.start()

    def _end_run_when_recorded(
        self, active: RunMonitor, end_state: str, message: str, give_up: float
    ) -> None:
        status = active.final_status
        behind = status is not None and not self.recorder.covers(status.t)
        now = time.monotonic()
        coming = self.recorder.idle_for(now) < TELEMETRY_STALLED
        if behind and coming and now < give_up and not self._stop.is_set():
            self._later(CATCH_UP_POLL, active, end_state, message, give_up)
            return
        if behind:
            log.warning(
                "run %s ends with its recording short of its end at t = %.2f s",
                active.rig_trial_id,
                status.t,
            )
        self._end_run(active, end_state, message)

    def _end_run(self, active: RunMonitor, end_state: str, message: str) -> None:
        with self._lock:
            if self._active is not active:
                return
            extra = {
                "end_state": end_state,
                "ended_early": end_state != "finished",
                "end_message": message,
            }
            try:
                result = self.recorder.close(extra)
            except Exception:
                log.exception("closing the telemetry file of %s failed", active.rig_trial_id)
                result = None
            health = self._drive_health(active, result.path) if result is not None else None
            with session_scope(self.factory) as db:
                trial_runs.close_run(
                    db, active.run_id, end_state, message, result, self.recorder, health=health
                )
            self._active = None

    def _drive_health(self, active: RunMonitor, path) -> dict[str, Any] | None:
        """The rig's health during the run (``backend.run_health``), or None if its file
        cannot be read (the run's end is stored all the same)."""
        from controller.telemetry_io import read_telemetry

        try:
            frame, _ = read_telemetry(path)
        except Exception:
            log.exception("reading the telemetry of %s for its health failed", active.rig_trial_id)
            return None
        flags = frame["safety_flags"].to_numpy() if "safety_flags" in frame else None
        status = active.final_status
        return run_health.drive_health(
            active.counters_before,
            run_health.node_counters(dict(self.health)),
            run_health.telemetry_counters(
                frame["t"].to_numpy(), flags, end_time=status.t if status is not None else None
            ),
            unguided_time=status.unguided_time if status is not None else None,
            forced_zero_time=status.forced_zero_time if status is not None else None,
            refused_messages=sum(self.refused.values()) - active.refused_before,
        )

    def _watch(self) -> None:
        timeout = self.settings.server.rig_start_timeout
        while not self._stop.wait(min(0.25, timeout / 4)):
            self._check_nodes()
            self._audit_refusals()
            with self._lock:
                active = self._active
                stale = active is not None and active.start_overdue(time.monotonic(), timeout)
            if stale:
                self._end_run(
                    active, "no_rig", f"the rig did not confirm the start within {timeout:g} s"
                )

    def _check_nodes(self) -> None:
        """Alert on (and mark the run for) rig nodes that stopped reporting mid-trial."""
        with self._lock:
            active = self._active
            if active is None:
                return
            newly_lost = active.lost_nodes(
                time.monotonic(),
                self.readout.last_health(),
                self.readout.trial_time(active.rig_trial_id),
            )
        for node in newly_lost:
            log.error("rig node %s lost during trial %s", node, active.rig_trial_id)
            with session_scope(self.factory) as db:
                sessions.add_alert(
                    db, active.session_id, f"{node}_lost", active.node_lost_message(node)
                )
                audit(db, "system", "rig.node_lost", f"run:{active.run_id}", node=node)
        if "sim" in newly_lost:
            self._end_run(
                active,
                "sim_lost",
                f"the sim node stopped reporting at t = {active.lost['sim']:.1f} s",
            )

    # -- readouts ----------------------------------------------------------------------------

    def start_blocker(self) -> str | None:
        """Why no drive may start now (an emergency stop), or None."""
        return self.readout.start_blocker(time.monotonic())

    def active_run_id(self) -> int | None:
        with self._lock:
            return self._active.run_id if self._active else None

    def live(self) -> dict[str, Any]:
        """Latest telemetry row, rig status and node health, as JSON-ready data."""
        now = time.monotonic()
        with self._lock:
            active = self._active
            watched = active is not None and active.guided and not active.ending
            alarm = self.guidance_watch.alarm(now) if watched else None
            return self.readout.live(
                now,
                rig=self.settings.rig,
                connected=self.rig_link is not None,
                active_run_id=active.run_id if active else None,
                guidance_alarm=dataclasses.asdict(alarm) if alarm else None,
                bad_messages=self.rig_link.bad_messages if self.rig_link is not None else 0,
                rejected_telemetry_batches=self.recorder.rejected_batches,
            )
