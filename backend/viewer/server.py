"""The viser 3D view: a thin layer that draws :mod:`backend.viewer.scene` in a browser.

Two sources, one scene. The view's own timer thread asks its source for the newest row at
``rate_hz`` (30 Hz by default) and draws it:

- **live** (:mod:`backend.viewer.live`): the rig's ``vehicle/state``, ``telemetry`` and
  ``trial/command`` over zenoh, newest only, so a slow browser or a busy view never slows
  the rig; while no browser is connected it follows the rig's road but draws nothing;
- **replay** (:mod:`backend.viewer.replay`): one recorded trial from its telemetry file,
  with a time slider, play/pause and a speed of 0.25×–8×.

viser listens on loopback only; the public port is the token gate's
(:mod:`backend.viewer.gate`).

Scene nodes are named by path: ``/ground``, ``/road/surface``, ``/road/left_edge``,
``/road/right_edge``, ``/vehicle/body`` (a frame carrying ``T_world_vehicle``, with the
car's boxes below it), ``/vehicle/trail`` (world frame), and ``/guidance`` (a frame with
the same pose) holding ``/guidance/left_path``, ``/guidance/right_path`` and their
``…_label`` in vehicle coordinates, so that following the car moves transforms only and
line geometry is resent only when its shape changes (at most 5 Hz).

The camera buttons put every client's camera in free orbit, behind the car (chase) or at
the driver's eye looking along the heading, so the page can serve as the participant's
screen for a person on a real wheel; the driver's view hides the guidance overlays and the
trail, and nothing in the page names the condition.
"""

from __future__ import annotations

import logging
import math
import secrets
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from backend.viewer import scene
from backend.viewer.access import Tokens, lab_secret
from backend.viewer.display import SCREENS, DisplayPose, DisplayServer, Screen
from backend.viewer.gate import ViewGate
from backend.viewer.live import LiveFeed
from backend.viewer.palette import DAY
from backend.viewer.replay import REPLAY_SPEEDS, Replay, load_replay, replay_road
from controller.guidance import DEFAULT_VEHICLE_WIDTH, TLC_PARAMS, TlcGuidanceParams

log = logging.getLogger(__name__)

CAMERA_MODES = ("free", "chase", "driver")
"""Camera modes of the view; the GUI buttons are their capitalised names."""

LEFT_PATH = (255, 140, 0)
RIGHT_PATH = (0, 170, 255)
TRAIL = (190, 90, 255)

GEOMETRY_PERIOD = 0.2
"""Shortest time between two geometry updates of one path or the trail [s]."""
GEOMETRY_TOLERANCE = 0.03
"""Path points that moved less than this [m] (in the vehicle frame) are not resent."""


