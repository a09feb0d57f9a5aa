"""Delay and rate of the participant's screen, from the sim node's state to the browser.

`steerlab sim` and `steerlab controller` drive a trial in real time, `steerlab view` runs as
its own process, and Debian's headless Chromium opens the driver's view. This process
subscribes to `vehicle/state` too and notes when each state arrives (wall clock); the page
notes when it first draws a frame with each pose (performance.timeOrigin + now(), the same
clock). The delay of a pose is the difference. Two views, measured the same way in one run:

1. **viser, driver camera, 30 Hz** (today's view until this benchmark's change; the
   viewer's timer puts the newest state into the camera). An init script records every
   websocket message and every animation frame; this process decodes viser's messages
   (zstd + msgpack), finds the camera positions and matches each to the state it came
   from; a pose counts as applied at the first animation frame after its message arrived.
2. **the participant screen, 60 Hz** (`/display`, :mod:`backend.viewer.display`): the page
   logs the first frame drawn with each pose itself; then three screens at once.

The figures cover the state's path from the sim node's publisher to the page's draw call:
zenoh to the viewer, the viewer's pump, the websocket, the page's next animation frame.
They do not cover the frame reaching the glass: the GPU (here software rendering with
SwiftShader, slower than any GPU), the compositor and the display's own lag (a projector
adds one to several frames, which only a photodiode on the screen can measure). The sim's
states arrive here ~0.1 ms after they are sent (the floor printed below is the jitter of
this process's own subscriber).

Usage: .venv/bin/python benchmarks/bench_display.py [--seconds 15] [--rate 60]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import zenoh

from backend.core.config import ZenohSettings
from backend.viewer import scene
from backend.viewer.access import Tokens
from controller.drive import DriveSpec
from controller.messages import TrialCommand, VehicleState
from controller.road import load_road
from controller.zenoh_session import TRIAL_COMMAND, VEHICLE_STATE, health_key, key, make_config

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    # Three screens are three pages of one browser: keep every page drawing.
    "--disable-background-timer-throttling",
    "--disable-renderer-backgrounding",
    "--disable-backgrounding-occluded-windows",
]
VIEWPORT = {"width": 1024, "height": 576}
RIG = "benchdisplay"
SECRET = "benchmark-secret-of-the-display"

# Records animation frames; websocket frames are seen by Playwright (viser's socket lives
# in a web worker, out of reach of a page script).
INSTRUMENT = """
(() => {
  const frames = (window.__benchFrames = []);
  const now = () => performance.timeOrigin + performance.now();
  const tick = () => {
    if (frames.length < 100000) frames.push(now());
    requestAnimationFrame(tick);
  };
  requestAnimationFrame(tick);
})();
"""


class SocketLog:
    """Websocket frames a page receives, as Playwright reports them: (wall clock, bytes)."""

    def __init__(self, page) -> None:
        self.frames: list[tuple[float, bytes | str]] = []
        page.on("websocket", lambda ws: ws.on("framereceived", self._received))

    def _received(self, payload) -> None:
        self.frames.append((time.time(), payload))

    def take(self) -> list[tuple[float, bytes | str]]:
        taken, self.frames = self.frames, []
        return taken


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def steerlab() -> list[str]:
    exe = ROOT / ".venv" / "bin" / "steerlab"
    return [str(exe)] if exe.exists() else [shutil.which("steerlab") or "steerlab"]


def stop(process: subprocess.Popen) -> None:
    if process.poll() is None:
        process.send_signal(signal.SIGTERM)
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def log_states(connect: list[str], out: Path) -> None:
    """The state logger (its own process, so that no browser driver delays its clock):
    arrival time and lane pose of every state, saved to ``out`` on SIGTERM."""
    rows: list[tuple[float, ...]] = []
    lock = threading.Lock()
    done = threading.Event()

    def on_state(sample: zenoh.Sample) -> None:
        arrived = time.time()
        state = VehicleState.from_bytes(sample.payload.to_bytes())
        row = (state.seq, arrived, state.t, state.s, state.lateral_offset, state.heading_error)
        with lock:
            rows.append(row)

    signal.signal(signal.SIGTERM, lambda *_: done.set())
    settings = ZenohSettings(listen=["tcp/127.0.0.1:0"], connect=connect)
    with zenoh.open(make_config(settings)) as session:
        session.declare_subscriber(key(RIG, VEHICLE_STATE), on_state)
        done.wait(timeout=1800)
    with lock:
        np.save(out, np.array(rows, dtype=float).reshape(-1, 6))


def delays_summary(delays_ms: np.ndarray, apply_times_s: np.ndarray, seconds: float) -> str:
    if not len(delays_ms):
        return "no poses applied"
    gaps = np.diff(np.sort(apply_times_s)) * 1e3
    return (
        f"delay p50 {np.percentile(delays_ms, 50):5.1f} ms, "
        f"p99 {np.percentile(delays_ms, 99):5.1f} ms, max {delays_ms.max():5.1f} ms; "
        f"{len(apply_times_s) / seconds:5.1f} poses/s, "
        f"largest gap {gaps.max(initial=0.0):5.1f} ms, gaps > 50 ms: {int((gaps > 50).sum())}"
    )


def viser_camera_positions(frames) -> list[tuple[float, np.ndarray]]:
    """(arrival [s since the epoch], camera position) of each viser camera message."""
    import msgspec
    import zstandard

    out = []
    decompressor = zstandard.ZstdDecompressor()
    for at, data in frames:
        if not isinstance(data, bytes) or len(data) < 16:
            continue
        inner = int.from_bytes(data[0:8], "little")
        size = int.from_bytes(data[8:16], "little")
        try:
            body = msgspec.msgpack.decode(
                decompressor.decompress(data[16 : 16 + size], max_output_size=inner)
            )
        except Exception:  # not a viser window (cannot happen on viser's socket)
            continue
        for message in body.get("messages", ()):
            if message.get("type") == "SetCameraPositionMessage":
                out.append((at, np.asarray(message["position"], dtype=float)))
    return out


def match_states(states: np.ndarray, road, positions) -> np.ndarray:
    """Index into ``states`` of the state whose driver's-eye position each camera shows."""
    x, y, heading = road.pose(states[:, 3], states[:, 4])
    yaw = heading + states[:, 5]
    ex, ey, _ = scene.VEHICLE.eye
    eyes = np.column_stack(
        [x + np.cos(yaw) * ex - np.sin(yaw) * ey, y + np.sin(yaw) * ex + np.cos(yaw) * ey]
    )
    return np.array([int(np.argmin(np.sum((eyes - p[:2]) ** 2, axis=1))) for p in positions])


