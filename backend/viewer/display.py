"""The participant's screens: the driver's view of the road at the display's rate, nothing else.

The viewer process serves them on their own port (``display_port``, 8081 by default), apart
from the experimenter's viser view, because viser cannot give a driving display: its page
always carries its own chrome (connection state, notifications, the control panel's dock)
and orbit controls that anyone at the page can use, it moves the camera only when a
message arrives (no motion between updates) and its camera messages share one windowed
queue with the experimenter's GUI and geometry.

- ``GET /display?screen=left|centre|right&token=T``: one full-window canvas
  (``frontend/templates/display.html`` and the :data:`SCRIPTS`) with no controls; input on
  the page changes nothing. A worker of the page draws on the canvas's OffscreenCanvas and
  holds the socket, so that the page's main thread never delays a pose. It draws with
  WebGL2 where WebGL runs on a GPU and with a 2D canvas where it runs in software (no GPU:
  Chromium then composites in software, reads every WebGL frame back and makes the
  drawing thread wait for it; a 2D canvas needs no read-back); ``renderer=2d|webgl``
  overrides that. ``screens=left,centre,right`` instead draws those screens side by side
  on one canvas (a viewport each, left to right in that order): one page and one context
  for a PC that drives several projectors as one desktop.
- ``GET /display/scene?token=T``: the static geometry (the ground; the road, its markings
  and posts in chunks of about :data:`CHUNK_LENGTH` m, of which a page draws only those in
  its view and fog; each flat layer of a chunk also as its outline polygon, which the 2D
  canvas fills) and the light, as JSON; a page fetches it once, and again only when the
  road, the lane width or the light changes.
- ``WS /display/ws?token=T&screen=S`` (or ``&screens=A,B,C``): the yaw offset and field of
  view of the page's screens, what the screens show, and then the newest pose
  :data:`SENDS_PER_FRAME` times per frame of the display's rate ``rate_hz`` (60 Hz by
  default, up to 144). The pose is the latest ``vehicle/state`` (1 kHz) put on the drawn
  road; a pump of its own sends it, independent of the viser view's timer, and each page
  keeps only the newest (a slow page never holds up the others); a page acknowledges each
  pose ("ack") and gets at most :data:`POSES_IN_FLIGHT` unacknowledged, so a page that draws
  slowly is sent the newest pose when it can take one instead of a backlog. Shortly before
  each of its frames (``FRESH_LEAD_MS`` in the page's script) a page also asks for the newest
  state ("fresh"), which is sent at once: its frame then draws a state about a millisecond
  old at the request rather than one from the last tick of the pump. The page
  extrapolates the pose along the car's current arc to the time of each animation frame, so
  motion stays smooth when an update is late. Each pose carries when the viewer took the
  state and when it handed the pose to the socket, for the latency benchmark's split.
- ``GET|PUT /display/control`` with ``Authorization: Bearer <control token>``: what the
  screens show (``road`` or ``blank``) and the light (``day`` or ``dusk``). Only the
  experimenter console knows that token (through the backend's ``/api/display``); the
  participant pages hold only the view token, which lets them watch, never steer.

Tokens come from one secret (:mod:`backend.viewer.access`).
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import json
import logging
import math
import threading
import time
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from backend.viewer import access, scene
from backend.viewer.palette import DAY, LIGHTS, Palette, palette
from frontend import STATIC_DIR, TEMPLATES_DIR

log = logging.getLogger(__name__)

SHOWS = ("road", "blank")
"""What the participant screens can show: the driver's view, or nothing (a dark screen)."""

MAX_RATE_HZ = 144.0
"""Fastest display rate offered [Hz]."""

SENDS_PER_FRAME = 2
"""Poses sent to the screens per frame of the display's rate (ours): the pump's clock and
a browser's frame clock are never in phase, so at one pose per frame some frames would get
two and the next none (a pose skipped, a frame with no new one); at two, every frame has a
pose at most half a frame old."""


