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

import json
import re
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

# Key names under steerlab/{rig}/ (architecture.md).
VEHICLE_STATE = "vehicle/state"
GUIDANCE_TORQUE = "guidance/torque"
WHEEL_STATE = "wheel/state"
TELEMETRY = "telemetry"
TRIAL_COMMAND = "trial/command"
TRIAL_STATUS = "trial/status"
HEALTH_PREFIX = "health"

_RIG_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")
_CHUNK = r"(?:[A-Za-z0-9_.-]+|\*\*?)"
_KEY_NAME = re.compile(rf"^{_CHUNK}(?:/{_CHUNK})*$")


def key(rig: str, name: str) -> str:
    """The zenoh key `steerlab/{rig}/{name}`, e.g. `key("rig1", "vehicle/state")`.

    `rig` must be a plain name (letters, digits, `_`, `-`, `.`); `name` a slash-separated
    path of such chunks, where a chunk may be the wildcard `*` or `**` (to subscribe).
    """
    if not isinstance(rig, str) or not _RIG_NAME.match(rig):
        raise ValueError(f"rig must be a name of letters, digits, '_', '-', '.', got {rig!r}")
    if not isinstance(name, str) or not _KEY_NAME.match(name):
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


def make_config(zenoh_settings: ZenohSettings, *, node: str | None = None) -> zenoh.Config:
    """Build the `zenoh.Config` for one process from `settings.zenoh`.

    Parameters
    ----------
    zenoh_settings:
        `backend.core.config.ZenohSettings` (mode, listen, connect, config_file,
        multicast_scouting).
    node:
        The process's role for the default loopback network: "sim" and "controller" listen
        on their `NODE_ENDPOINTS` port; anything else listens on a free loopback port.
        Every process connects to the rig-node ports it does not own.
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

    def wanted(name: str) -> bool:
        return not from_file or name in fields_set

    default_listen, default_connect = default_endpoints(node)
    if wanted("mode"):
        _insert(config, "mode", zenoh_settings.mode)
    if wanted("multicast_scouting"):
        _insert(config, "scouting/multicast/enabled", bool(zenoh_settings.multicast_scouting))
    if zenoh_settings.listen:
        _insert(config, "listen/endpoints", list(zenoh_settings.listen))
    elif not from_file and zenoh_settings.mode != "client":
        _insert(config, "listen/endpoints", default_listen)
    if zenoh_settings.connect:
        _insert(config, "connect/endpoints", list(zenoh_settings.connect))
    elif not from_file:
        _insert(config, "connect/endpoints", default_connect)
    if not from_file:
        # Gossip over the open links is what turns the star of default connections into a
        # full mesh of peers (see the module docstring); it never leaves those links.
        _insert(config, "scouting/gossip/enabled", True)
        # The 1 kHz keys go out as express real-time messages, a batch each; zenoh's default
        # queue holds 2 batches per priority. 16 (zenoh's maximum) ride out a 16 ms gap of
        # its one sending thread before a put has to wait (`RIG_CONGESTION_CONTROL`).
        _insert(config, "transport/link/tx/queue/size/real_time", REAL_TIME_QUEUE_BATCHES)
    return config


def open_session(zenoh_settings: ZenohSettings, *, node: str | None = None) -> zenoh.Session:
    """`zenoh.open(make_config(...))`; use it in a `with` block."""
    import zenoh

    return zenoh.open(make_config(zenoh_settings, node=node))


def in_network_thread(callback):
    """A subscriber handler that runs `callback` in zenoh's own network thread.

    zenoh-python's default hands each sample to a Python thread of its own, one more wake-up
    and interpreter hand-over per message; for the rig's 1 kHz keys that hop is a good part
    of the round trip (`benchmarks/bench_rig.py`). The callback must be quick and must not
    block: it holds up the link's other messages while it runs. (`indirect` is marked
    unstable in zenoh-python; without it, the default handler.)
    """
    import zenoh

    try:
        return zenoh.handlers.Callback(callback, indirect=False)
    except TypeError:
        return callback