def run_viser(context, url, seconds: float):
    """Camera messages (Playwright's arrival [s], position) and animation frames [s] of
    viser's page over ``seconds``."""
    page = context.new_page()
    sockets = SocketLog(page)
    page.add_init_script(INSTRUMENT)
    page.goto(url)
    page.wait_for_function("() => window.__benchFrames.length > 5", timeout=300_000)
    page.wait_for_timeout(5000)  # the scene arrives, the camera follows
    sockets.take()
    page.evaluate("() => window.__benchFrames.splice(0)")
    page.wait_for_timeout(seconds * 1000)
    cameras = viser_camera_positions(sockets.take())
    frames = np.array(page.evaluate("() => window.__benchFrames.splice(0)")) / 1000.0
    page.close()
    return cameras, frames


def viser_figures(cameras, frames, states, road, seconds: float, relay_s: float) -> str:
    if not cameras:
        return "no camera messages arrived"
    index = match_states(states, road, [p for _, p in cameras])
    arrivals = np.array([at for at, _ in cameras]) - relay_s
    later = np.searchsorted(frames, arrivals)
    valid = later < len(frames)
    applied = frames[later[valid]]
    delays = (applied - states[index[valid], 1]) * 1e3
    return f"{delays_summary(delays, applied, seconds)}; page {len(frames) / seconds:4.1f} frames/s"