SCRIPTS = ("display", "display_worker", "display_view", "display_2d", "display_webgl")
"""The page's scripts (``frontend/static/js/NAME.js``): the page, the worker that draws it
off the page's main thread, the drawing itself (run by the worker, or by the page in a
browser without OffscreenCanvas) and its two renderers, a 2D canvas and WebGL2."""


@dataclass(frozen=True)
class Screen:
    """One participant screen (projector or monitor) of a wrap-around display."""

    name: str
    yaw_offset_deg: float = 0.0
    """Direction of the screen's centre from straight ahead [deg], + left."""
    fov_deg: float = 60.0
    """Horizontal field of view of the screen [deg]; the vertical one follows the window's
    shape."""

    def __post_init__(self) -> None:
        if not self.name or not self.name.isidentifier():
            raise ValueError(f"a screen needs a plain name, got {self.name!r}")
        if not -180.0 <= self.yaw_offset_deg <= 180.0:
            raise ValueError(f"yaw_offset_deg must be within ±180, got {self.yaw_offset_deg}")
        if not 1.0 <= self.fov_deg <= 170.0:
            raise ValueError(f"fov_deg must be within 1-170, got {self.fov_deg}")


SCREENS = (Screen("left", 60.0, 60.0), Screen("centre", 0.0, 60.0), Screen("right", -60.0, 60.0))
"""The paper's three projectors: 3 × 60° = 180° horizontally around the driver's eye."""


@dataclass(frozen=True)
class DisplayPose:
    """The car's world pose at one state, as the screens need it."""

    seq: int
    """Sequence number of the vehicle state [-]."""
    t: float
    """Trial time of the state [s]."""
    x: float
    """World x of the front-axle centre [m]."""
    y: float
    """World y of the front-axle centre [m]."""
    yaw: float
    """Body heading [rad]."""
    speed: float
    """Forward speed [m/s]."""
    yaw_rate: float
    """Yaw rate [rad/s], + left."""
    received: float | None = None
    """When the viewer's pump took the state from its subscriber [s], on
    ``time.monotonic()`` (CLOCK_MONOTONIC, the clock every process of the machine shares and
    no clock adjustment steps); None in replay. For the latency benchmark's split of the
    delay."""

    def message(self) -> str:
        return json.dumps({"type": "pose", **asdict(self)}, allow_nan=False)


def pose_from_state(state, road) -> DisplayPose | None:
    """The world pose of a lane-relative ``VehicleState`` on ``road``; None when the state
    holds values that cannot be drawn (NaN, inf)."""
    values = (state.s, state.lateral_offset, state.heading_error, state.speed, state.yaw_rate)
    if not all(map(math.isfinite, values)):
        return None
    x, y, heading = road.pose(state.s, state.lateral_offset)
    return DisplayPose(
        seq=int(state.seq),
        t=float(state.t),
        x=float(x),
        y=float(y),
        yaw=float(heading) + float(state.heading_error),
        speed=float(state.speed),
        yaw_rate=float(state.yaw_rate),
    )


CHUNK_LENGTH = 100.0
"""Length of road in one drawn chunk [m]: the page draws only the chunks it can see."""


def _chunk(vertices, layers, outlines, posts) -> dict[str, Any]:
    """One chunk as JSON-ready data: ``layers`` are face arrays indexing ``vertices``,
    ``outlines`` index arrays of the flat layers' outline polygons, ``posts`` one index
    array of corners per post."""
    used = np.unique(np.concatenate([f.ravel() for f in layers]))
    local = np.full(int(used.max()) + 1, -1, dtype=np.int64)
    local[used] = np.arange(used.size)
    points = np.round(np.asarray(vertices, dtype=float)[used], 3)
    centre = np.round(0.5 * (points[:, :2].min(axis=0) + points[:, :2].max(axis=0)), 3)
    radius = float(np.sqrt(((points[:, :2] - centre) ** 2).sum(axis=1)).max())
    return {
        "centre": centre.tolist(),
        "radius": math.ceil(radius * 1e3) / 1e3,  # whole millimetres, never inside a vertex
        "vertices": points.ravel().tolist(),
        "layers": [local[f].ravel().tolist() for f in layers],
        "outlines": [local[o].tolist() for o in outlines],
        "posts": [local[p].tolist() for p in posts],
    }


