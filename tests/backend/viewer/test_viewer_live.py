"""The live view fed by a real zenoh publisher in another process.

The publisher process plays a synthetic trial as the sim node would: 100 Hz telemetry in
batches of ten rows, and either a trial command first ("telemetry" mode) or no command but
a 200 Hz ``vehicle/state`` stream ("state" mode, like a view started mid-trial). The view,
in this process, must move its car to the published poses on the right road and lane.
"""

from __future__ import annotations

import contextlib
import subprocess
import sys
import textwrap
import threading
import time

import numpy as np
import pytest
from server_harness import free_port

from backend.core.config import ZenohSettings
from backend.viewer import ViewerOptions, ViewerServer

PUBLISHER = textwrap.dedent(
    """
    import sys, time
    import numpy as np
    import zenoh
    from backend.core.config import ZenohSettings
    from controller.drive import DriveSpec
    from controller.messages import Telemetry, TrialCommand, VehicleState
    from controller.road import load_road
    from controller.telemetry_io import TELEMETRY_NUMERIC_COLUMNS
    from controller.zenoh_session import key, make_config

    rig, listen, connect, duration, mode = sys.argv[1:6]
    road = load_road("test_short")
    settings = ZenohSettings(listen=[listen], connect=[connect])
    columns = tuple(TELEMETRY_NUMERIC_COLUMNS)
    drive = DriveSpec(law="tlc", lane_width=5.0, kind="test", road="test_short", seed=1)
    command = TrialCommand(action="start", trial_id="live-test", participant="P01",
                           drive=drive, duration=None)

    def lane(t):
        return 420.0 + 30.0 * t, 0.3 * np.sin(0.5 * t)  # in test_short's left curve

    def row(t):
        s, lateral = lane(t)
        x, y, heading = road.pose(s, lateral)
        values = dict.fromkeys(columns, 0.0)
        values.update(t=t, s=s, x=x, y=y, yaw=heading, lateral_offset=lateral, speed=30.0,
                      road_curvature=road.curvature_at(s), lane_width=5.0, tlc=3.0,
                      segment=road.segment_index(s))
        return tuple(float(values[c]) for c in columns)

    with zenoh.open(make_config(settings)) as session:
        telemetry = session.declare_publisher(key(rig, "telemetry"))
        commands = session.declare_publisher(key(rig, "trial/command"))
        states = session.declare_publisher(key(rig, "vehicle/state"))
        started = time.monotonic()
        step = 0
        while time.monotonic() - started < float(duration):
            if mode == "telemetry" and step % 10 == 0:
                commands.put(command.to_bytes())
            batch = Telemetry(columns, tuple(row((10 * step + i) * 0.01) for i in range(10)))
            telemetry.put(batch.to_bytes())
            for i in range(20):
                if mode == "state":
                    t = step * 0.1 + i * 0.005
                    s, lateral = lane(t)
                    state = VehicleState(seq=20 * step + i, t=t, s=s, lateral_offset=lateral,
                                         heading_error=0.0, speed=30.0, yaw_rate=0.0,
                                         road_curvature=road.curvature_at(s), lane_width=5.0,
                                         steering_wheel_angle=0.0, lateral_velocity=0.0,
                                         course_error=0.0)
                    states.put(state.to_bytes())
                time.sleep(0.005)
            step += 1
    """
)


FIRST_FRAME = 90.0
"""Seconds the view may wait for its first frame from a publisher process it started."""


