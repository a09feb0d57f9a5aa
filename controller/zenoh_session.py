"""The one place that builds a `zenoh.Config`, and the key names of the rig.

Default network (no listen/connect configured): peer mode, multicast scouting off, loopback
only, and still no manual endpoints needed on one machine. The two rig nodes listen on fixed
loopback ports (`NODE_ENDPOINTS`: sim 7450, controller 7451); every process connects to the
rig nodes' ports it does not own, and listens itself on a random loopback port. Zenoh's
gossip scouting (on, over the links already open) then tells each peer about the others'
listeners, so the peers form a full mesh: the backend and a 3D view talk to both nodes
directly, and killing one node does not cut the others off. Connecting to a port nobody
listens on yet is retried in the background, so processes may start in any order. Two sim
nodes on one machine clash on port 7450 by design: one sim per rig per machine.

A multi-PC lab sets `--connect`/`--listen` (or `STEERLAB_ZENOH__CONNECT`, `...__LISTEN`,
`...__MODE=client` behind a zenohd router, or a zenoh JSON5 `config_file`). Explicit
`listen` or `connect` replace the respective default; with a config file only the
explicitly set settings are applied on top of it.
"""

from __future__ import annotations

import ipaddress
import json
import re
import threading
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import zenoh

    from backend.core.config import ZenohSettings

NODE_ENDPOINTS: dict[str, str] = {
    "sim": "tcp/127.0.0.1:7450",
    "controller": "tcp/127.0.0.1:7451",
}
"""Fixed loopback endpoint each rig node listens on by default."""

REAL_TIME_QUEUE_BATCHES = 16
"""Send-queue batches of zenoh's real-time priority (zenoh's default: 2, its maximum: 16)."""

RIG_CONGESTION_CONTROL = "BLOCK"
"""Congestion control of `vehicle/state` and `guidance/torque` (a `zenoh.CongestionControl`
name). With DROP, zenoh drops a message after 1 ms without room in the send queue, which
on a busy PC lost states and torques for good (`benchmarks/bench_rig.py`: "never
answered" though the controller had the state). BLOCK makes such a message late instead
(the sim counts it: stale torque, late answer). The price: a peer that stops reading but
keeps its link open stalls the put until zenoh closes that link (5 s)."""

LOOPBACK_ANY_PORT = "tcp/127.0.0.1:0"
"""Where every other process listens by default (a free port, advertised by gossip)."""

CLIENT_CONNECT_TIMEOUT_MS = 15_000
"""How long a client keeps trying to reach its router before giving up [ms]."""

# Key names under steerlab/{rig}/ (architecture.md).
VEHICLE_STATE = "vehicle/state"
GUIDANCE_TORQUE = "guidance/torque"
WHEEL_STATE = "wheel/state"
TELEMETRY = "telemetry"
TRIAL_COMMAND = "trial/command"
TRIAL_STATUS = "trial/status"
HEALTH_PREFIX = "health"

_RIG_NAME = re.compile(r"[A-Za-z0-9_.-]+")  # fullmatch: "$" would accept a trailing newline
_CHUNK = r"(?:[A-Za-z0-9_.-]+|\*\*?)"
_KEY_NAME = re.compile(rf"{_CHUNK}(?:/{_CHUNK})*")


def key(rig: str, name: str) -> str:
    """The zenoh key `steerlab/{rig}/{name}`, e.g. `key("rig1", "vehicle/state")`.

    `rig` must be a plain name (letters, digits, `_`, `-`, `.`); `name` a slash-separated
    path of such chunks, where a chunk may be the wildcard `*` or `**` (to subscribe).
    """
    if not isinstance(rig, str) or not _RIG_NAME.fullmatch(rig):
        raise ValueError(f"rig must be a name of letters, digits, '_', '-', '.', got {rig!r}")
    if not isinstance(name, str) or not _KEY_NAME.fullmatch(name):
        raise ValueError(
            f"key name must be a slash-separated path like 'vehicle/state', got {name!r}"
        )
    return f"steerlab/{rig}/{name}"