@dataclass(frozen=True)
class ViewerOptions:
    """How to run one 3D view."""

    host: str = "127.0.0.1"
    """Bind address; loopback by default."""
    port: int = 8080
    """HTTP/websocket port (the token gate, :mod:`backend.viewer.gate`); 0 picks a free one
    (see :attr:`ViewerServer.url`)."""
    rig: str = "rig1"
    """Rig whose telemetry the live view follows."""
    replay: Path | None = None
    """A telemetry file to replay instead of following the rig."""
    road: str = "oudshoorn2018"
    """Road drawn until a trial command (or the replay file's metadata) names another."""
    lane_width: float = 3.0
    """Lane width drawn before the first sample arrives [m]."""
    rate_hz: float = 30.0
    """Scene update rate [Hz]."""
    camera: str = "chase"
    """Starting camera mode, one of :data:`CAMERA_MODES`."""
    vehicle_width: float = DEFAULT_VEHICLE_WIDTH
    """Front track used for the TLC of the uncertainty paths [m]."""
    tlc_params: TlcGuidanceParams = TLC_PARAMS
    """Parameters of TLC-based guidance (λ of the uncertainty paths)."""
    path_horizon: float = 5.0
    """Longest time drawn along an uncertainty path [s]."""
    zenoh: Any = None
    """``backend.core.config.ZenohSettings`` of the live view; None = the defaults."""
    display_port: int | None = 0
    """Port of the participant screens (:mod:`backend.viewer.display`); 0 (default here;
    the lab's settings say 8081) picks a free one, None serves none."""
    display_rate_hz: float = 60.0
    """Pose rate of the participant screens [Hz] (the display's refresh rate, up to 144)."""
    screens: tuple[Screen, ...] = SCREENS
    """The participant screens: name, yaw offset and horizontal field of view of each."""
    light: str = "day"
    """Light of the participant screens at start: "day" or "dusk"."""
    secret: str | None = None
    """Secret of the view and control tokens (:mod:`backend.viewer.access`); None makes a
    random one (only this process then knows the tokens)."""

    def __post_init__(self) -> None:
        if self.camera not in CAMERA_MODES:
            raise ValueError(f"camera must be one of {CAMERA_MODES}, got {self.camera!r}")
        if not 1.0 <= self.rate_hz <= 120.0:
            raise ValueError(f"rate_hz must be within 1-120 Hz, got {self.rate_hz}")
        if not 0 <= int(self.port) <= 65535:
            raise ValueError(f"port must be within 0-65535, got {self.port}")
        if not self.lane_width > 0.0:
            raise ValueError(f"lane_width must be > 0 m, got {self.lane_width}")


@dataclass
class _Stats:
    frames_drawn: int = 0
    update_seconds: list[float] = field(default_factory=list)


