"""The one settings object of steerlab, read from `STEERLAB_*` environment variables.

Nested groups use a double underscore: `STEERLAB_ZENOH__CONNECT='["tcp/10.0.0.2:7447"]'`.
Build it once per process with `get_settings()`; command-line options override fields by
`settings.model_copy(update=...)` in the CLI layer, never by mutating globals.
"""

from __future__ import annotations

import ipaddress
from functools import lru_cache
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, Field, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict


class ZenohSettings(BaseModel):
    """How a process joins the lab's zenoh network."""

    mode: Literal["peer", "client", "router"] = "peer"
    """peer (default, one machine), client (multi-PC lab behind a zenohd router), router."""
    listen: list[str] = Field(default_factory=list)
    """Endpoints to listen on, e.g. `tcp/127.0.0.1:7447`; empty = zenoh's loopback default."""
    connect: list[str] = Field(default_factory=list)
    """Endpoints to connect to, e.g. the router `tcp/192.168.1.10:7447`."""
    config_file: Path | None = None
    """A zenoh JSON5 config file; the options above are applied on top of it."""
    multicast_scouting: bool = False
    """Off by default so a lab's rigs never discover each other by accident."""
    auth: bool | None = None
    """Zenoh user/password authentication: None = on whenever this process listens on or
    connects to an address other than loopback (or uses TLS); true = on loopback too."""
    credentials_dir: Path | None = None
    """The lab's zenoh credentials and certificates; None = `<data_dir>/zenoh`."""
    insecure: bool = False
    """Allow listening on a non-loopback address without authentication (never needed)."""


class ServerSettings(BaseModel):
    """The experiment server (`steerlab serve`): sessions, cookies, trials."""

    session_hours: float = Field(default=12.0, gt=0.0)
    """Lifetime of an experimenter login [h]."""
    cookie_secure: bool = False
    """Always mark cookies Secure; they are Secure anyway whenever the request is HTTPS."""
    tablet_code_minutes: float = Field(default=10.0, gt=0.0)
    """How long a tablet pairing code stays valid [min]."""
    trial_duration: float | None = Field(default=None, gt=0.0)
    """Shorten every trial to this much simulated time [s] (demos, tests); None = protocol."""
    trial_grace: float = Field(default=0.5, ge=0.0)
    """Time to keep recording after the rig reports a trial's end [s] (late telemetry)."""
    unguided_limit: float = Field(default=1.0, gt=0.0)
    """A guided drive with more trial time than this without a fresh torque from the
    controller (the sim's `TrialStatus.unguided_time`) ends as `controller_lost`, also when
    the loss came too late for the health timeout to notice [s]."""
    demo: bool = False
    """Prepare the demo study (an in-silico cohort, analysed) on first start (`make run`)."""
    rig_link: bool = True
    """Join the zenoh network to command the rig (off for API-only use)."""
    rig_start_timeout: float = Field(default=10.0, gt=0.0)
    """A start the rig does not confirm within this time ends the run as no_rig [s]."""
    login_workers: int = Field(default=1, ge=1, le=16)
    """Threads checking passwords (argon2, ~0.4 s each), apart from the request pool."""
    login_capacity: int = Field(default=8, ge=1, le=1000)
    """Password checks admitted at once (running or waiting); beyond: 429 + Retry-After."""
    login_cpus: int | None = Field(default=None, ge=1, le=4096)
    """CPUs the password checks may use (Linux: their threads and argon2's are held to the
    last N of the server's CPUs); default all but one, so a login flood never takes every
    core from the event loop (the emergency stop, health) and the rig."""
    login_nice: int = Field(default=10, ge=0, le=19)
    """CPU niceness of the password-check threads (Linux): a login flood's checks give way
    to the event loop (the emergency stop, health) and the rig nodes. On a quiet 2-core
    machine, during bench_login_flood: e-stop p99 31-49 ms at 10 against 193 ms at 0; a
    lone login is as fast as before (it has its CPU to itself). 0: normal priority."""
    max_body_bytes: int = Field(default=1_048_576, ge=1024)
    """Largest request body [bytes]; larger ones are refused with 413 before reading."""
    export_keep_days: float = Field(default=7.0, gt=0.0)
    """Export bundles are deleted after download, and left-overs after this many days [d]."""
    api_docs: bool = False
    """Serve the interactive API docs at /api/docs (they load scripts from a CDN)."""
    tls_cert: Path | None = None
    """PEM certificate chain for HTTPS; with `tls_key`. Unset: see `tls`."""
    tls_key: Path | None = None
    """PEM private key of `tls_cert` (keep it 0600)."""
    tls_hosts: list[str] = Field(default_factory=list)
    """Extra names or addresses the generated server certificate covers (e.g. the lab PC's
    address as tablets reach it, when the host name does not resolve to it)."""
    tls: Literal["auto", "on", "off"] = "auto"
    """HTTPS: on (the given or the generated lab certificate), off (plain HTTP), or auto:
    on when serving beyond loopback or when a certificate is given, else off."""


class ScreenSettings(BaseModel):
    """One participant screen: its direction from straight ahead and its width."""

    name: str = Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]*$")
    yaw_offset_deg: float = Field(default=0.0, ge=-180.0, le=180.0)
    """Direction of the screen's centre from straight ahead [deg], + left."""
    fov_deg: float = Field(default=60.0, ge=1.0, le=170.0)
    """Horizontal field of view [deg]."""