def run_display(context, urls, seconds: float):
    """Per page: (applied [(seq, ms)], received {seq: (page ms, viewer ms)}, frames), and
    the median time Playwright reports a websocket frame after the page got it [s]."""
    pages, sockets = [], []
    for url in urls:
        page = context.new_page()
        sockets.append(SocketLog(page))
        page.goto(url)
        pages.append(page)
    for page in pages:
        page.wait_for_function(
            "() => window.steerlabDisplay && window.steerlabDisplay.ready", timeout=300_000
        )
    pages[0].wait_for_timeout(2000)
    for page, log in zip(pages, sockets, strict=True):
        page.evaluate(
            "() => { const r = window.steerlabDisplay; r.applied.splice(0); "
            "r.received.splice(0); r.frames = 0; }"
        )
        log.take()
    pages[0].wait_for_timeout(seconds * 1000)
    results, relays = [], []
    for page, log in zip(pages, sockets, strict=True):
        applied = page.evaluate("() => window.steerlabDisplay.applied.splice(0)")
        received = {
            int(seq): (page_ms, viewer_ms)
            for seq, page_ms, viewer_ms in page.evaluate(
                "() => window.steerlabDisplay.received.splice(0)"
            )
        }
        frames = page.evaluate("() => window.steerlabDisplay.frames")
        for at, payload in log.take():
            if isinstance(payload, str) and payload.startswith('{"type": "pose"'):
                seq = json.loads(payload)["seq"]
                if seq in received:
                    relays.append(at - received[seq][0] / 1000.0)
        results.append((applied, received, frames))
        page.close()
    return results, float(np.median(relays)) if relays else 0.0


def display_figures(result, states, seconds: float) -> str:
    applied, received, frames = result
    by_seq = {int(seq): arrived for seq, arrived in states[:, :2]}
    known = [(int(seq), at / 1000.0) for seq, at in applied if int(seq) in by_seq]
    delays = np.array([(at - by_seq[seq]) * 1e3 for seq, at in known])
    times = np.array([at for _, at in known])
    to_viewer = np.array(
        [received[seq][1] / 1000.0 - by_seq[seq] for seq, _ in known if seq in received]
    )
    split = (
        f" (of which state → viewer p50 {np.nanpercentile(to_viewer, 50) * 1e3:.1f} ms)"
        if len(to_viewer) and np.isfinite(to_viewer).any()
        else ""
    )
    return f"{delays_summary(delays, times, seconds)}{split}; page {frames / seconds:4.1f} frames/s"


