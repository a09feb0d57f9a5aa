"""The participant screens' server does no work per state while no page is connected.

A real :class:`DisplayServer` on a loopback port and a real websocket page; the states come
from a newest-only receiver (the interface a zenoh ring-of-one subscriber offers), which
counts how often it is asked. Issue 16: the view ran beside the rig decoding states for
pages that did not exist.
"""

from __future__ import annotations

import json
import threading
import time

from server_harness import wait_for
from websockets.sync.client import connect

from backend.viewer.display import DisplayServer
from controller.messages import VehicleState
from controller.road import load_road


class _Payload:
    def __init__(self, data: bytes) -> None:
        self._data = data

    def to_bytes(self) -> bytes:
        return self._data


class _Sample:
    def __init__(self, data: bytes) -> None:
        self.payload = _Payload(data)


class NewestState:
    """A ring of one, as zenoh's ``RingChannel(1)``: ``try_recv`` takes the newest state
    once; counts the calls."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._newest: bytes | None = None
        self.asked = 0

    def put(self, seq: int, s: float) -> None:
        state = VehicleState(seq=seq, t=0.001 * seq, s=s, lateral_offset=0.2, heading_error=0.0,
                             speed=25.0, yaw_rate=0.0, road_curvature=0.0, lane_width=3.0,
                             steering_wheel_angle=0.0, lateral_velocity=0.0,
                             course_error=0.0)  # fmt: skip
        with self._lock:
            self._newest = state.to_bytes()

    def try_recv(self):
        with self._lock:
            self.asked += 1
            data, self._newest = self._newest, None
        return None if data is None else _Sample(data)


def _poses(socket, count: int) -> list[dict]:
    poses = []
    while len(poses) < count:
        message = json.loads(socket.recv(timeout=20))
        if message["type"] == "pose":
            poses.append(message)
            socket.send("ack")
    return poses


def test_no_page_no_state_work_and_a_page_gets_the_current_pose_at_once():
    road = load_road("oudshoorn2018")
    states = NewestState()
    display = DisplayServer(road, 3.0, port=0, rate_hz=60.0)
    try:
        display.follow_states(states)
        for seq in range(1, 200):  # the rig drives while nobody watches
            states.put(seq, 20.0 + 0.025 * seq)
            time.sleep(0.002)
        assert states.asked == 0
        assert display.stats.ticks == 0 and display.stats.poses_sent == 0

        url = display.url("centre").replace("http://", "ws://").replace("/display?", "/display/ws?")
        with connect(url) as page:
            assert json.loads(page.recv(timeout=20))["type"] == "hello"
            first = _poses(page, 1)[0]
            assert first["seq"] == 199  # the newest state, not one from before
            x, y, _ = road.pose(20.0 + 0.025 * 199, 0.2)
            assert abs(first["x"] - x) < 1e-9 and abs(first["y"] - y) < 1e-9
            # While watched, the pump follows the states as before.
            states.put(500, 40.0)
            assert any(p["seq"] == 500 for p in _poses(page, 1))
        assert wait_for(lambda: display.stats.clients == 0, 20)
        asked = states.asked
        time.sleep(0.2)  # a dozen ticks at 60 Hz, were the pump still running
        assert states.asked <= asked + 1  # at most the tick that was under way
    finally:
        display.stop()