class ViewerSettings(BaseModel):
    """The viser 3D view (live and replay), on its own port."""

    enabled: bool = True
    """Start the 3D view together with the backend."""
    host: str = "127.0.0.1"
    """Bind address; loopback unless told otherwise."""
    port: int = 8080
    road: str = "oudshoorn2018"
    """Road drawn until a trial command names another (name or YAML path)."""
    rate_hz: float = Field(default=30.0, ge=1.0, le=120.0)
    """Scene update rate [Hz]; the view only ever draws the latest telemetry sample."""
    camera: Literal["free", "chase", "driver"] = "chase"
    """Starting camera of the experimenter's view: free orbit, chase camera, or driver's eye."""
    display_port: int | None = Field(default=8081, ge=0, le=65535)
    """Port of the participant screens (`/display?screen=…`); None serves none."""
    display_rate_hz: float = Field(default=60.0, ge=1.0, le=144.0)
    """Pose rate of the participant screens [Hz]: the display's refresh rate."""
    light: Literal["day", "dusk"] = "day"
    """Light of the participant screens at start (the console can change it)."""
    screens: list[ScreenSettings] = Field(
        default_factory=lambda: [
            ScreenSettings(name="left", yaw_offset_deg=60.0),
            ScreenSettings(name="centre", yaw_offset_deg=0.0),
            ScreenSettings(name="right", yaw_offset_deg=-60.0),
        ]
    )
    """The participant screens; the default is the paper's three projectors, 180° wide."""
    secret: str | None = Field(default=None, min_length=16)
    """Secret of the 3D views' tokens; None = the file `<data_dir>/viewer.secret`."""


class LabSettings(BaseModel):
    """How `steerlab run` shares this PC between the rig and the rest of the lab."""

    background_nice: int = Field(default=10, ge=0, le=19)
    """CPU niceness added to the processes of `steerlab run` that are not the rig (the
    server with its recorder, the 3D view) on top of the supervisor's own, so that the sim
    and controller nodes (and the lab's router, which carries their messages) get the CPU
    first on a busy PC without real-time rights (Linux). 0: all at one priority. See
    docs/rig.md, "What a lab PC should do"."""
    background_session: bool = False
    """Start those services each in a session of its own, whose autogroup niceness is
    `background_nice` (`backend.background_session`): with Linux's autogroup on, a
    thread's niceness only counts against the threads of its own session, so a nice
    server in the rig's session still takes its CPU out of the rig's share, and only an
    autogroup's niceness counts against other sessions (a browser's). Off by default
    until measured on a quiet PC (docs/rig.md, "Sessions"): False keeps them in the
    supervisor's session, at thread niceness `background_nice`."""


class Settings(BaseSettings):
    """Everything configurable in steerlab; fields document their units and defaults."""

    model_config = SettingsConfigDict(
        env_prefix="STEERLAB_", env_nested_delimiter="__", extra="ignore"
    )

    data_dir: Path = Path("data")
    """Database, telemetry files and exports (the runtime parts are ignored by git)."""
    database_url: str | None = None
    """SQLAlchemy URL; default is the SQLite file `<data_dir>/steerlab.sqlite`."""
    admin_password: str | None = None
    """Creates the experimenter account `admin` on first start; generated if unset."""
    host: str = "127.0.0.1"
    """Backend bind address; loopback unless told otherwise."""
    port: int = 8000
    rig: str = "rig1"
    """Rig name: zenoh keys live under `steerlab/{rig}/`."""
    lsl: bool = False
    """Lab Streaming Layer: the sim node publishes the vehicle state and trial markers, the
    server a marker when a tablet shows a questionnaire (`backend.questionnaire_markers`)."""
    roads_dir: Path | None = None
    """Where the sim node looks up roads by name (`<name>.yaml`); None = the shipped
    `data/roads/`. Protocols and trial commands only ever name a road, never a path."""
    wordings_dir: Path | None = None
    """A lab's own questionnaire wordings (published translations, one YAML file each,
    `backend.questionnaires.wordings`); None = `<data_dir>/wordings`."""
    zenoh: ZenohSettings = Field(default_factory=ZenohSettings)
    server: ServerSettings = Field(default_factory=ServerSettings)
    viewer: ViewerSettings = Field(default_factory=ViewerSettings)
    lab: LabSettings = Field(default_factory=LabSettings)

    @field_validator("admin_password")
    @classmethod
    def _admin_password_rule(cls, value: str | None) -> str | None:
        # the same rule as every new account's password, checked before anything starts
        from backend.auth import password_problem

        problem = password_problem(value, "admin") if value else None
        if problem:
            raise ValueError(problem)
        return value

    @model_validator(mode="after")
    def _credentials_under_the_data_dir(self) -> Settings:
        if self.zenoh.credentials_dir is None:
            self.zenoh = self.zenoh.model_copy(update={"credentials_dir": self.data_dir / "zenoh"})
        return self

    @property
    def resolved_wordings_dir(self) -> Path:
        return self.wordings_dir or self.data_dir / "wordings"

    @property
    def resolved_database_url(self) -> str:
        return self.database_url or f"sqlite:///{(self.data_dir / 'steerlab.sqlite').as_posix()}"


def serves_beyond_loopback(host: str) -> bool:
    """Whether a server bound to ``host`` is reachable from other machines."""
    if host in ("localhost", ""):
        return host == ""
    try:
        return not ipaddress.ip_address(host).is_loopback
    except ValueError:
        return True  # a host name: assume it is the lab network's


def tls_enabled(settings: Settings) -> bool:
    """Whether the experiment server speaks HTTPS with these settings."""
    server = settings.server
    if server.tls == "auto":
        return server.tls_cert is not None or serves_beyond_loopback(settings.host)
    return server.tls == "on"


@lru_cache
def get_settings() -> Settings:
    return Settings()