def wait_for(predicate, timeout=15.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return predicate()


class Watcher:
    """A client of the view's viser websocket (what a browser tab is to it: viser counts
    a client from its first camera report), its messages drained on a thread: the live view
    draws only while a client is connected."""

    def __init__(self, viewer: ViewerServer) -> None:
        import msgspec
        import viser
        from viser._messages import ViewerCameraMessage
        from websockets.sync.client import connect

        self.socket = connect(
            f"ws://127.0.0.1:{viewer.viser.get_port()}",
            subprotocols=[f"viser-v{viser.__version__}"],
            max_size=None,
        )
        camera = ViewerCameraMessage(
            wxyz=(1.0, 0.0, 0.0, 0.0), position=(0.0, 0.0, 10.0), fov=1.0, near=0.1,
            far=1000.0, image_height=480, image_width=640, look_at=(0.0, 0.0, 0.0),
            up_direction=(0.0, 0.0, 1.0),
        )  # fmt: skip
        self.socket.send(msgspec.msgpack.encode(camera.as_serializable_dict()))
        self._thread = threading.Thread(target=self._drain, daemon=True)
        self._thread.start()

    def _drain(self) -> None:
        with contextlib.suppress(Exception):
            for _ in self.socket:
                pass

    def close(self) -> None:
        self.socket.close()
        self._thread.join(timeout=10)


class _Publisher:
    """The publisher process and a view connected to it over two fixed loopback ports
    (watched by a :class:`Watcher` unless ``watched`` is False)."""

    def __init__(self, folder, mode: str, watched: bool = True) -> None:
        viewer_endpoint = f"tcp/127.0.0.1:{free_port()}"
        publisher_endpoint = f"tcp/127.0.0.1:{free_port()}"
        script = folder / "publisher.py"
        script.write_text(PUBLISHER)
        self.folder = folder
        self.viewer = ViewerServer(
            ViewerOptions(
                port=0,
                rig=f"viewertest-{mode}",
                road="oudshoorn2018",
                rate_hz=30.0,
                zenoh=ZenohSettings(listen=[viewer_endpoint], connect=[publisher_endpoint]),
            )
        )
        self.log = (folder / "publisher.log").open("wb")  # a file, not a pipe nobody drains
        # 120 s of publishing, longer than any test needs (close() kills it)
        command = [sys.executable, str(script), f"viewertest-{mode}", publisher_endpoint,
                   viewer_endpoint, "120", mode]  # fmt: skip
        self.process = subprocess.Popen(
            command, cwd=str(_repo_root()), stdout=self.log, stderr=subprocess.STDOUT
        )
        self.watcher = Watcher(self.viewer) if watched else None

    def failure(self) -> str:
        output = (self.folder / "publisher.log").read_text(errors="replace")[-2000:]
        state = "running" if self.process.poll() is None else f"exited {self.process.returncode}"
        return f"no telemetry reached the view; publisher {state}: {output}"

    def close(self) -> None:
        if self.watcher is not None:
            self.watcher.close()
        self.process.kill()
        self.process.wait(timeout=10)
        self.log.close()
        self.viewer.stop()


def _lateral_at(t):
    return 0.3 * np.sin(0.5 * t)


def test_live_view_follows_telemetry_and_the_trial_command(tmp_path, short_road):
    publisher = _Publisher(tmp_path, "telemetry")
    viewer = publisher.viewer
    try:
        assert viewer.mode == "live"
        # the publisher's imports and zenoh's first connection: slow on a loaded machine
        assert wait_for(lambda: viewer.frame is not None, FIRST_FRAME), publisher.failure()
        # The trial command switched road and lane width.
        assert wait_for(lambda: viewer.road.name == "test_short" and viewer.lane_width == 5.0)
        first = np.array(viewer.handle("/vehicle/body").position, dtype=float)  # a copy

        def moved():
            now = np.asarray(viewer.handle("/vehicle/body").position)
            return np.linalg.norm(now[:2] - first[:2]) > 5.0

        assert wait_for(moved)
        # The drawn pose is a published one: on the road, at the published lateral offset.
        frame = viewer.frame
        s, lateral = short_road.local_coordinates(frame.x, frame.y)
        assert lateral == pytest.approx(_lateral_at((s - 420.0) / 30.0), abs=1e-6)
        # Telemetry-only: the frames are the batches' last rows (t = k·0.1 s + 0.09 s).
        assert round(frame.t * 100) % 10 == 9
        edge = np.asarray(viewer.handle("/road/left_edge").vertices, dtype=float)
        _, edge_lateral = short_road.local_coordinates(edge[:, 0], edge[:, 1])
        np.testing.assert_allclose(0.5 * (edge_lateral[0::2] + edge_lateral[1::2]), 2.5, atol=2e-3)
        assert wait_for(lambda: viewer.stats["samples_received"] >= 5)
        with pytest.raises(ValueError, match="live"):
            viewer.seek(1.0)
    finally:
        publisher.close()


def test_live_view_draws_every_tick_from_the_vehicle_state(tmp_path, short_road):
    publisher = _Publisher(tmp_path, "state")
    viewer = publisher.viewer
    try:
        # the publisher's imports and zenoh's first connection: slow on a loaded machine
        assert wait_for(lambda: viewer.frame is not None, FIRST_FRAME), publisher.failure()
        # No trial command: the road is found from where the telemetry is driven (in a
        # curve, where test_short and the default oudshoorn2018 part ways).
        assert wait_for(lambda: viewer.road.name == "test_short" and viewer.lane_width == 5.0)
        seen = set()
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            seen.add(round(viewer.frame.t, 3))
            time.sleep(0.01)
        # 200 Hz states drawn by a 30 Hz timer: far more distinct poses than the 10 Hz
        # telemetry batches would give, and at times between the batches' rows.
        assert len(seen) > 30
        assert any(round(t * 1000) % 10 != 0 for t in seen)
        frame = viewer.frame
        s, lateral = short_road.local_coordinates(frame.x, frame.y)
        assert s == pytest.approx(420.0 + 30.0 * frame.t, abs=1e-6)
        assert lateral == pytest.approx(_lateral_at(frame.t), abs=1e-6)
        assert frame.readout["tlc"] == 3.0  # merged in from the latest telemetry row
    finally:
        publisher.close()


def test_unwatched_live_view_follows_the_rig_but_draws_nothing(tmp_path, short_road):
    publisher = _Publisher(tmp_path, "state", watched=False)
    viewer = publisher.viewer
    try:
        # It follows the rig: telemetry arrives, the road it is driven on is found...
        assert wait_for(lambda: viewer.stats["samples_received"] >= 5, FIRST_FRAME), (
            publisher.failure()
        )
        assert wait_for(lambda: viewer.road.name == "test_short" and viewer.lane_width == 5.0)
        # ...but with no client connected no frame is built or sent.
        assert viewer.frame is None and viewer.stats["frames_drawn"] == 0
        assert wait_for(lambda: viewer._unwatched_row is not None)
        newest = viewer._unwatched_row["t"]  # the newest state taken so far
        watcher = Watcher(viewer)
        try:
            # A client that connects gets the current pose at once (the first tick after).
            assert wait_for(lambda: viewer.frame is not None)
            frame = viewer.frame
            assert frame.t >= newest
            _, lateral = short_road.local_coordinates(frame.x, frame.y)
            assert lateral == pytest.approx(_lateral_at(frame.t), abs=1e-6)
            body = np.asarray(viewer.handle("/vehicle/body").position, dtype=float)
            assert wait_for(lambda: viewer.stats["frames_drawn"] > 10)
        finally:
            watcher.close()
        assert np.isfinite(body).all()
        # The client left: drawing stops again.
        assert wait_for(lambda: not viewer.viser.get_clients())
        drawn = viewer.stats["frames_drawn"]
        time.sleep(0.2)
        assert viewer.stats["frames_drawn"] <= drawn + 1  # at most the tick under way
    finally:
        publisher.close()


def _repo_root():
    from pathlib import Path

    return Path(__file__).resolve().parents[3]
