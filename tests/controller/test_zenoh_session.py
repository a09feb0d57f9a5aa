"""The zenoh config builder and key names, and real sessions over loopback."""

from __future__ import annotations

import json
import threading
import time

import pytest
import zenoh
from server_harness import free_port, wait_for

from backend.core.config import ZenohSettings
from controller.zenoh_session import NODE_ENDPOINTS, in_network_thread, key, make_config


def endpoints(config: zenoh.Config, path: str):
    return json.loads(config.get_json(path))


def test_key_names():
    assert key("rig1", "vehicle/state") == "steerlab/rig1/vehicle/state"
    assert key("rig-2", "health/*") == "steerlab/rig-2/health/*"
    for bad_rig in ("", "a/b", "r*", "rig 1"):
        with pytest.raises(ValueError, match="rig"):
            key(bad_rig, "telemetry")
    for bad_name in ("", "/telemetry", "a//b", "a b"):
        with pytest.raises(ValueError, match="key name"):
            key("rig1", bad_name)


def test_default_config_is_loopback_peer_without_multicast():
    for node, own in NODE_ENDPOINTS.items():
        config = make_config(ZenohSettings(), node=node)
        assert json.loads(config.get_json("mode")) == "peer"
        assert json.loads(config.get_json("scouting/multicast/enabled")) is False
        assert endpoints(config, "listen/endpoints") == [own]
        assert endpoints(config, "connect/endpoints") == [
            e for n, e in NODE_ENDPOINTS.items() if n != node
        ]
    other = make_config(ZenohSettings(), node=None)
    assert endpoints(other, "listen/endpoints") == ["tcp/127.0.0.1:0"]
    assert sorted(endpoints(other, "connect/endpoints")) == sorted(NODE_ENDPOINTS.values())


def test_explicit_endpoints_replace_defaults():
    # (a remote router turns authentication on by itself: off here, there are no credentials)
    settings = ZenohSettings(mode="client", connect=["tcp/10.0.0.2:7447"], auth=False)
    config = make_config(settings, node="sim")
    assert json.loads(config.get_json("mode")) == "client"
    assert endpoints(config, "connect/endpoints") == ["tcp/10.0.0.2:7447"]
    settings = ZenohSettings(listen=["tcp/127.0.0.1:17000"])
    config = make_config(settings, node="controller")
    assert endpoints(config, "listen/endpoints") == ["tcp/127.0.0.1:17000"]


def test_config_file_is_the_base(tmp_path):
    path = tmp_path / "zenoh.json5"
    path.write_text('{ mode: "client", connect: { endpoints: ["tcp/10.1.1.1:7447"] } }')
    config = make_config(ZenohSettings(config_file=path, auth=False))
    assert json.loads(config.get_json("mode")) == "client"
    assert endpoints(config, "connect/endpoints") == ["tcp/10.1.1.1:7447"]
    config = make_config(ZenohSettings(config_file=path, connect=["tcp/10.2.2.2:7447"], auth=False))
    assert endpoints(config, "connect/endpoints") == ["tcp/10.2.2.2:7447"]
    with pytest.raises(ValueError, match="does not exist"):
        make_config(ZenohSettings(config_file=tmp_path / "missing.json5"))


def test_three_sessions_mesh_through_gossip():
    """Two members that only know the hub's endpoint still reach each other, also after
    the hub is gone (gossip made them connect directly)."""
    hub_endpoint = "tcp/127.0.0.1:17451"
    hub = zenoh.open(make_config(ZenohSettings(listen=[hub_endpoint], connect=[])))
    member = ZenohSettings(listen=["tcp/127.0.0.1:0"], connect=[hub_endpoint])
    with zenoh.open(make_config(member)) as a, zenoh.open(make_config(member)) as b:
        got: list[bytes] = []
        name = key("testrig", "trial/status")
        subscriber = b.declare_subscriber(
            name, lambda sample: got.append(sample.payload.to_bytes())
        )
        publisher = a.declare_publisher(name)
        assert wait_for(lambda: (publisher.put(b"hello"), bool(got))[1])
        hub.close()
        time.sleep(0.3)
        got.clear()
        assert wait_for(lambda: (publisher.put(b"again"), b"again" in got)[1])
        subscriber.undeclare()


def test_default_network_finds_each_other_in_any_start_order(monkeypatch):
    """With no endpoints configured, the sim, the controller and a third process (the
    backend) reach one another; the rig ports are moved off the production ones here."""
    import controller.zenoh_session as zs

    monkeypatch.setitem(zs.NODE_ENDPOINTS, "sim", "tcp/127.0.0.1:17452")
    monkeypatch.setitem(zs.NODE_ENDPOINTS, "controller", "tcp/127.0.0.1:17453")
    defaults = ZenohSettings()
    name = key("testrig-default", "trial/command")
    # The backend first (nobody listens yet), then the controller, then the sim.
    with (
        zenoh.open(make_config(defaults, node=None)) as backend,
        zenoh.open(make_config(defaults, node="controller")) as controller,
        zenoh.open(make_config(defaults, node="sim")) as sim,
    ):
        got: dict[str, list[bytes]] = {"controller": [], "sim": []}
        controller.declare_subscriber(name, lambda s: got["controller"].append(b"x"))
        sim.declare_subscriber(name, lambda s: got["sim"].append(b"x"))
        publisher = backend.declare_publisher(name)
        assert wait_for(lambda: (publisher.put(b"go"), bool(got["controller"] and got["sim"]))[1])


def test_a_network_thread_keeps_its_python_thread_state():
    """A callback in zenoh's network thread (`in_network_thread`) sees its thread's
    `threading.local` values of the messages before: the thread's Python state lives on,
    instead of being made and freed per message."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    listener = ZenohSettings(listen=[endpoint], connect=[])
    dialler = ZenohSettings(listen=["tcp/127.0.0.1:0"], connect=[endpoint])
    name = key("testrig-thread", "vehicle/state")
    seen = threading.local()
    counts: dict[int, int] = {}

    def on_sample(sample: zenoh.Sample) -> None:
        seen.count = getattr(seen, "count", 0) + 1
        counts[threading.get_native_id()] = seen.count

    with zenoh.open(make_config(listener)) as a, zenoh.open(make_config(dialler)) as b:
        b.declare_subscriber(name, in_network_thread(on_sample))
        publisher = a.declare_publisher(name)
        assert wait_for(lambda: (publisher.put(b"first"), bool(counts))[1])
        before = sum(counts.values())
        for _ in range(200):
            publisher.put(b"state")
        assert wait_for(lambda: sum(counts.values()) >= before + 200)
        # zenoh's own threads, not Python's: no thread that Python started and that runs
        # now has their kernel ids (threads that Python did not start are listed as dummy
        # threads, also long after they ended, under ids that later threads reuse)
        python_threads = {
            thread.native_id
            for thread in threading.enumerate()
            if not isinstance(thread, threading._DummyThread)
        }
        assert not set(counts) & python_threads
    assert max(counts.values()) > 1
