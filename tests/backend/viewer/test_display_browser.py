"""The participant screens in Debian's headless Chromium: only the road (drawn in a worker,
or on the page's thread where there is no OffscreenCanvas; with a 2D canvas, as WebGL runs
in software here, and the same picture with WebGL when asked), three yaw-offset views of one
pose, and a camera that follows a scripted state sequence frame by frame.

The scripted states come from another process over real zenoh; the page's own log
(``window.steerlabDisplay``) says which pose each animation frame drew. Screenshots go to
``artifacts/screenshots/display_*.png``.
"""

from __future__ import annotations

import io
import math
import subprocess
import sys
import textwrap
from pathlib import Path

import httpx
import numpy as np
import pytest
from server_harness import free_port, wait_for

from backend.core.config import ZenohSettings
from backend.viewer import ViewerOptions, ViewerServer, scene, start_viewer
from backend.viewer.display import SCREENS
from controller.road import load_road

WIDTH, HEIGHT = 640, 360
SCREENSHOTS = Path(__file__).resolve().parents[3] / "artifacts" / "screenshots"
READY = "() => window.steerlabDisplay && window.steerlabDisplay.ready"
WITHOUT_OFFSCREEN_CANVAS = (
    "delete window.OffscreenCanvas; delete HTMLCanvasElement.prototype.transferControlToOffscreen;"
)
"""Makes a page's browser one without OffscreenCanvas (as some are)."""
CLOCK_GRAIN_MS = 0.2
"""What performance.now() is coarsened to outside a cross-origin-isolated page, and a bit."""

pytestmark = pytest.mark.browser


@pytest.fixture
def browser_context(browser):
    context = browser.new_context(viewport={"width": WIDTH, "height": HEIGHT})
    try:
        yield context
    finally:
        context.close()


def _pixels(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)