def health_key(rig: str, node: str) -> str:
    """`steerlab/{rig}/health/{node}`."""
    return key(rig, f"{HEALTH_PREFIX}/{node}")


def default_endpoints(node: str | None) -> tuple[list[str], list[str]]:
    """(listen, connect) endpoints of the default loopback network for a node name.

    `node` is "sim", "controller", or anything else / None for other processes (backend,
    viewers, benchmarks), which own no fixed port.
    """
    own = NODE_ENDPOINTS.get(node or "")
    listen = [own] if own else [LOOPBACK_ANY_PORT]
    connect = [endpoint for name, endpoint in NODE_ENDPOINTS.items() if name != node]
    return listen, connect


def _insert(config: zenoh.Config, path: str, value: Any) -> None:
    config.insert_json5(path, json.dumps(value))


class InsecureNetworkError(ValueError):
    """A process would accept connections from other machines without authentication."""


def endpoint_is_loopback(endpoint: str) -> bool:
    """Whether a zenoh endpoint (`tcp/127.0.0.1:7447`, `tls/[::1]:7447`, ...) stays on
    this machine: a loopback address, `localhost`, or a unix socket."""
    protocol, _, address = endpoint.partition("/")
    if protocol.startswith("unixsock") or protocol == "vsock":
        return protocol.startswith("unixsock")
    address = address.split("#", 1)[0].split("?", 1)[0]
    host = address.rsplit(":", 1)[0].strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a host name: assume another machine


def _endpoints(config: zenoh.Config, path: str, mode: str) -> list[str]:
    value = json.loads(config.get_json(path))
    if isinstance(value, dict):
        value = value.get(mode) or []
    return list(value or [])


def make_config(zenoh_settings: ZenohSettings, *, node: str | None = None) -> zenoh.Config:
    """Build the `zenoh.Config` for one process from `settings.zenoh`.

    Parameters
    ----------
    zenoh_settings:
        `backend.core.config.ZenohSettings` (mode, listen, connect, config_file,
        multicast_scouting, auth, credentials_dir, insecure).
    node:
        The process's role (`controller.rig_security.ROLES`, or "router"). For the default
        loopback network, "sim" and "controller" listen on their `NODE_ENDPOINTS` port and
        anything else on a free loopback port; every process connects to the rig-node
        ports it does not own. With authentication on, the role is the zenoh user name.

    A config file never weakens these defaults: multicast scouting stays as the settings
    say (off), the listen endpoints stay loopback unless the file (or the settings) name
    them, and authentication, TLS and the router's access rules are added on top. A process
    that would listen on a non-loopback address without authentication raises
    `InsecureNetworkError` unless `insecure` is set.
    """
    import zenoh

    fields_set = zenoh_settings.model_fields_set
    from_file = zenoh_settings.config_file is not None
    if from_file:
        path = zenoh_settings.config_file
        if not path.is_file():
            raise ValueError(f"zenoh config file {path} does not exist")
        config = zenoh.Config.from_file(str(path))
    else:
        config = zenoh.Config()
    default_listen_value = zenoh.Config().get_json("listen/endpoints")
    file_sets_listen = from_file and config.get_json("listen/endpoints") != default_listen_value

    if not from_file or "mode" in fields_set:
        _insert(config, "mode", zenoh_settings.mode)
    mode = json.loads(config.get_json("mode"))
    _insert(config, "scouting/multicast/enabled", bool(zenoh_settings.multicast_scouting))
    default_listen, default_connect = default_endpoints(node)
    if zenoh_settings.listen:
        _insert(config, "listen/endpoints", list(zenoh_settings.listen))
    elif not file_sets_listen:
        _insert(config, "listen/endpoints", default_listen if mode != "client" else [])
    if zenoh_settings.connect:
        _insert(config, "connect/endpoints", list(zenoh_settings.connect))
    elif not from_file:
        _insert(config, "connect/endpoints", default_connect)
    if mode == "client" and not from_file:
        # Keep trying the router for a while (it may be starting, or busy) instead of
        # failing at the first refused attempt.
        _insert(config, "connect/timeout_ms", CLIENT_CONNECT_TIMEOUT_MS)
    if not from_file:
        # Gossip over the open links is what turns the star of default connections into a
        # full mesh of peers (see the module docstring); it never leaves those links.
        _insert(config, "scouting/gossip/enabled", True)
        # The 1 kHz keys go out as express real-time messages, a batch each; zenoh's default
        # queue holds 2 batches per priority. 16 (zenoh's maximum) ride out a 16 ms gap of
        # its one sending thread before a put has to wait (`RIG_CONGESTION_CONTROL`).
        _insert(config, "transport/link/tx/queue/size/real_time", REAL_TIME_QUEUE_BATCHES)
    _secure(config, zenoh_settings, node, mode)
    return config