class ViewerServer:
    """One running 3D view; build with :func:`start_viewer` and end with :meth:`stop`."""

    def __init__(self, options: ViewerOptions) -> None:
        import viser

        from controller.road import load_road

        self.options = options
        self._stop = threading.Event()
        self._stats = _Stats()
        self._camera_mode = options.camera
        self._camera_dirty = True
        self._frame: scene.SceneFrame | None = None
        self._last_readout = 0.0
        self._readout_frame: scene.SceneFrame | None = None
        self._pending: dict[str, tuple[np.ndarray, str]] = {}
        self._sent: dict[str, tuple[np.ndarray, str, float]] = {}
        self._replay: Replay | None = None
        self._live: LiveFeed | None = None
        self._unwatched_row: dict[str, Any] | None = None
        """Live: the newest row taken while no client was connected (drawn when one is)."""

        if options.replay is not None:
            self._replay = load_replay(Path(options.replay))
            self.road = replay_road(self._replay, options.road)
            lane_width = float(self._replay.columns["lane_width"][0])
            self._trail = scene.Trail()
        else:
            self.road = load_road(options.road)
            lane_width = options.lane_width
            self._live = LiveFeed(options.zenoh, options.rig, self.road, lane_width)
            self._trail = self._live.trail
        self.lane_width = lane_width
        """Lane width drawn [m]; ``road`` is the road drawn."""

        # One secret for the screens and the gate (a view started without one makes its own).
        secret = options.secret or secrets.token_urlsafe(32)
        self.tokens = Tokens.from_secret(secret)
        self.display: DisplayServer | None = None
        if options.display_port is not None:
            self.display = DisplayServer(
                self.road,
                lane_width,
                host=options.host,
                port=int(options.display_port),
                rate_hz=options.display_rate_hz,
                screens=options.screens,
                secret=secret,
                light=options.light,
            )
        # viser on a loopback port of its own; the public port is the token gate's.
        self.gate: ViewGate | None = None
        try:
            self.viser = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
            self.gate = ViewGate(
                self.tokens.is_experimenter_view,
                self.viser.get_port(),
                host=options.host,
                port=int(options.port),
            )
        except BaseException:
            if getattr(self, "viser", None) is not None:
                self.viser.stop()
            if self.display is not None:
                self.display.stop()
            raise
        try:
            self.viser.gui.configure_theme(
                control_width="medium", show_share_button=False, brand_color=(40, 90, 160)
            )
            self._build_environment()
            self._build_road()
            self._build_vehicle()
            self._build_gui()
            self.viser.on_client_connect(self._on_client_connect)
            if self._replay is not None:
                self._draw(self._scene_frame(self._replay.row(0)))
            else:
                self._live.open()
                if self.display is not None:
                    self.display.follow_states(self._live.state_receiver())
        except BaseException:
            self.viser.stop()  # never leave a half-built server listening
            self.gate.stop()
            if self.display is not None:
                self.display.stop()
            if self._live is not None:
                self._live.close()
            raise
        self._thread = threading.Thread(target=self._run, name="steerlab-viewer", daemon=True)
        self._thread.start()

    # -- public ----------------------------------------------------------------------------

    @property
    def mode(self) -> str:
        """Either "live" or "replay"."""
        return "replay" if self._replay is not None else "live"

    @property
    def port(self) -> int:
        """The view's public port (the token gate's; viser itself listens on loopback)."""
        return self.gate.port

    @property
    def url(self) -> str:
        """Where a browser opens the view, with its token, e.g.
        ``http://127.0.0.1:8080/?token=…``."""
        host = self.options.host
        if host in ("0.0.0.0", "::", ""):
            host = "127.0.0.1"
        host = f"[{host}]" if ":" in host else host
        return f"http://{host}:{self.port}/?token={self.tokens.experimenter_view}"

    @property
    def frame(self) -> scene.SceneFrame | None:
        """The scene frame drawn last (None before the first sample)."""
        return self._frame

    @property
    def camera_mode(self) -> str:
        return self._camera_mode

    @property
    def stats(self) -> dict[str, float]:
        """Frames drawn, samples received, and the mean/max cost of one redraw [s]."""
        costs = self._stats.update_seconds[-1000:]
        return {
            "frames_drawn": self._stats.frames_drawn,
            "samples_received": self._live.samples_received if self._live else 0,
            "update_mean_s": float(np.mean(costs)) if costs else math.nan,
            "update_max_s": float(np.max(costs)) if costs else math.nan,
        }

    def set_camera_mode(self, mode: str) -> None:
        """Put every client's camera in ``mode`` ("free", "chase" or "driver")."""
        if mode not in CAMERA_MODES:
            raise ValueError(f"camera mode must be one of {CAMERA_MODES}, got {mode!r}")
        self._camera_mode = mode
        self._camera_dirty = True
        overlays = mode != "driver"
        self._guidance_toggle.value = overlays
        self._trail_toggle.value = overlays
        self._apply_visibility()
        # The participant's screen: fold the control panel away (a click brings it back).
        if overlays:
            self.viser.gui.main_panel.expand()
        else:
            self.viser.gui.main_panel.minimize()

    def seek(self, time_s: float) -> None:
        """Replay: jump to trial time ``time_s`` [s] (clipped to the recording)."""
        replay = self._require_replay()
        replay.seek(time_s)
        self._time_slider.value = round(replay.time, 2)

    def play(self, speed: float | None = None) -> None:
        """Replay: start playing (optionally at ``speed`` × real time)."""
        if speed is not None:
            self.set_speed(speed)
        self._require_replay().play()
        self._play_button.label = "Pause"

    def pause(self) -> None:
        self._require_replay().pause()
        self._play_button.label = "Play"

    def set_speed(self, speed: float) -> None:
        """Replay speed, 0.25×–8×."""
        self._require_replay().set_speed(speed)
        label = _speed_label(float(speed))
        if label in self._speed.options and self._speed.value != label:
            self._speed.value = label

    @property
    def replay_time(self) -> float:
        return self._require_replay().time

    @property
    def playing(self) -> bool:
        return self._require_replay().playing

    def handle(self, name: str):
        """The viser scene handle at ``name`` (e.g. "/vehicle/body"), or None."""
        return self.viser.scene.get_handle_by_name(name)

    def stop(self) -> None:
        """Stop the timer, leave zenoh and close the server (idempotent)."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join(timeout=5.0)
        if self.display is not None:
            self.display.stop()  # before zenoh goes: its pump reads the state subscriber
        if self._live is not None:
            self._live.close()
        self.gate.stop()
        self.viser.stop()

    def __enter__(self) -> ViewerServer:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    # -- static scene ----------------------------------------------------------------------

    def _build_environment(self) -> None:
        sc = self.viser.scene
        sc.set_up_direction("+z")
        rows = np.linspace(0.0, 1.0, 128)[:, None, None]
        top, horizon = np.array(DAY.sky_top), np.array(DAY.sky_horizon)
        sky = (top + (horizon - top) * rows**0.8) * np.ones((1, 4, 1))
        sc.set_background_image(sky.astype(np.uint8), format="png")
        sc.configure_fog(near=DAY.fog_near, far=DAY.fog_far, color=DAY.sky_horizon)
        sc.world_axes.visible = False
        start = scene.chase_camera(
            *self.road.pose(0.0, 0.0), distance=30.0, height=12.0, look_ahead=60.0
        )
        self.viser.initial_camera.position = start.position
        self.viser.initial_camera.look_at = start.look_at
        self.viser.initial_camera.near = 0.1
        self.viser.initial_camera.far = 6000.0

    def _build_road(self) -> None:
        if self.display is not None:
            self.display.set_scene(self.road, self.lane_width)
        sc = self.viser.scene

        def mesh(name: str, vertices, faces, color, **options) -> None:
            """A mesh of the road scene (it casts and takes no shadows)."""
            sc.add_mesh_simple(
                name,
                vertices,
                faces,
                color=color,
                cast_shadow=False,
                receive_shadow=False,
                **options,
            )

        mesh("/ground", *scene.ground_plane(self.road), DAY.grass)
        half = 0.5 * self.lane_width
        mesh("/road/surface", *scene.road_surface(self.road, self.lane_width), DAY.asphalt)
        for name, offset in (("left_edge", half), ("right_edge", -half)):
            mesh(f"/road/{name}", *scene.lane_marking(self.road, offset), DAY.paint)
        vertices, faces, _ = scene.delineator_posts(self.road, self.lane_width)
        mesh("/road/posts", vertices, faces, DAY.posts, flat_shading=True)

    def _build_vehicle(self) -> None:
        sc = self.viser.scene
        geometry = scene.VEHICLE
        self._body = sc.add_frame("/vehicle/body", show_axes=False)
        self._car = sc.add_frame("/vehicle/body/car", show_axes=False)
        sc.add_box(
            "/vehicle/body/car/lower",
            color=(176, 28, 36),
            dimensions=(geometry.length, geometry.width, geometry.body_height),
            position=geometry.body_centre,
            cast_shadow=False,
        )
        sc.add_box(
            "/vehicle/body/car/cabin",
            color=(40, 52, 70),
            dimensions=(geometry.cabin_length, geometry.width - 0.2, geometry.cabin_height),
            position=geometry.cabin_centre,
            cast_shadow=False,
        )
        wheelbase = 2.9
        quarter_turn = (math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0)
        for name, x in (("front", 0.0), ("rear", -wheelbase)):
            for side, y in (
                ("left", 0.5 * geometry.width - 0.08),
                ("right", -0.5 * geometry.width + 0.08),
            ):
                sc.add_cylinder(
                    f"/vehicle/body/car/wheel_{name}_{side}",
                    radius=0.33,
                    height=0.24,
                    color=(24, 24, 24),
                    wxyz=quarter_turn,
                    position=(x, y, 0.33),
                    cast_shadow=False,
                )
        self._trail_handle = sc.add_line_segments(
            "/vehicle/trail", np.zeros((0, 2, 3)), TRAIL, thickness=0.1
        )
        self._guidance = sc.add_frame("/guidance", show_axes=False)
        self._left_path = sc.add_line_segments(
            "/guidance/left_path", np.zeros((0, 2, 3)), LEFT_PATH, thickness=0.2
        )
        self._right_path = sc.add_line_segments(
            "/guidance/right_path", np.zeros((0, 2, 3)), RIGHT_PATH, thickness=0.2
        )
        # Anchored away from each other: the two ends are often only metres apart.
        self._left_label = sc.add_label(
            "/guidance/left_label", "", anchor="bottom-right", font_screen_scale=1.1
        )
        self._right_label = sc.add_label(
            "/guidance/right_label", "", anchor="bottom-left", font_screen_scale=1.1
        )
        self._path_nodes = {
            "left": (self._left_path, self._left_label),
            "right": (self._right_path, self._right_label),
        }

    def _build_gui(self) -> None:
        gui = self.viser.gui
        if self._replay is not None:
            source = self._replay.path.name if self._replay.path else "telemetry"
            gui.add_markdown(f"**steerlab** · replay of `{source}`")
        else:
            gui.add_markdown(f"**steerlab** · live view of rig `{self.options.rig}`")
        camera = gui.add_button_group("Camera", [m.capitalize() for m in CAMERA_MODES])
        camera.on_click(lambda event: self.set_camera_mode(event.target.value.lower()))
        self._guidance_toggle = gui.add_checkbox("Guidance paths", self._camera_mode != "driver")
        self._trail_toggle = gui.add_checkbox("Trail", self._camera_mode != "driver")
        self._guidance_toggle.on_update(lambda _: self._apply_visibility())
        self._trail_toggle.on_update(lambda _: self._apply_visibility())
        self._readout = gui.add_markdown("waiting for telemetry…")
        if self._replay is not None:
            replay = self._replay
            with gui.add_folder("Replay"):
                self._time_slider = gui.add_slider(
                    "Time [s]",
                    min=round(replay.start, 2),
                    max=round(replay.end, 2),
                    step=0.01,
                    initial_value=round(replay.start, 2),
                )
                self._play_button = gui.add_button("Play", icon=None)
                self._speed = gui.add_dropdown(
                    "Speed", [_speed_label(s) for s in REPLAY_SPEEDS], initial_value="1×"
                )

            @self._time_slider.on_update
            def _(event) -> None:
                if event.client is not None:  # a person dragged it (not our own playback)
                    self.seek(float(self._time_slider.value))

            @self._play_button.on_click
            def _(_) -> None:
                if self._replay.playing:
                    self.pause()
                else:
                    self.play()

            @self._speed.on_update
            def _(_) -> None:
                self.set_speed(float(self._speed.value.rstrip("×")))

        self.set_camera_mode(self._camera_mode)

    def _apply_visibility(self) -> None:
        show_guidance = bool(self._guidance_toggle.value)
        for handle in (self._left_path, self._right_path, self._left_label, self._right_label):
            handle.visible = show_guidance
        self._trail_handle.visible = bool(self._trail_toggle.value)
        # From the driver's eye the body would hide the road just ahead (no bonnet is drawn,
        # as on the paper's projection screens).
        self._car.visible = self._camera_mode != "driver"

    def _on_client_connect(self, client) -> None:
        self._camera_dirty = True

    # -- the timer -------------------------------------------------------------------------

    def _run(self) -> None:
        period = 1.0 / self.options.rate_hz
        next_tick = time.monotonic()
        last = next_tick
        while not self._stop.is_set():
            now = time.monotonic()
            elapsed, last = now - last, now
            try:
                self._tick(elapsed)
            except Exception:  # keep the view alive; one bad frame must not end it
                log.exception("viewer update failed")
            next_tick += period
            delay = next_tick - time.monotonic()
            if delay < 0.0:
                next_tick = time.monotonic()  # fell behind: skip, never queue up frames
                delay = 0.0
            self._stop.wait(delay)

    def _tick(self, elapsed: float) -> None:
        if self._replay is not None:
            was_playing = self._replay.playing
            row = self._replay.next_row(elapsed, self._trail)
            if self._replay.playing:
                self._time_slider.value = round(self._replay.time, 2)
            elif was_playing:  # it stopped at the end by itself
                self._time_slider.value = round(self._replay.time, 2)
                self._play_button.label = "Play"
        else:
            row = self._live.next_row(time.monotonic())
            live = self._live
            if live.road is not self.road or abs(live.lane_width - self.lane_width) > 1e-9:
                self.road, self.lane_width = live.road, live.lane_width  # a trial started
                self._build_road()
            if not self.viser.get_clients():
                # Nobody watches: follow the rig (road, lane width, trail; the participant
                # screens get the road from here) but build and send no frame. A client that
                # connects gets the newest row drawn at its first tick.
                self._unwatched_row = row or self._unwatched_row
                return
            if row is None:
                row = self._unwatched_row
            self._unwatched_row = None
        frame = None
        if row is not None:
            try:
                frame = self._scene_frame(row)
            except ValueError as error:
                log.warning("ignoring a %s row: %s", self.mode, error)
        if frame is not None:
            started = time.perf_counter()
            self._draw(frame)
            self._stats.update_seconds.append(time.perf_counter() - started)
            del self._stats.update_seconds[:-2000]
        elif self._frame is not None:
            if self._readout_frame is not self._frame:
                self._readout.content = scene.readout_markdown(self._frame, self.road.length)
                self._readout_frame = self._frame
            # Following cameras are re-asserted every tick: the setters only send what
            # differs from the client's last report, and a client that was still loading
            # when we first placed its camera gets placed again.
            if self._camera_dirty or self._camera_mode != "free":
                self._update_cameras(self._frame)
        if self._pending:
            with self.viser.atomic():
                self._flush_geometry(time.monotonic())

    def _scene_frame(self, row) -> scene.SceneFrame:
        options = self.options
        return scene.scene_frame(
            row, options.vehicle_width, options.tlc_params, options.path_horizon
        )

    # -- drawing ---------------------------------------------------------------------------

    def _draw(self, frame: scene.SceneFrame) -> None:
        if abs(frame.lane_width - self.lane_width) > 1e-9:
            self.lane_width = frame.lane_width
            self._build_road()
        wxyz, position = scene.wxyz_position(frame.T_world_vehicle)
        now = time.monotonic()
        with self.viser.atomic():
            # Moving the car and its paths is a transform update only (cheap for every
            # browser); the paths' shape lives in the vehicle frame and is resent only when
            # it changes (see _flush_geometry), as rebuilding line geometry at 30 Hz starves
            # a software-rendered page.
            for node in (self._body, self._guidance):
                node.wxyz = wxyz
                node.position = position
            T_vehicle_world = np.linalg.inv(frame.T_world_vehicle)
            for path in (frame.left_path, frame.right_path):
                local = scene.transform_points(T_vehicle_world, path.wheel)
                self._pending[path.side] = (local, path.label)
            head = np.array([[frame.x, frame.y, 0.05]])  # the trail ends at the car
            self._pending["trail"] = (np.vstack([self._trail.points(z=0.05), head]), "")
            self._flush_geometry(now)
            if now - self._last_readout >= 0.2:
                self._readout.content = scene.readout_markdown(frame, self.road.length)
                self._last_readout = now
                self._readout_frame = frame
        self._frame = frame
        self._stats.frames_drawn += 1
        if self._replay is not None and self.display is not None:
            # A replay runs at its own speed and may pause: the screens show each replayed
            # pose as it is, without extrapolating (speed and yaw rate 0).
            self.display.offer_pose(
                DisplayPose(
                    seq=self._stats.frames_drawn,
                    t=frame.t,
                    x=frame.x,
                    y=frame.y,
                    yaw=frame.yaw,
                    speed=0.0,
                    yaw_rate=0.0,
                )
            )
        self._update_cameras(frame)

    def _flush_geometry(self, now: float) -> None:
        """Send pending path and trail geometry that changed, at most every GEOMETRY_PERIOD."""
        for key, (points, text) in list(self._pending.items()):
            sent_points, sent_text, sent_at = self._sent.get(key, (None, None, -math.inf))
            if now - sent_at < GEOMETRY_PERIOD:
                continue
            del self._pending[key]
            same_shape = sent_points is not None and sent_points.shape == points.shape
            if (
                same_shape
                and text == sent_text
                and float(np.abs(sent_points - points).max(initial=0.0)) < GEOMETRY_TOLERANCE
            ):
                continue
            segments = scene.polyline_segments(points).astype(np.float32)
            if key == "trail":
                self._trail_handle.points = segments
            else:
                line, label = self._path_nodes[key]
                line.points = segments
                label.position = points[-1] + np.array([0.0, 0.0, 0.6])
                label.text = text
            self._sent[key] = (points, text, now)

    def _update_cameras(self, frame: scene.SceneFrame) -> None:
        mode = self._camera_mode
        dirty, self._camera_dirty = self._camera_dirty, False
        if mode == "free":
            if dirty:
                for client in self.viser.get_clients().values():
                    client.camera.fov = math.radians(55.0)
            return
        if mode == "driver":
            pose = scene.driver_camera(frame.x, frame.y, frame.yaw)
        else:
            pose = scene.chase_camera(frame.x, frame.y, frame.yaw)
        for client in self.viser.get_clients().values():
            with client.atomic():
                client.camera.up_direction = pose.up
                client.camera.position = pose.position
                client.camera.look_at = pose.look_at
                client.camera.fov = pose.fov
                client.camera.near = 0.05 if mode == "driver" else 0.1

    def _require_replay(self) -> Replay:
        if self._replay is None:
            raise ValueError("this view is live; replay controls need a telemetry file")
        return self._replay


def _speed_label(speed: float) -> str:
    return f"{speed:g}×"


def options_from(settings_or_args) -> ViewerOptions:
    """:class:`ViewerOptions` from a ``Settings``, an argparse namespace, a mapping or itself.

    ``Settings`` contributes ``viewer.host/port/road/rate_hz/camera``, ``rig`` and
    ``zenoh``; a namespace or mapping may give ``host, port, rig, replay, road,
    lane_width, rate_hz, camera, zenoh``; missing or None entries keep the defaults.
    """
    if isinstance(settings_or_args, ViewerOptions):
        return settings_or_args
    viewer = getattr(settings_or_args, "viewer", None)
    if viewer is not None and hasattr(settings_or_args, "zenoh"):
        return ViewerOptions(
            host=viewer.host,
            port=viewer.port,
            rig=settings_or_args.rig,
            road=viewer.road,
            rate_hz=float(viewer.rate_hz),
            camera=viewer.camera,
            zenoh=settings_or_args.zenoh,
            display_port=viewer.display_port,
            display_rate_hz=float(viewer.display_rate_hz),
            screens=tuple(Screen(**s.model_dump()) for s in viewer.screens),
            light=viewer.light,
            secret=lab_secret(settings_or_args),
        )
    if isinstance(settings_or_args, dict):
        values = dict(settings_or_args)
    else:
        values = dict(vars(settings_or_args))
    known = {f for f in ViewerOptions.__dataclass_fields__}
    update = {k: v for k, v in values.items() if k in known and v is not None}
    if "replay" in update:
        update["replay"] = Path(update["replay"])
    return replace(ViewerOptions(), **update)


def start_viewer(settings_or_args) -> ViewerServer:
    """Start a 3D view (live, or replay when ``replay`` is set); returns the running server.

    ``settings_or_args``: ``backend.core.config.Settings``, an argparse namespace of
    ``steerlab view``, a mapping, or :class:`ViewerOptions`. Stop it with ``.stop()``;
    ``.url`` is the page to open or embed.
    """
    return ViewerServer(options_from(settings_or_args))
