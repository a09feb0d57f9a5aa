"""The suite's own free ports: below the ephemeral range, free, never handed out twice."""

from __future__ import annotations

import socket

import server_harness
from server_harness import PORTS_FROM, _ephemeral_low, free_port


def test_free_ports_lie_below_the_ephemeral_range_and_bind() -> None:
    ports = [free_port() for _ in range(50)]
    assert len(set(ports)) == len(ports)
    assert all(PORTS_FROM <= port < _ephemeral_low() for port in ports)
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", ports[-1]))  # still free


def test_a_port_in_use_is_passed_over(monkeypatch) -> None:
    held_port, next_port = free_port(), free_port()
    server_harness._handed_out -= {held_port, next_port}
    choices = iter([held_port, next_port])
    monkeypatch.setattr(server_harness._choose, "randrange", lambda low, high: next(choices))
    with socket.socket() as held:
        held.bind(("127.0.0.1", held_port))
        held.listen()
        assert free_port() == next_port