def _secure(config: zenoh.Config, zenoh_settings: ZenohSettings, role: str | None, mode: str):
    """Authentication, TLS and (for a router) the access rules, as the endpoints need."""
    from controller import rig_security

    listen = _endpoints(config, "listen/endpoints", mode)
    connect = _endpoints(config, "connect/endpoints", mode)
    tls = any(e.startswith("tls/") for e in [*listen, *connect])
    exposed = [e for e in listen if not endpoint_is_loopback(e)]
    remote = exposed or [e for e in connect if not endpoint_is_loopback(e)]
    auth = zenoh_settings.auth if zenoh_settings.auth is not None else bool(remote or tls)
    if exposed and not auth and not zenoh_settings.insecure:
        raise InsecureNetworkError(
            f"refusing to listen on {', '.join(exposed)} without authentication: anyone on "
            "that network could command the rig and read participant codes. Leave "
            "STEERLAB_ZENOH__AUTH unset (authentication is on for such addresses) or set it "
            "to true, or pass --insecure if this network really is closed."
        )
    if not auth and not tls:
        return
    directory = zenoh_settings.credentials_dir
    if directory is None:
        raise rig_security.CredentialsError("authentication needs a credentials_dir")
    if role not in (*rig_security.ROLES, rig_security.ROUTER):
        raise rig_security.CredentialsError(
            f"authentication needs the process's role, one of {rig_security.ROLES}"
        )
    files = rig_security.role_files(directory, role)
    accepts = mode == "router" or (mode == "peer" and listen)
    if auth:
        if role != rig_security.ROUTER:
            _insert(config, "transport/auth/usrpwd/user", role)
            _insert(
                config,
                "transport/auth/usrpwd/password",
                rig_security.read_password(directory, role),
            )
        dictionary = rig_security.role_files(directory, rig_security.ROUTER).dictionary
        if accepts:
            if not dictionary.is_file():
                raise rig_security.CredentialsError(
                    f"a {mode} that accepts connections with authentication needs the lab's "
                    f"password list {dictionary} (made by `steerlab router`)"
                )
            _insert(config, "transport/auth/usrpwd/dictionary_file", str(dictionary))
        if mode == "router":
            _insert(config, "access_control", rig_security.access_control())
    if tls:
        for path in (files.ca, files.certificate, files.private_key):
            if not path.is_file():
                raise rig_security.CredentialsError(
                    f"TLS needs {path}: start `steerlab router` on the lab server once and "
                    "copy the folders it names to this machine"
                )
        tls_config = {
            "root_ca_certificate": str(files.ca),
            "listen_private_key": str(files.private_key),
            "listen_certificate": str(files.certificate),
            "connect_private_key": str(files.private_key),
            "connect_certificate": str(files.certificate),
            "enable_mtls": True,
            # A client checks that the router's certificate names the host it dialled
            # (zenoh's default, pinned here so that no config file can turn it off).
            "verify_name_on_connect": True,
        }
        for name, value in tls_config.items():
            _insert(config, f"transport/link/tls/{name}", value)