def test_participant_page_shows_the_road_and_nothing_else(browser_context, replay_file):
    path, _ = replay_file
    viewer = start_viewer({"replay": path, "port": 0, "display_port": 0})
    try:
        viewer.seek(8.0)
        display = viewer.display
        page = browser_context.new_page()
        page.goto(display.url("centre"))
        page.wait_for_function(READY, timeout=90_000)
        page.wait_for_timeout(500)
        # The whole page is one canvas: no text, no buttons, no badge, no panel.
        body = page.evaluate(
            """() => ({
              text: document.body.innerText.trim(),
              elements: [...document.body.querySelectorAll('*')]
                .filter((e) => e.tagName !== 'SCRIPT').map((e) => e.tagName),
              canvas: [document.querySelector('canvas').clientWidth,
                       document.querySelector('canvas').clientHeight],
            })"""
        )
        assert body["text"] == ""
        assert body["elements"] == ["CANVAS"]
        assert body["canvas"] == [WIDTH, HEIGHT]
        SCREENSHOTS.mkdir(parents=True, exist_ok=True)
        day = _pixels(page.screenshot(path=str(SCREENSHOTS / "display_centre.png")))
        assert day[5, WIDTH // 2][2] > day[5, WIDTH // 2][0] + 40, "expected a blue sky on top"
        road = day[HEIGHT - 6, WIDTH // 2 - 20 : WIDTH // 2 + 20].mean(axis=0)
        assert np.ptp(road) < 20 and 40 < road.mean() < 90, f"expected asphalt, got {road}"
        # Software WebGL here: the page draws with a 2D canvas (no read-back of a WebGL
        # frame). The WebGL renderer, asked for, draws the same picture from the same scene.
        assert page.evaluate("() => window.steerlabDisplay.drawing") == "2d"
        gl_page = browser_context.new_page()
        gl_page.goto(display.url("centre") + "&renderer=webgl")
        gl_page.wait_for_function(READY, timeout=90_000)
        gl_page.wait_for_timeout(500)
        assert gl_page.evaluate("() => window.steerlabDisplay.drawing") == "webgl"
        webgl = _pixels(gl_page.screenshot(path=str(SCREENSHOTS / "display_centre_webgl.png")))
        gl_page.close()
        # Two projections (the GPU pipeline's matrices, the 2D canvas's own on the CPU):
        # they differ only along edges (anti-aliasing, the fog's band).
        assert np.abs(webgl - day).mean() < 2.0
        assert (np.abs(webgl - day).max(axis=2) > 40).mean() < 0.02
        # The lane's two edge lines show on either side below the horizon (and asphalt
        # in the bottom rows, above: the road is drawn up to the eye, clipped behind it).
        lines = np.flatnonzero(day[3 * HEIGHT // 4].min(axis=1) > 180)
        assert lines.size and lines.min() < WIDTH // 2 < lines.max(), "expected both edge lines"
        # It draws in a worker, whose clock is the page's (the latency benchmark relies on it).
        page.wait_for_function("() => window.steerlabDisplay.workerClock !== null")
        thread, (low, high) = page.evaluate(
            "() => [window.steerlabDisplay.thread, window.steerlabDisplay.workerClock]"
        )
        assert thread == "worker"
        assert low <= CLOCK_GRAIN_MS and high >= -CLOCK_GRAIN_MS, (low, high)
        # A browser without OffscreenCanvas draws the same on the page's main thread.
        plain = browser_context.new_page()
        plain.add_init_script(WITHOUT_OFFSCREEN_CANVAS)
        plain.goto(display.url("centre"))
        plain.wait_for_function(READY, timeout=90_000)
        plain.wait_for_timeout(500)
        assert plain.evaluate("() => window.steerlabDisplay.thread") == "main"
        assert np.abs(_pixels(plain.screenshot()) - day).mean() < 2.0
        plain.close()

        # Clicks, keys and drags on the page change nothing it shows.
        before = page.evaluate("() => window.steerlabDisplay.camera")
        page.mouse.move(100, 100)
        page.mouse.down()
        page.mouse.move(400, 200)
        page.mouse.up()
        page.keyboard.press("ArrowLeft")
        page.mouse.wheel(0, 500)
        page.wait_for_timeout(300)
        after = page.evaluate("() => window.steerlabDisplay.camera")
        assert after["eye"] == before["eye"] and after["yaw"] == before["yaw"]

        # Only the control token changes what the screens show: the view token cannot.
        client = httpx.Client(timeout=10.0)
        put = {"json": {"light": "dusk"}}
        assert client.get(display.control_url).status_code == 401
        view_auth = {"Authorization": f"Bearer {display.tokens.view}"}
        assert client.put(display.control_url, headers=view_auth, **put).status_code == 401
        control = {"Authorization": f"Bearer {display.tokens.control}"}
        bad = client.put(display.control_url, headers=control, json={"light": "noon"})
        assert bad.status_code == 422 and "light" in bad.json()["detail"]
        assert display.settings["light"] == "day"
        assert client.put(display.control_url, headers=control, **put).json()["light"] == "dusk"
        page.wait_for_function("() => window.steerlabDisplay.light === 'dusk'", timeout=60_000)
        page.wait_for_timeout(500)
        dusk = _pixels(page.screenshot(path=str(SCREENSHOTS / "display_dusk.png")))
        assert dusk.mean() < 0.4 * day.mean(), "dusk should be far darker than day"
        blank = client.put(display.control_url, headers=control, json={"show": "blank"})
        assert blank.json()["show"] == "blank"
        page.wait_for_function("() => window.steerlabDisplay.camera.show === 'blank'")
        page.wait_for_timeout(300)
        assert _pixels(page.screenshot()).max() < 10, "a blank screen is black"

        # A render scale draws fewer pixels, stretched to the window.
        page.goto(display.url("centre") + "&scale=0.5")
        page.wait_for_function(READY, timeout=90_000)
        size = page.evaluate("() => [document.querySelector('canvas').width, innerWidth]")
        assert size == [WIDTH // 2, WIDTH]

        # Without the view token there is nothing to see.
        base = display.url("centre").split("?")[0]
        assert client.get(base).status_code == 403
        assert client.get(f"{base}?token=wrong").status_code == 403
        assert client.get(base.replace("/display", "/display/scene")).status_code == 403
        assert client.get(f"{base}?screen=rear&token={display.tokens.view}").status_code == 404
        # The page's scripts are served, and nothing else of the static folder.
        worker = client.get(f"{base}/display_worker.js")
        assert worker.status_code == 200  # under the page's policy: it reaches no other origin
        assert "connect-src 'self'" in worker.headers["content-security-policy"]
        assert client.get(f"{base}/display_control.js").status_code == 404
    finally:
        viewer.stop()


def test_three_screens_show_yaw_offset_views_of_one_pose(browser_context, replay_file):
    path, _ = replay_file
    viewer = start_viewer({"replay": path, "port": 0, "display_port": 0})
    try:
        viewer.seek(12.0)
        pages = {}
        for screen in SCREENS:
            page = browser_context.new_page()
            page.goto(viewer.display.url(screen.name))
            pages[screen.name] = page
        for page in pages.values():
            page.wait_for_function(READY, timeout=90_000)
        wait_for(lambda: viewer.frame is not None and viewer.frame.t >= 11.99, 60, what="the seek")
        f = viewer.frame
        images, drawn_by_screen = {}, {}
        for screen in SCREENS:
            page = pages[screen.name]
            page.wait_for_function(
                f"() => Math.abs(window.steerlabDisplay.camera.t - {f.t}) < 1e-9", timeout=30_000
            )
            camera, drawn, chunks = page.evaluate(
                "() => { const r = window.steerlabDisplay; return [r.camera, r.drawn, r.chunks]; }"
            )
            drawn_by_screen[screen.name] = (camera, set(drawn), chunks)
            expected = scene.screen_view(f.x, f.y, f.yaw, math.radians(screen.yaw_offset_deg))
            assert camera["dt"] == 0.0 or camera["pose"]["x"] == pytest.approx(f.x, abs=1e-9)
            np.testing.assert_allclose(camera["eye"], expected.eye, atol=1e-6)
            assert camera["yaw"] == pytest.approx(expected.yaw, abs=1e-9)
            assert camera["pitch"] == pytest.approx(expected.pitch, abs=1e-9)
            SCREENSHOTS.mkdir(parents=True, exist_ok=True)
            shot = SCREENSHOTS / f"display_{screen.name}.png"
            images[screen.name] = _pixels(page.screenshot(path=str(shot)))
        # The centre looks down the road; the side screens see the verge and sky of each side.
        assert np.abs(images["left"] - images["centre"]).mean() > 5
        assert np.abs(images["right"] - images["centre"]).mean() > 5
        for page in pages.values():
            page.close()

        # One page, one canvas, a viewport per screen: the same three views side by side.
        wide = browser_context.browser.new_context(viewport={"width": 3 * WIDTH, "height": HEIGHT})
        try:
            page = wide.new_page()
            names = [s.name for s in SCREENS]
            page.goto(viewer.display.url().replace("?", f"?screens={','.join(names)}&"))
            page.wait_for_function(READY, timeout=90_000)
            page.wait_for_function(
                f"() => Math.abs(window.steerlabDisplay.camera.t - {f.t}) < 1e-9", timeout=30_000
            )
            views, chunks = page.evaluate(
                "() => [window.steerlabDisplay.views, window.steerlabDisplay.chunks]"
            )
            together = _pixels(page.screenshot(path=str(SCREENSHOTS / "display_wide.png")))
            # WebGL's viewports: the same three views.
            wide_url = viewer.display.url().replace("?", f"?screens={','.join(names)}&")
            page.goto(wide_url + "&renderer=webgl")
            page.wait_for_function(READY, timeout=90_000)
            page.wait_for_function(
                f"() => Math.abs(window.steerlabDisplay.camera.t - {f.t}) < 1e-9", timeout=30_000
            )
            assert page.evaluate("() => window.steerlabDisplay.drawing") == "webgl"
            webgl_together = _pixels(page.screenshot())
        finally:
            wide.close()
        assert [view["screen"] for view in views] == names
        wide_drawn = {}
        for index, (screen, view) in enumerate(zip(SCREENS, views, strict=True)):
            camera, drawn, _ = drawn_by_screen[screen.name]
            for name in ("eye", "yaw", "pitch"):
                np.testing.assert_allclose(view[name], camera[name], atol=1e-9)
            assert set(view["drawn"]) == drawn
            wide_drawn[screen.name] = (view, set(view["drawn"]), chunks)
            third = together[:, index * WIDTH : (index + 1) * WIDTH]
            assert np.abs(third - images[screen.name]).mean() < 2.0, f"{screen.name} differs"
            webgl_third = webgl_together[:, index * WIDTH : (index + 1) * WIDTH]
            assert np.abs(webgl_third - third).mean() < 2.0, f"{screen.name} differs in WebGL"
        data = httpx.get(viewer.display.url().replace("/display?", "/display/scene?")).json()
        bad = httpx.get(viewer.display.url().replace("?", "?screens=left,left&"))
        assert bad.status_code == 404
    finally:
        viewer.stop()
    _check_culling(data, drawn_by_screen)
    _check_culling(data, wide_drawn)


def _in_view(points, camera, fov_deg: float, aspect: float, far: float) -> np.ndarray:
    """Which world points (N, 3) a pinhole camera of ``camera`` (the page's eye, yaw and
    pitch) shows within ``far`` [m]: the projection written out anew, not the page's."""
    yaw, pitch = camera["yaw"], camera["pitch"]
    forward = np.array(
        [math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw), math.sin(pitch)]
    )
    right = np.array([math.sin(yaw), -math.cos(yaw), 0.0])
    up = np.cross(right, forward)
    d = np.asarray(points) - np.asarray(camera["eye"])
    depth = d @ forward
    tan_x = math.tan(math.radians(fov_deg) / 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        inside = (np.abs(d @ right / depth) <= tan_x) & (np.abs(d @ up / depth) <= tan_x / aspect)
    return (depth > 0.5) & inside & (np.linalg.norm(d, axis=1) <= far)


def _check_culling(data, drawn_by_screen) -> None:
    """Each screen drew every chunk of road it can see (the road sampled every 0.5 m across
    its whole width, by brute force), nothing beyond the fog, and none behind the driver."""
    road = load_road(data["road"])
    half = 0.5 * data["lane_width"] + 0.6  # the asphalt's edge, as scene.road_surface
    fov = {s.name: s.fov_deg for s in SCREENS}
    far = data["fog"]["far"]
    for name, (camera, drawn, total) in drawn_by_screen.items():
        assert total == len(data["chunks"]) > 3
        must, behind = set(), set()
        for index, chunk in enumerate(data["chunks"]):
            s = np.arange(chunk["s"][0], chunk["s"][1] + 1e-9, 0.5)
            points = [
                np.column_stack([*road.position(s, np.full_like(s, offset)), np.zeros_like(s)])
                for offset in np.linspace(-half, half, 9)
            ]
            points = np.concatenate(points)
            if _in_view(points, camera, fov[name], WIDTH / HEIGHT, far).any():
                must.add(index)
            forward = np.array([math.cos(camera["yaw"]), math.sin(camera["yaw"])])
            if np.all((points[:, :2] - camera["eye"][:2]) @ forward < -1.0):
                behind.add(index)
            nearest = np.linalg.norm(points[:, :2] - camera["eye"][:2], axis=1).min()
            if index in drawn:
                assert nearest <= far + 1.0, f"{name} drew chunk {index}, {nearest:.0f} m away"
        assert must <= drawn, f"{name} left out chunks {sorted(must - drawn)} it can see"
        assert not drawn & behind, f"{name} drew chunks {sorted(drawn & behind)} behind the eye"
        if name == "centre":  # the car is well along the road: the checks bite
            assert must and behind, "expected road ahead and road behind the driver"


SCRIPT = textwrap.dedent(
    """
    import sys, time
    import zenoh
    from backend.core.config import ZenohSettings
    from controller.messages import VehicleState
    from controller.road import load_road
    from controller.zenoh_session import key, make_config

    rig, listen, connect, seconds = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
    road = load_road("test_short")
    settings = ZenohSettings(listen=[listen], connect=[connect])

    def state(seq, t, speed):
        s = 420.0 + 25.0 * min(t, seconds)
        return VehicleState(seq=seq, t=t, s=s, lateral_offset=0.2, heading_error=0.01,
                            speed=speed, yaw_rate=speed * float(road.curvature_at(s)),
                            road_curvature=float(road.curvature_at(s)), lane_width=3.0,
                            steering_wheel_angle=0.0, lateral_velocity=0.0,
                            course_error=0.01)

    with zenoh.open(make_config(settings)) as session:
        states = session.declare_publisher(key(rig, "vehicle/state"))
        time.sleep(1.5)
        started = time.monotonic()
        seq = 0
        while (t := time.monotonic() - started) < seconds:
            states.put(state(seq, t, 25.0).to_bytes())
            seq += 1
            time.sleep(0.002)
        last = state(seq, seconds, 0.0)  # the car stops: nothing left to extrapolate
        for _ in range(300):
            states.put(last.to_bytes())
            time.sleep(0.005)
        print(seq, flush=True)
    """
)


def test_camera_follows_a_scripted_state_sequence_frame_by_frame(browser_context, tmp_path):
    rig = f"displaytest{free_port()}"
    viewer_endpoint = f"tcp/127.0.0.1:{free_port()}"
    script_endpoint = f"tcp/127.0.0.1:{free_port()}"
    viewer = ViewerServer(
        ViewerOptions(
            port=0,
            display_port=0,
            rig=rig,
            road="test_short",
            zenoh=ZenohSettings(listen=[viewer_endpoint], connect=[script_endpoint]),
        )
    )
    try:
        page = browser_context.new_page()
        page.goto(viewer.display.url("centre"))
        page.wait_for_function("() => window.steerlabDisplay.screen !== null", timeout=90_000)
        script = tmp_path / "script.py"
        script.write_text(SCRIPT)
        publisher = subprocess.run(
            [sys.executable, str(script), rig, script_endpoint, viewer_endpoint, "3.0"],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert publisher.returncode == 0, publisher.stderr
        last_seq = int(publisher.stdout.split()[-1])
        page.wait_for_function(
            f"() => (window.steerlabDisplay.camera || {{}}).seq === {last_seq}",
            timeout=30_000,
        )
        page.wait_for_timeout(300)
        log = page.evaluate(
            """() => { const r = window.steerlabDisplay;
                       return {received: r.received, frames: r.frameLog, camera: r.camera}; }"""
        )
    finally:
        viewer.stop()
    received = np.array([row[:2] for row in log["received"]], dtype=float)
    frames = np.array(log["frames"], dtype=float)
    assert len(received) > 20 and len(frames) > 20, "too few poses or frames to judge"
    assert np.all(np.diff(received[:, 0]) >= 0), "poses arrived out of order"
    assert np.all(np.diff(frames[:, 1]) >= 0), "a frame drew an older pose than the one before"
    # Within one frame: the first frame after a pose arrived draws that pose or a newer one.
    first_after = np.searchsorted(frames[:, 0], received[:, 1], side="left")
    inside = first_after < len(frames)
    assert np.all(frames[first_after[inside], 1] >= received[inside, 0])
    # The final state, held still, is where the camera rests, exactly.
    road = load_road("test_short")
    s_final = 420.0 + 25.0 * 3.0
    x, y, heading = road.pose(s_final, 0.2)
    expected = scene.screen_view(float(x), float(y), float(heading) + 0.01)
    camera = log["camera"]
    np.testing.assert_allclose(camera["eye"], expected.eye, atol=1e-6)
    assert camera["yaw"] == pytest.approx(expected.yaw, abs=1e-9)