def display_scene(
    road, lane_width: float, light: Palette = DAY, chunk_length: float = CHUNK_LENGTH
) -> dict[str, Any]:
    """The static scene of the participant screens as JSON-ready data.

    The ground (a rectangle under the whole road) and the road in chunks of about
    ``chunk_length`` m, each with the bounding circle (x, y, radius) [m] of its vertices, so
    that a page draws only the chunks within its view and its fog. A chunk's vertices are
    flat [x0, y0, z0, x1, …] in metres (world frame, z up) and its ``layers`` are flat
    vertex indices of triangles, counter-clockwise from the visible side, in drawing order
    (names in ``layers`` at the top level): the road surface, the two lane markings, the
    delineator posts standing in it. A chunk's ``outlines`` are the flat layers' outline
    polygons (vertex indices up one side and back down the other, counter-clockwise from
    above) and its ``posts`` each post's corners (a convex solid), for a renderer that fills
    polygons. Also the light's colours, fog and sky.
    """
    half = 0.5 * float(lane_width)
    if not chunk_length > 0.0:
        raise ValueError(f"chunk_length must be > 0 m, got {chunk_length}")
    stations = scene.road_stations(road)
    strips = [
        scene.road_surface(road, lane_width),
        scene.lane_marking(road, half),
        scene.lane_marking(road, -half),
    ]
    post_vertices, post_faces, _ = scene.delineator_posts(road, lane_width)
    post_s = np.arange(0.0, road.length + 1e-9, scene.POST_SPACING)
    post_s = np.concatenate([post_s, post_s])  # both sides, as delineator_posts lays them
    post_faces = post_faces.reshape(post_s.size, -1, 3)

    # Chunk j runs over stations first[j] … first[j + 1] (they share their joint station).
    count = max(1, round(float(road.length) / chunk_length))
    first = np.unique(np.searchsorted(stations, np.linspace(0.0, stations[-1], count + 1)))
    first[-1] = stations.size - 1
    chunks = []
    for a, b in itertools.pairwise(first):
        offset, layers, vertices, outlines = 0, [], [], []
        for strip_vertices, strip_faces in strips:
            vertices.append(strip_vertices[2 * a : 2 * b + 2])
            layers.append(strip_faces[2 * a : 2 * b] - 2 * a + offset)
            # A strip's vertices alternate right, left at each station: its outline runs
            # up the right side and back down the left.
            here = np.arange(b - a + 1)
            outlines.append(offset + np.concatenate([2 * here, 2 * here[::-1] + 1]))
            offset += 2 * (b - a + 1)
        last = b == stations.size - 1
        inside = (post_s >= stations[a]) & ((post_s < stations[b]) | last)
        corners = []
        if inside.any():
            posts = post_faces[inside].reshape(-1, 3)
            used = np.unique(posts)
            local = np.searchsorted(used, posts)
            vertices.append(post_vertices[used])
            layers.append(local + offset)
            corners = [np.unique(faces) + offset for faces in local.reshape(inside.sum(), -1)]
        else:
            layers.append(np.zeros((0, 3), dtype=np.int64))
        chunk = _chunk(np.concatenate(vertices), layers, outlines, corners)
        chunk["s"] = [float(stations[a]), float(stations[b])]
        chunks.append(chunk)
    # The ground reaches beyond the fog's end from anywhere on the road: no edge of it shows.
    ground_vertices, ground_faces = scene.ground_plane(road, margin=light.fog_far + 100.0)
    return {
        "road": road.name,
        "lane_width": float(lane_width),
        "light": light.name,
        "sky": {"top": list(light.sky_top), "horizon": list(light.sky_horizon)},
        "fog": {"near": light.fog_near, "far": light.fog_far, "colour": list(light.sky_horizon)},
        "ground": {
            "colour": list(light.grass),
            "vertices": np.round(ground_vertices, 3).ravel().tolist(),
            "faces": ground_faces.ravel().tolist(),
        },
        "layers": [
            {"name": "road_surface", "colour": list(light.asphalt)},
            {"name": "left_edge", "colour": list(light.paint)},
            {"name": "right_edge", "colour": list(light.paint)},
            {"name": "posts", "colour": list(light.posts)},
        ],
        "chunks": chunks,
    }