def real_time_publisher(session: zenoh.Session, key_expr: str) -> zenoh.Publisher:
    """A publisher for one of the rig's 1 kHz keys (`vehicle/state`, `guidance/torque`):
    zenoh's real-time priority, express (no batching), `RIG_CONGESTION_CONTROL`."""
    import zenoh

    return session.declare_publisher(
        key_expr,
        congestion_control=getattr(zenoh.CongestionControl, RIG_CONGESTION_CONTROL),
        priority=zenoh.Priority.REAL_TIME,
        express=True,
    )


UNNAMED_SENDER = "unnamed sender"
"""What `sender_of` says of a sample that names no source."""


class NamedPublisher:
    """A publisher whose samples name their source: its zenoh session id (with the
    publisher's entity id and a sequence number, zenoh's `SourceInfo`), so that a receiver
    that refuses a message can count it per sender (`sender_of`). For the sim's status and
    telemetry; not for the 1 kHz keys. One thread puts at a time. (`SourceInfo` is marked
    unstable in zenoh-python; a zenoh without it sends plain samples.)"""

    def __init__(self, publisher: zenoh.Publisher) -> None:
        import zenoh

        self._publisher = publisher
        self._source = getattr(publisher, "id", None)
        self._sequence = 0
        self._source_info = getattr(zenoh, "SourceInfo", None)

    def put(self, payload: bytes) -> None:
        if self._source_info is None or self._source is None:
            self._publisher.put(payload)
            return
        self._sequence += 1
        self._publisher.put(payload, source_info=self._source_info(self._source, self._sequence))


def sender_of(sample: zenoh.Sample) -> str:
    """The zenoh session id a sample names as its source (see `NamedPublisher`), or
    `UNNAMED_SENDER`. A sender's own claim, not proof of who it is (the router's login and
    access rules are that, and a subscriber cannot see them): it tells apart the senders of
    what the server refuses."""
    info = getattr(sample, "source_info", None)
    return str(info.source_id.zid) if info is not None else UNNAMED_SENDER


def open_session(zenoh_settings: ZenohSettings, *, node: str | None = None) -> zenoh.Session:
    """`zenoh.open(make_config(...))`; use it in a `with` block."""
    import zenoh

    return zenoh.open(make_config(zenoh_settings, node=node))


_KEPT = threading.local()
"""`state` is set in each thread whose Python thread state `keep_thread_state` keeps: once
per thread, however many handlers run in it."""


def keep_thread_state() -> None:
    """Keep the calling thread's Python thread state for the life of the thread.

    A thread that Python did not start (zenoh's network threads) gets a thread state from
    `PyGILState_Ensure` each time it calls into Python, and `PyGILState_Release` deletes
    it again at the end of the call: on CPython 3.11 a new thread state and its 16 KB
    frame stack, one `mmap` and one `munmap` per message (strace: one each per state), and
    a `munmap` in a process with more threads on more cores makes the kernel flush their
    address translations too. One `PyGILState_Ensure` never released keeps the thread
    state (its counter never drops back to 0), so later calls only take the interpreter.
    Call it with the interpreter held, once per thread; harmless in a Python thread.
    """
    import ctypes

    ctypes.pythonapi.PyGILState_Ensure()


def in_network_thread(callback):
    """A subscriber handler that runs `callback` in zenoh's own network thread.

    zenoh-python's default hands each sample to a Python thread of its own, one more wake-up
    and interpreter hand-over per message; for the rig's 1 kHz keys that hop is a good part
    of the round trip (`benchmarks/bench_rig.py`). The callback must be quick and must not
    block: it holds up the link's other messages while it runs. Each network thread keeps
    its Python thread state from its first message on (`keep_thread_state`: without it,
    every message made and freed one, which cost more CPU than the hop saved). (`indirect`
    is marked unstable in zenoh-python; without it, the default handler.)
    """
    import zenoh

    def run(sample: zenoh.Sample) -> None:
        if not hasattr(_KEPT, "state"):
            keep_thread_state()
            _KEPT.state = True
        callback(sample)

    try:
        return zenoh.handlers.Callback(run, indirect=False)
    except TypeError:
        return callback