def start_viewer_process(command: list[str], cwd: Path, env, common, endpoints, port, extra):
    listen, sim = endpoints
    argv = [*command, "view", *common, "--listen", listen, "--connect", sim]
    argv += ["--port", str(port), "--camera", "driver", "--rate", "30", *extra]
    process = subprocess.Popen(argv, cwd=cwd, env=env)
    deadline = time.monotonic() + 180.0
    while time.monotonic() < deadline and process.poll() is None:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=1.0):
                break
        except OSError:
            time.sleep(0.5)
    time.sleep(3.0)  # and joins zenoh
    return process


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=15.0, help="per measurement")
    parser.add_argument("--rate", type=float, default=60.0, help="participant screen rate [Hz]")
    parser.add_argument(
        "--baseline",
        type=Path,
        help="measure the viser view of this checkout as the 'before' (e.g. a worktree of "
        "the previous version: git worktree add --detach DIR COMMIT); default: this "
        "checkout's own viser view",
    )
    parser.add_argument("--log-states", nargs=2, metavar=("CONNECT", "OUT"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.log_states:
        log_states([args.log_states[0]], Path(args.log_states[1]))
        return 0
    if not Path(CHROMIUM).exists():
        print("Chromium is missing: `make chromium` installs Debian's package")
        return 2
    from playwright.sync_api import sync_playwright

    sim_ep, ctl_ep = (f"tcp/127.0.0.1:{free_port()}" for _ in range(2))
    folder = Path(tempfile.mkdtemp(prefix="steerlab-bench-display-"))
    env = {**os.environ, "STEERLAB_DATA_DIR": str(folder), "STEERLAB_VIEWER__SECRET": SECRET}
    common = ["--rig", RIG, "--log-level", "WARNING"]
    sim_argv = [*steerlab(), "sim", *common, "--listen", sim_ep, "--connect", ctl_ep]
    ctl_argv = [*steerlab(), "controller", *common, "--listen", ctl_ep, "--connect", sim_ep]
    processes = [
        subprocess.Popen(sim_argv, cwd=ROOT, env=env),
        subprocess.Popen(ctl_argv, cwd=ROOT, env=env),
    ]
    states_file = folder / "states.npy"
    logger = subprocess.Popen(
        [sys.executable, __file__, "--log-states", sim_ep, str(states_file)], cwd=ROOT, env=env
    )
    tokens = Tokens.from_secret(SECRET)
    road = load_road("oudshoorn2018")
    windows = {}
    try:
        settings = ZenohSettings(listen=["tcp/127.0.0.1:0"], connect=[sim_ep, ctl_ep])
        with zenoh.open(make_config(settings)) as session, sync_playwright() as playwright:
            ready = threading.Event()
            session.declare_subscriber(health_key(RIG, "sim"), lambda _: ready.set())
            if not ready.wait(timeout=240):
                print("the sim node did not come up")
                return 1

            def new_trial(name: str) -> None:
                # A fresh drive for each measurement: the road (300 s) outlasts each one.
                for action in ("stop", "start"):
                    command = TrialCommand(
                        action,
                        trial_id=f"bench-display-{name}",
                        participant="bench",
                        drive=DriveSpec(law="man", lane_width=3.0, kind="test")
                        if action == "start"
                        else None,
                    )
                    session.put(key(RIG, TRIAL_COMMAND), command.to_bytes())
                    time.sleep(0.5)
                windows[name] = time.time()

            browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            context = browser.new_context(viewport=VIEWPORT)
            port, display_port = free_port(), free_port()
            extra = ["--display-port", str(display_port), "--display-rate", str(args.rate)]
            endpoints = (f"tcp/127.0.0.1:{free_port()}", sim_ep)
            viewer = start_viewer_process(steerlab(), ROOT, env, common, endpoints, port, extra)
            base = f"http://127.0.0.1:{display_port}/display?token={tokens.view}"
            screens = ("left", "centre", "right")
            try:
                new_trial("one")
                (one,), relay = run_display(context, [f"{base}&screen=centre"], args.seconds)
                new_trial("three")
                three, _ = run_display(
                    context, [f"{base}&screen={s}" for s in screens], args.seconds
                )
            finally:
                stop(viewer)
            base_env = env
            endpoints = (f"tcp/127.0.0.1:{free_port()}", sim_ep)
            if args.baseline is not None:
                # The other checkout's code, run by this environment's Python.
                base_dir = args.baseline.resolve()
                base_cmd = [sys.executable, "-m", "backend.cli"]
                base_env = {**env, "PYTHONPATH": str(base_dir)}
                extra = []
            else:
                base_dir, base_cmd, extra = ROOT, steerlab(), ["--display-port", "-1"]
            port = free_port()
            viewer = start_viewer_process(
                base_cmd, base_dir, base_env, common, endpoints, port, extra
            )
            try:
                new_trial("before")
                cameras, frames = run_viser(context, f"http://127.0.0.1:{port}/", args.seconds)
                windows["end"] = time.time()
            finally:
                stop(viewer)
            browser.close()
    finally:
        stop(logger)
        for process in reversed(processes):
            stop(process)
    states = np.load(states_file)
    shutil.rmtree(folder, ignore_errors=True)

    def during(first: str, last: str) -> np.ndarray:  # seq restarts with every drive
        return states[(states[:, 1] >= windows[first]) & (states[:, 1] < windows[last])]

    before = viser_figures(cameras, frames, during("before", "end"), road, args.seconds, relay)
    rate = len(during("one", "three")) / (windows["three"] - windows["one"])
    print(f"states logged: {rate:.0f}/s")
    print(
        f"Playwright reports a websocket frame {relay * 1e3:.1f} ms (median) after the page "
        "got it; viser's arrivals are corrected by that"
    )
    which = f"viser page of {args.baseline}" if args.baseline else "viser page"
    print(f"before: {which}, driver camera, 30 Hz: {before}")
    figures = display_figures(one, during("one", "three"), args.seconds)
    print(f"after:  participant screen, {args.rate:g} Hz: {figures}")
    for name, result in zip(screens, three, strict=True):
        figures = display_figures(result, during("three", "before"), args.seconds)
        print(f"after:  three screens at once, {name}: {figures}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