def _stamped(pose: str) -> str:
    """A pose message with the time it is handed to the socket (``sent``, on
    ``time.monotonic()`` [s]), for the latency benchmark's split of the delay."""
    return f'{pose[:-1]},"sent":{time.monotonic():.6f}}}'


POSES_IN_FLIGHT = 2
"""Poses sent to a page and not yet acknowledged, at most: a page that draws slower than
the display rate gets the newest pose when it is ready for one, never a queue of old ones
(in the socket's buffers they would add seconds of delay)."""


@dataclass(eq=False)
class _Client:
    """One connected page: its screens, the newest pose waiting to be sent, and control
    messages."""

    screens: tuple[Screen, ...]
    wake: asyncio.Event = field(default_factory=asyncio.Event)
    pose: str | None = None
    controls: list[str] = field(default_factory=list)
    credit: int = POSES_IN_FLIGHT
    """Poses that may be sent before the page acknowledges one."""
    fresh: bool = False
    """The page asked for the newest state now (its next frame is due): sent at once,
    whatever the credit."""


@dataclass
class DisplayStats:
    poses_sent: int = 0
    ticks: int = 0
    late_ticks: int = 0
    clients: int = 0


class DisplayServer:
    """The participant screens' server, on its own thread and event loop.

    Feed it with :meth:`follow_states` (live) or :meth:`offer_pose` (replay), and
    :meth:`set_scene` whenever the drawn road changes.
    """

    def __init__(
        self,
        road,
        lane_width: float,
        *,
        host: str = "127.0.0.1",
        port: int = 8081,
        rate_hz: float = 60.0,
        screens: tuple[Screen, ...] = SCREENS,
        secret: str | None = None,
        light: str = "day",
        show: str = "road",
    ) -> None:
        import uvicorn

        if not 1.0 <= float(rate_hz) <= MAX_RATE_HZ:
            raise ValueError(f"display rate must be within 1-{MAX_RATE_HZ:g} Hz, got {rate_hz}")
        names = [s.name for s in screens]
        if not screens or len(set(names)) != len(names):
            raise ValueError(f"screens need distinct names, got {names}")
        palette(light)  # raises on an unknown light
        if show not in SHOWS:
            raise ValueError(f"show must be one of {SHOWS}, got {show!r}")
        self.rate_hz = float(rate_hz)
        self.screens = {s.name: s for s in screens}
        self.default_screen = "centre" if "centre" in self.screens else names[0]
        self.tokens = access.Tokens.from_secret(secret)
        self.host = host
        self._road = road
        self._lane_width = float(lane_width)
        self._light = light
        self._show = show
        self._scene_version = 0
        self._scene_cache: tuple[tuple, bytes] | None = None
        self._scene_lock = threading.Lock()
        self._receiver = None
        self._pose: DisplayPose | None = None
        self._last_pose: str | None = None
        self._clients: set[_Client] = set()
        self._watched: asyncio.Event | None = None
        """Set while a page is connected; the pump waits on it (nobody watches: no work)."""
        self.stats = DisplayStats()
        self._loop: asyncio.AbstractEventLoop | None = None

        config = uvicorn.Config(
            self._app(),
            host=host,
            port=int(port),
            log_level="warning",
            lifespan="on",
            access_log=False,
        )
        self._server = uvicorn.Server(config)
        self._thread = threading.Thread(
            target=self._server.run, name="steerlab-display", daemon=True
        )
        self._thread.start()
        deadline = time.monotonic() + 20.0
        while not self._server.started:
            if not self._thread.is_alive() or time.monotonic() > deadline:
                self._server.should_exit = True
                raise OSError(f"the participant display could not listen on {host}:{port}")
            time.sleep(0.01)

    # -- public ----------------------------------------------------------------------------

    @property
    def port(self) -> int:
        return int(self._server.servers[0].sockets[0].getsockname()[1])

    def url(self, screen: str | None = None) -> str:
        """The page of one screen, with its view token, e.g. for a projector's browser."""
        host = self.host if self.host not in ("0.0.0.0", "::", "") else "127.0.0.1"
        query = f"screen={screen}&" if screen else ""
        return f"http://{host}:{self.port}/display?{query}token={self.tokens.view}"

    @property
    def control_url(self) -> str:
        host = self.host if self.host not in ("0.0.0.0", "::", "") else "127.0.0.1"
        return f"http://{host}:{self.port}/display/control"

    def follow_states(self, receiver) -> None:
        """Live: take the newest ``vehicle/state`` from ``receiver`` at every tick (a zenoh
        subscriber with a ring of one, or anything with ``try_recv() -> sample | None``)."""
        self._receiver = receiver

    def offer_pose(self, pose: DisplayPose) -> None:
        """Replay: the pose to show (the newest wins)."""
        self._pose = pose

    def set_scene(self, road, lane_width: float) -> None:
        """The road and lane width drawn from now on (a new trial); pages refetch the scene."""
        if road is self._road and abs(float(lane_width) - self._lane_width) < 1e-9:
            return
        self._road, self._lane_width = road, float(lane_width)
        self._changed()

    def control(self, show: str | None = None, light: str | None = None) -> dict[str, str]:
        """Set what the screens show and their light; returns the settings in force."""
        if show is not None and show not in SHOWS:
            raise ValueError(f"show must be one of {SHOWS}, got {show!r}")
        if light is not None and light not in LIGHTS:
            raise ValueError(f"light must be one of {LIGHTS}, got {light!r}")
        changed = False
        if show is not None and show != self._show:
            self._show, changed = show, True
        if light is not None and light != self._light:
            self._light, changed = light, True
        if changed:
            self._changed()
        return self.settings

    @property
    def settings(self) -> dict[str, Any]:
        return {
            "show": self._show,
            "light": self._light,
            "rate_hz": self.rate_hz,
            "screens": [asdict(s) for s in self.screens.values()],
        }

    def stop(self) -> None:
        self._server.should_exit = True
        self._thread.join(timeout=10.0)

    def _screens_asked(self, query) -> tuple[Screen, ...] | None:
        """The screens a page draws: ``screens=left,centre,right`` (one canvas, a viewport
        each, left to right in that order) or ``screen=centre`` (one); None when a name is
        unknown or repeated."""
        names = query.get("screens")
        names = names.split(",") if names else [query.get("screen", self.default_screen)]
        if len(set(names)) != len(names) or not set(names) <= set(self.screens):
            return None
        return tuple(self.screens[name] for name in names)

    # -- scene -----------------------------------------------------------------------------

    def _changed(self) -> None:
        self._scene_version += 1
        message = json.dumps({"type": "settings", **self._client_settings()})
        loop = self._loop
        if loop is not None and not loop.is_closed():
            loop.call_soon_threadsafe(self._broadcast_control, message)

    def _client_settings(self) -> dict[str, Any]:
        return {"show": self._show, "light": self._light, "scene_version": self._scene_version}

    def _scene_bytes(self) -> bytes:
        key = (self._road.name, id(self._road), self._lane_width, self._light)
        with self._scene_lock:
            if self._scene_cache is None or self._scene_cache[0] != key:
                data = display_scene(self._road, self._lane_width, palette(self._light))
                self._scene_cache = (key, json.dumps(data, separators=(",", ":")).encode())
            return self._scene_cache[1]

    # -- the pump --------------------------------------------------------------------------

    def _take_pose(self) -> DisplayPose | None:
        from controller.messages import MessageError, VehicleState

        sample = self._receiver.try_recv() if self._receiver is not None else None
        if sample is None:
            pose, self._pose = self._pose, None
            return pose
        received = time.monotonic()
        try:
            vehicle_state = VehicleState.from_bytes(sample.payload.to_bytes())
        except MessageError as error:
            log.warning("display: ignoring vehicle state: %s", error)
            return None
        pose = pose_from_state(vehicle_state, self._road)
        if pose is None:
            return None
        return DisplayPose(**{**asdict(pose), "received": received})

    async def _pump(self) -> None:
        loop = asyncio.get_running_loop()
        period = 1.0 / (self.rate_hz * SENDS_PER_FRAME)
        next_tick = loop.time()
        while True:
            if not self._clients:
                # Nobody watches: take no states (the ring keeps the newest, which a page
                # that connects gets at once) and do not wake up at the tick rate.
                await self._watched.wait()
                next_tick = loop.time()
            next_tick += period
            delay = next_tick - loop.time()
            if delay > 0.0:
                await asyncio.sleep(delay)
            elif delay < -period:
                self.stats.late_ticks += 1
                next_tick = loop.time()  # fell behind: skip, never queue up ticks
            self.stats.ticks += 1
            self._tick()

    def _tick(self) -> None:
        """Take the newest state (if one came since the last tick) to every page."""
        try:
            pose = self._take_pose()
            if pose is None:
                return
            text = self._last_pose = pose.message()
        except Exception:  # keep the screens alive; one bad state must not end them
            log.exception("display pose failed")
            return
        for client in self._clients:
            client.pose = text
            client.wake.set()
        self.stats.poses_sent += 1

    def _broadcast_control(self, message: str) -> None:
        for client in self._clients:
            client.controls.append(message)
            client.wake.set()

    # -- the web app -----------------------------------------------------------------------

    def _app(self):
        from starlette.applications import Starlette
        from starlette.middleware import Middleware
        from starlette.middleware.gzip import GZipMiddleware
        from starlette.responses import FileResponse, JSONResponse, Response
        from starlette.routing import Route, WebSocketRoute
        from starlette.websockets import WebSocket, WebSocketDisconnect

        page_headers = {
            "Cache-Control": "no-store",
            "Referrer-Policy": "no-referrer",
            "X-Content-Type-Options": "nosniff",
            "Content-Security-Policy": (
                "default-src 'none'; script-src 'self'; style-src 'self' 'unsafe-inline'; "
                "connect-src 'self'; base-uri 'none'; form-action 'none'; "
                "frame-ancestors 'none'"
            ),
        }

        def denied() -> Response:
            return JSONResponse({"detail": "a valid view token is needed"}, 403)

        async def page(request) -> Response:
            if not self.tokens.is_view(request.query_params.get("token")):
                return denied()
            if self._screens_asked(request.query_params) is None:
                return JSONResponse(
                    {"detail": f"screens must be among {sorted(self.screens)}, each once"}, 404
                )
            return FileResponse(TEMPLATES_DIR / "display.html", headers=page_headers)

        async def script(request) -> Response:
            if request.path_params["name"] not in SCRIPTS:
                return JSONResponse({"detail": "no such script"}, 404)
            return FileResponse(
                STATIC_DIR / "js" / f"{request.path_params['name']}.js",
                media_type="text/javascript",
                # The worker's own policy is its script's: the page's, so that it may
                # reach nothing the page may not.
                headers={**page_headers, "Cache-Control": "no-cache"},
            )

        async def scene_data(request) -> Response:
            if not self.tokens.is_view(request.query_params.get("token")):
                return denied()
            body = await asyncio.to_thread(self._scene_bytes)
            return Response(
                body, media_type="application/json", headers={"Cache-Control": "no-store"}
            )

        async def control(request) -> Response:
            header = request.headers.get("authorization", "")
            scheme, _, token = header.partition(" ")
            if scheme.lower() != "bearer" or not self.tokens.is_control(token):
                return JSONResponse({"detail": "the control token is needed"}, 401)
            if request.method == "PUT":
                try:
                    body = await request.json()
                    if not isinstance(body, dict) or set(body) - {"show", "light"}:
                        raise ValueError("send a JSON object with show and/or light")
                    self.control(show=body.get("show"), light=body.get("light"))
                except (ValueError, json.JSONDecodeError) as error:
                    return JSONResponse({"detail": str(error)}, 422)
            return JSONResponse(self.settings)

        async def socket(websocket: WebSocket) -> None:
            screens = self._screens_asked(websocket.query_params)
            if not self.tokens.is_view(websocket.query_params.get("token")):
                await websocket.close(code=1008)
                return
            if screens is None:
                await websocket.close(code=1008)
                return
            await websocket.accept()
            client = _Client(screens)
            hello = {
                "type": "hello",
                "screen": asdict(screens[0]),
                "screens": [asdict(s) for s in screens],
                "rate_hz": self.rate_hz,
                "eye": list(scene.VEHICLE.eye),
                **self._client_settings(),
            }
            await websocket.send_text(json.dumps(hello))
            if not self._clients:
                self._tick()  # the pump was idle: the newest state, now
            client.pose = self._last_pose  # a screen that joins shows the car at once
            client.wake.set()
            self._clients.add(client)
            self.stats.clients = len(self._clients)
            self._watched.set()

            async def drain() -> None:
                # The page sends only "ack" for each pose it got (flow control) and
                # "fresh" shortly before each of its frames (the newest state, now);
                # whatever else arrives is dropped: nothing a page sends changes what it
                # shows.
                with contextlib.suppress(WebSocketDisconnect):
                    while True:
                        message = await websocket.receive()
                        if message["type"] == "websocket.disconnect":
                            return
                        text = message.get("text")
                        if text == "ack" and client.credit < POSES_IN_FLIGHT:
                            client.credit += 1
                            client.wake.set()
                        elif text == "fresh":
                            client.fresh = True
                            client.wake.set()

            reader = asyncio.create_task(drain())
            try:
                while not reader.done():
                    wake = asyncio.create_task(client.wake.wait())
                    await asyncio.wait({wake, reader}, return_when=asyncio.FIRST_COMPLETED)
                    wake.cancel()
                    client.wake.clear()
                    controls, client.controls = client.controls, []
                    for message in controls:
                        await websocket.send_text(message)
                    fresh, client.fresh = client.fresh, False
                    if fresh:
                        self._tick()  # a state newer than the last tick's, if one came
                    if client.pose is not None and (client.credit > 0 or fresh):
                        pose, client.pose = client.pose, None
                        client.credit = max(client.credit - 1, 0)
                        await websocket.send_text(_stamped(pose))
            except (WebSocketDisconnect, RuntimeError, OSError):
                pass  # the page went away
            finally:
                reader.cancel()
                self._clients.discard(client)
                self.stats.clients = len(self._clients)
                if not self._clients:
                    self._watched.clear()

        @contextlib.asynccontextmanager
        async def lifespan(app):
            self._loop = asyncio.get_running_loop()
            self._watched = asyncio.Event()
            pump = asyncio.create_task(self._pump())
            try:
                yield
            finally:
                pump.cancel()

        return Starlette(
            routes=[
                Route("/display", page),
                Route("/display/{name}.js", script),
                Route("/display/scene", scene_data),
                Route("/display/control", control, methods=["GET", "PUT"]),
                WebSocketRoute("/display/ws", socket),
            ],
            middleware=[Middleware(GZipMiddleware, minimum_size=2048)],
            lifespan=lifespan,
        )
