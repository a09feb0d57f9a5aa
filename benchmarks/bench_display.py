"""Delay and rate of the participant's screens, from the sim node's state to the browser.

`steerlab sim` and `steerlab controller` drive a trial in real time, `steerlab view` runs as
its own process, and Debian's headless Chromium opens the participant page
(`/display`, :mod:`backend.viewer.display`): one screen, then three pages at once (left,
centre, right), then the three screens side by side on one page three windows wide
(``?screens=left,centre,right``, one WebGL context). This process subscribes to
`vehicle/state` too (in a process of its own) and notes when each state arrives; the page
notes when its animation frame has issued the draw calls of the first frame drawn with each
pose (performance.timeOrigin + now(), in the page's worker that draws it, whose clock is the
page's: the page brackets the two by round trips, and the run prints that check).
The delay of a pose is the difference, on one clock: the logger notes arrivals on
``time.monotonic()`` (CLOCK_MONOTONIC), which Chromium's performance.now() counts from the
page's navigation start, and the DevTools protocol gives that start on the same clock (a
round-trip bracket checks it; see :func:`page_clock_offset`).

The figures cover the state's path from the sim node's publisher to the page's draw calls:
zenoh to the viewer, the viewer's pump, the websocket, the page's next animation frame and
its JavaScript. They do not cover the frame reaching the glass: the renderer executing the
draw calls (here SwiftShader on the CPU, no GPU), the compositor and the display's own lag
(a projector adds one to several frames, which only a photodiode on the screen can measure).
A page's frames/s (its animation frames) shows whether the renderer keeps up, and the
browser's CPU per frame (all its processes, from /proc) what a frame costs.

**Hop by hop:** each pose carries when the viewer took its state and handed it to the
socket; the page notes its arrival, the callback of the frame that applied it (and that
frame's own time stamp), the draw calls issued, and when the thread that drew (the page's
worker, or its main thread in an earlier version or a browser without OffscreenCanvas) was
next free after that frame (with ``--disable-gpu``'s software compositor, after reading
the frame back, i.e. once SwiftShader has drawn it). The run prints each hop's p50 / p99.
``--compositing gpu`` runs Chromium's GPU pipeline on SwiftShader (as a display PC with a
GPU composites, without the read-back); ``--trace FILE`` writes a Chrome trace of the first
one-screen measurement.

**Renderer:** WebGL runs on SwiftShader here, so the page draws with its 2D canvas (no GPU:
Chromium composites in software and would read every WebGL frame back);
``--variant renderer=webgl`` measures the WebGL renderer beside it. With ``--compositing
gpu`` Chromium also rasterises the 2D canvas on SwiftShader as if it were a GPU, which no
display PC does (a real GPU would run WebGL): measure ``renderer=webgl`` there.

**Before and after in one run:** ``--baseline DIR`` (a checkout of an earlier version, e.g.
``git worktree add --detach DIR COMMIT``) runs that version's viewer beside this one; the
two are measured alternately, ``--repeat`` times each (medians printed at the end), both
viewers running throughout so that both see the same load. ``--variant QUERY`` (e.g.
``scale=0.5``) measures this version's pages with QUERY added to their address as well, in
the same alternation.

**Floor, same run:** a page that draws nothing gets a time stamp over a websocket at the
same rate from this process and notes its next animation frame: what a websocket hop and
the browser's frame clock cost on this machine right now, with no viewer, zenoh or WebGL.

Bounded: every wait has a timeout, a measurement that fails prints why and the next one
runs, figures are printed as each one is measured, and the whole run ends (everything
started is stopped) after ``--budget`` seconds.

Usage: .venv/bin/python benchmarks/bench_display.py [--seconds 10] [--repeat 3]
       [--baseline DIR] [--variant QUERY] [--rate 60] [--budget 1500]
       [--compositing software|gpu] [--only WHAT] [--trace FILE]
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import zenoh

from backend.core.config import ZenohSettings
from backend.viewer.access import Tokens
from controller.drive import DriveSpec
from controller.messages import TrialCommand, VehicleState
from controller.zenoh_session import TRIAL_COMMAND, VEHICLE_STATE, health_key, key, make_config

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "tests" / "backend")]
from browser_harness import CHROMIUM_ARGS, chromium_path, launch  # noqa: E402 (the tests' recipe)
from processes import free_port, steerlab, stop  # noqa: E402

GPU_COMPOSITING_ARGS = (
    "--use-gl=angle",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--ignore-gpu-blocklist",
)
"""``--compositing gpu``: Chromium's GPU pipeline on SwiftShader, as on a display PC with a
GPU (the page's WebGL picture goes to the compositor as a texture), instead of the tests'
``--disable-gpu`` (a software compositor, which reads every WebGL frame back into memory on
the page's main thread, blocking it until the frame is drawn)."""
VIEWPORT = {"width": 640, "height": 360}
"""Page size [px]: software rendering (SwiftShader) on a shared 2-core machine."""
WAIT_MS = 120_000
"""Longest wait for a page to be ready [ms]."""
RIG = "benchdisplay"
SECRET = "benchmark-secret-of-the-display"
SCREENS = ("left", "centre", "right")
ONE_PAGE = "three screens, one page"
"""The three screens side by side on one page's canvas (``?screens=left,centre,right``,
a window three pages wide): one WebGL context instead of three."""
MEASUREMENTS = ("one screen", "three screens", ONE_PAGE)
COLUMNS = (
    ("p50", "p50 ms", "{:7.1f}"),
    ("p99", "p99 ms", "{:7.1f}"),
    ("max", "max ms", "{:7.1f}"),
    ("rate", "poses/s", "{:7.1f}"),
    ("gaps", "gaps>50ms", "{:9.0f}"),
    ("largest_gap", "largest gap ms", "{:14.1f}"),
    ("frames", "frames/s", "{:8.1f}"),
    ("to_viewer", "state->viewer p50 ms", "{:20.2f}"),
    ("cpu", "browser CPU ms/frame", "{:20.1f}"),
)


def log_states(connect: list[str], out: Path) -> None:
    """The state logger (its own process, so that no browser driver delays its clock):
    sequence number, arrival time (monotonic and wall clock [s]) and trial time, s and
    lateral offset of every state, saved to ``out`` on SIGTERM."""
    rows: list[tuple[float, ...]] = []
    lock = threading.Lock()
    done = threading.Event()

    def on_state(sample: zenoh.Sample) -> None:
        arrived, wall = time.monotonic(), time.time()
        state = VehicleState.from_bytes(sample.payload.to_bytes())
        row = (state.seq, arrived, wall, state.t, state.s, state.lateral_offset)
        with lock:
            rows.append(row)

    signal.signal(signal.SIGTERM, lambda *_: done.set())
    settings = ZenohSettings(listen=["tcp/127.0.0.1:0"], connect=connect)
    with zenoh.open(make_config(settings)) as session:
        session.declare_subscriber(key(RIG, VEHICLE_STATE), on_state)
        done.wait(timeout=1800)
    with lock:
        np.save(out, np.array(rows, dtype=float).reshape(-1, 6))


def figures(delays_ms, apply_times_s, seconds: float, frames: float | None = None, **extra):
    """The figures of one page: delay percentiles [ms], poses applied per second, gaps
    between applied poses [ms], animation frames per second."""
    delays_ms, apply_times_s = np.asarray(delays_ms), np.sort(np.asarray(apply_times_s))
    if not len(delays_ms):
        return None
    gaps = np.diff(apply_times_s) * 1e3
    return {
        "p50": float(np.percentile(delays_ms, 50)),
        "p99": float(np.percentile(delays_ms, 99)),
        "max": float(delays_ms.max()),
        "rate": len(apply_times_s) / seconds,
        "gaps": float((gaps > 50.0).sum()),
        "largest_gap": float(gaps.max(initial=0.0)),
        "frames": float("nan") if frames is None else frames / seconds,
        **extra,
    }


def line(figs) -> str:
    if figs is None:
        return "no poses applied"
    return ", ".join(
        f"{label} {fmt.strip().format(figs[name])}"
        for name, label, fmt in COLUMNS
        if np.isfinite(figs.get(name, np.nan))
    )


def page_clock_offset(page, samples: int = 20) -> tuple[float, float]:
    """(offset, ±) [s] of the page's clock (performance.timeOrigin + now(), ms) from
    ``time.monotonic()``, and the half width of the tightest round-trip bracket of it.

    Chromium's performance.now() counts CLOCK_MONOTONIC from the document's navigation
    start, which the DevTools protocol gives on that clock (``Performance.getMetrics``,
    ``NavigationStart``): the offset is timeOrigin − NavigationStart, exactly (to the 0.1 ms
    to which performance.now() is coarsened). As a check, the page reads its clock between
    two readings of ours ``samples`` times; the tightest such bracket must hold the offset
    (the run says so when one does not). The wall clock would not do: on this machine it is
    stepped against the monotonic one (0.5 ms every 100 ms), and a page's timeOrigin + now()
    follows the monotonic clock from the wall clock of the page's start.
    """
    cdp = page.context.new_cdp_session(page)
    try:
        cdp.send("Performance.enable")
        metrics = {m["name"]: m["value"] for m in cdp.send("Performance.getMetrics")["metrics"]}
        cdp.send("Performance.disable")
    finally:
        cdp.detach()
    offset = page.evaluate("() => performance.timeOrigin") / 1000.0 - metrics["NavigationStart"]
    bracket = (float("-inf"), float("inf"))
    for _ in range(samples):
        before = time.monotonic()
        page_ms = page.evaluate("() => performance.timeOrigin + performance.now()")
        after = time.monotonic()
        if after - before < bracket[1] - bracket[0]:
            bracket = (page_ms / 1000.0 - after, page_ms / 1000.0 - before)
    if not bracket[0] - 1e-4 <= offset <= bracket[1] + 1e-4:
        print(
            f"page clock: NavigationStart gives an offset {(offset - bracket[0]) * 1e3:.2f} ms "
            f"from the low end of a round trip's bracket {(bracket[1] - bracket[0]) * 1e3:.2f} "
            "ms wide: not inside it",
            flush=True,
        )
    return offset, 0.5 * (bracket[1] - bracket[0])


TRACE_CATEGORIES = (
    "toplevel",
    "devtools.timeline",
    "disabled-by-default-devtools.timeline.frame",
    "blink",
    "cc",
    "gpu",
    "viz",
    "benchmark",
)
"""What ``--trace`` records: the main thread's tasks and frames, the compositor, the GPU."""


def browser_cpu_seconds() -> float:
    """CPU time [s] used so far by the Chromium processes this process started (through
    Playwright's driver): the browser, its renderers and its GPU process (SwiftShader)."""
    parents, cpu, names = {}, {}, {}
    tick = os.sysconf("SC_CLK_TCK")
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            text = stat.read_text()
        except OSError:
            continue  # it ended meanwhile
        name = text[text.index("(") + 1 : text.rindex(")")]
        fields = text[text.rindex(")") + 2 :].split()
        pid = int(stat.parent.name)
        parents[pid], names[pid] = int(fields[1]), name
        cpu[pid] = (int(fields[11]) + int(fields[12])) / tick
    total = 0.0
    for pid in cpu:
        ancestor = parents.get(pid)
        while ancestor not in (None, 0, 1, os.getpid()):
            ancestor = parents.get(ancestor)
        if ancestor == os.getpid() and "chrom" in names[pid]:
            total += cpu[pid]
    return total


def run_display(context, urls, seconds: float, trace: Path | None = None):
    """Per page: its log over ``seconds`` (applied [(seq, issued, callback, stamp, done) ms],
    received [(seq, arrival, viewer took, viewer sent) ms], frames), its clock's offset
    from ours (offset, ±) [s], the browser's CPU [s] and frames of all pages, and where the
    page draws (its thread, "worker" or "main", a worker's clock bracketed against the
    page's [ms], None on the main thread, and its renderer, "2d" or "webgl"). With
    ``trace``, a Chrome trace of the first page's measurement (it costs CPU: its figures
    are not comparable)."""
    pages = []
    for url in urls:
        page = context.new_page()
        page.goto(url)
        pages.append(page)
    try:
        for page in pages:
            page.wait_for_function(
                "() => window.steerlabDisplay && window.steerlabDisplay.ready",
                timeout=WAIT_MS,
                polling=250,
            )
        pages[0].wait_for_timeout(2000)
        offsets = [page_clock_offset(page) for page in pages]
        for page in pages:
            page.evaluate(
                "() => { const r = window.steerlabDisplay; r.applied.splice(0); "
                "r.received.splice(0); r.frames = 0; }"
            )
        if trace is not None:
            context.browser.start_tracing(
                page=pages[0], path=str(trace), categories=list(TRACE_CATEGORIES)
            )
        cpu = browser_cpu_seconds()
        pages[0].wait_for_timeout(seconds * 1000)
        cpu = browser_cpu_seconds() - cpu
        if trace is not None:
            context.browser.stop_tracing()
        logs = [
            page.evaluate(
                "() => { const r = window.steerlabDisplay; return [r.applied.splice(0), "
                "r.received.splice(0), r.frames, [r.thread ?? 'main', r.workerClock ?? null, "
                "r.drawing ?? 'webgl']]; }"
            )
            for page in pages
        ]
        frames = sum(log[2] for log in logs)
        return [
            (*log[:3], offset, (cpu, frames), log[3])
            for log, offset in zip(logs, offsets, strict=True)
        ]
    finally:
        for page in pages:
            page.close()


HOPS = (
    ("state->viewer", "the state's arrival here to the viewer's pump taking it"),
    ("pump->send", "to the pose handed to the page's socket"),
    ("socket", "to the page's onmessage (in the thread that draws: worker or main)"),
    ("wait frame", "to the animation frame's callback that applies it"),
    ("stamp->callback", "the frame's own time stamp to its callback (part of the wait)"),
    ("draw calls", "the callback's start to its draw calls issued"),
    ("frame done", "to that thread done with the frame (commit; read-back if software)"),
    ("whole, to done", "the state's arrival here to the frame done, in one"),
)
"""The hops of a pose's delay, each from the end of the one before (but the one marked as
a part of the wait, and the whole)."""


def _hops(applied, received, by_seq, offset: float) -> dict[str, np.ndarray]:
    """Each hop's delays [ms] over the poses a page applied (NaN where a version's page or
    viewer does not note that hop)."""
    arrivals = {int(row[0]): row for row in received}
    rows = []
    for entry in applied:
        seq = int(entry[0])
        if seq not in by_seq or seq not in arrivals:
            continue
        issued, callback, stamp, done = [*entry[1:], np.nan, np.nan, np.nan][:4]
        _, arrival, took, sent = [*arrivals[seq], np.nan, np.nan][:4]
        state = by_seq[seq][0] * 1e3
        # An earlier version's viewer noted its own arrival on the wall clock (> 1e12 ms).
        if took is not None and np.isfinite(took) and took > 1e12:
            state = by_seq[seq][1] * 1e3
        page = offset * 1e3
        rows.append(
            (
                took - state,
                sent - took,
                arrival - page - sent,
                callback - arrival,
                callback - stamp,
                issued - callback,
                done - issued,
                done - page - state,
            )
        )
    values = np.array(rows, dtype=float).reshape(-1, len(HOPS))
    return {name: values[:, i] for i, (name, _) in enumerate(HOPS)}


def display_figures(result, states, seconds: float):
    """Figures of one page from its log and the states logged meanwhile, and the
    percentiles of each hop."""
    applied, received, frames, (offset, _), (cpu, all_frames), _ = result
    by_seq = {int(seq): (mono, wall) for seq, mono, wall in states[:, :3]}
    known = [(int(row[0]), row[1] / 1000.0 - offset) for row in applied if int(row[0]) in by_seq]
    delays = [(at - by_seq[seq][0]) * 1e3 for seq, at in known]
    hops = _hops(applied, received, by_seq, offset)
    extra = {}
    for name, values in hops.items():
        values = values[np.isfinite(values)]
        if values.size:
            extra[f"{name} p50"] = float(np.percentile(values, 50))
            extra[f"{name} p99"] = float(np.percentile(values, 99))
    if "state->viewer p50" in extra:
        extra["to_viewer"] = extra["state->viewer p50"]
    extra["cpu"] = cpu * 1e3 / max(all_frames, 1)
    return figures(delays, [at for _, at in known], seconds, frames, **extra)


FLOOR_PAGE = """<!doctype html><title>floor</title><script>
// Keeps the newest time stamp that arrived and notes the next animation frame after it.
const record = (window.__floor = { applied: [], ready: false, frames: 0 });
let pending = null;
const socket = new WebSocket(WS_URL);
socket.onopen = () => { record.ready = true; };
socket.onmessage = (event) => { pending = Number(event.data); };
function frame() {
  record.frames += 1;
  if (pending !== null) {
    record.applied.push([pending, performance.timeOrigin + performance.now()]);
    pending = null;
  }
  requestAnimationFrame(frame);
}
requestAnimationFrame(frame);
</script>"""


def run_floor(context, rate: float, seconds: float):
    """Delay from this process's clock to a blank page's next animation frame, through a
    websocket at ``rate``: the floor of any page fed over a websocket here."""
    from websockets.sync.server import serve

    stop_sending = threading.Event()

    def feed(connection) -> None:
        period = 1.0 / rate
        next_send = time.monotonic()
        while not stop_sending.is_set():
            connection.send(repr(time.monotonic() * 1000.0))
            next_send += period
            stop_sending.wait(max(next_send - time.monotonic(), 0.0))

    with serve(feed, "127.0.0.1", 0) as server:
        port = server.socket.getsockname()[1]
        thread = threading.Thread(target=server.serve_forever, daemon=True)
        thread.start()
        page = context.new_page()
        try:
            page.set_content(FLOOR_PAGE.replace("WS_URL", f'"ws://127.0.0.1:{port}/"'))
            page.wait_for_function("() => window.__floor.ready", timeout=WAIT_MS, polling=250)
            page.wait_for_timeout(1000)
            offset, _ = page_clock_offset(page)
            page.evaluate("() => { window.__floor.applied.splice(0); window.__floor.frames = 0; }")
            cpu = browser_cpu_seconds()
            page.wait_for_timeout(seconds * 1000)
            cpu = browser_cpu_seconds() - cpu
            applied, frames = page.evaluate(
                "() => [window.__floor.applied.splice(0), window.__floor.frames]"
            )
        finally:
            stop_sending.set()
            page.close()
            server.shutdown()
    applied = np.asarray(applied, dtype=float).reshape(-1, 2)
    sent, at = applied[:, 0] / 1000.0, applied[:, 1] / 1000.0 - offset
    return figures((at - sent) * 1e3, at, seconds, frames, cpu=cpu * 1e3 / max(frames, 1))


def start_viewer_process(command: list[str], cwd: Path, env, common, endpoints, ports, rate):
    """A ``steerlab view`` process with its participant screens on ``ports[1]``; returns
    once its HTTP port answers (at most 180 s)."""
    listen, sim = endpoints
    port, display_port = ports
    argv = [*command, "view", *common, "--listen", listen, "--connect", sim, "--port", str(port)]
    argv += ["--display-port", str(display_port), "--display-rate", str(rate)]
    process = subprocess.Popen(argv, cwd=cwd, env=env)
    deadline = time.monotonic() + 180.0
    while time.monotonic() < deadline and process.poll() is None:
        try:  # an HTTP request, not a bare connection (which viser's server logs as an error)
            urllib.request.urlopen(f"http://127.0.0.1:{display_port}/display", timeout=2.0).close()
            break
        except urllib.error.HTTPError:
            break  # it answers (a token is needed)
        except OSError:
            time.sleep(0.5)
    else:
        stop(process)
        raise RuntimeError(f"the viewer did not answer on port {display_port} within 180 s")
    time.sleep(3.0)  # and joins zenoh
    return process


class BudgetSpentError(Exception):
    """The run's budget is spent."""


def median_figures(runs):
    """Medians over runs of each figure (runs that applied no pose are left out)."""
    runs = [r for r in runs if r is not None]
    if not runs:
        return None
    return {name: float(np.median([r.get(name, np.nan) for r in runs])) for name in runs[0]}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="per measurement")
    parser.add_argument("--repeat", type=int, default=3, help="runs of each measurement")
    parser.add_argument("--rate", type=float, default=60.0, help="participant screen rate [Hz]")
    parser.add_argument(
        "--budget", type=float, default=1500.0, help="the whole run ends after this [s]"
    )
    parser.add_argument(
        "--baseline",
        type=Path,
        help="also measure the participant screens of this checkout, alternating with this "
        "one's (e.g. a worktree of the previous version: git worktree add --detach DIR COMMIT)",
    )
    parser.add_argument(
        "--compositing",
        choices=("software", "gpu"),
        default="software",
        help="Chromium's compositor: software (the tests' --disable-gpu) or its GPU pipeline "
        "on SwiftShader (as a display PC with a GPU draws)",
    )
    parser.add_argument(
        "--variant",
        action="append",
        default=[],
        metavar="QUERY",
        help="also measure this version's pages with QUERY added to their address (e.g. "
        "scale=0.5), alternating with the others; repeatable",
    )
    parser.add_argument("--only", choices=MEASUREMENTS, help="measure only this (and the floor)")
    parser.add_argument(
        "--trace",
        type=Path,
        help="write a Chrome trace (JSON) of the first one-screen measurement of this version "
        "(chrome://tracing or ui.perfetto.dev); that measurement's figures are distorted",
    )
    parser.add_argument("--log-states", nargs=2, metavar=("CONNECT", "OUT"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.log_states:
        log_states([args.log_states[0]], Path(args.log_states[1]))
        return 0
    if chromium_path() is None:
        print("Chromium is missing: `make chromium` installs Debian's package")
        return 2
    from playwright.sync_api import sync_playwright

    started = time.monotonic()
    load_at_start = os.getloadavg()[0]

    def out_of_time(*_) -> None:
        raise BudgetSpentError(f"the budget of {args.budget:.0f} s is spent")

    signal.signal(signal.SIGALRM, out_of_time)
    signal.alarm(max(int(args.budget), 1))

    def say(text: str) -> None:
        print(f"[{time.monotonic() - started:6.1f} s] {text}", flush=True)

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
    # (version, what) -> [(window (begin, end), result)], in the order measured
    results: dict[tuple[str, str], list] = {}
    viewers: dict[str, int] = {}
    versions = ["after"] + [f"after {query}" for query in args.variant]
    versions += ["before"] if args.baseline is not None else []
    try:
        for version in versions:
            if version.startswith("after "):
                continue  # a variant of this version's pages: the same viewer
            if version == "after":
                command, cwd, version_env = steerlab(), ROOT, env
            else:  # the other checkout's code, run by this environment's Python
                cwd = args.baseline.resolve()
                command = [sys.executable, "-m", "backend.cli"]
                version_env = {**env, "PYTHONPATH": str(cwd)}
            ports = (free_port(), free_port())
            endpoints = (f"tcp/127.0.0.1:{free_port()}", sim_ep)
            processes.append(
                start_viewer_process(command, cwd, version_env, common, endpoints, ports, args.rate)
            )
            viewers[version] = ports[1]
        settings = ZenohSettings(listen=["tcp/127.0.0.1:0"], connect=[sim_ep, ctl_ep])
        with zenoh.open(make_config(settings)) as session, sync_playwright() as playwright:
            ready = threading.Event()
            session.declare_subscriber(health_key(RIG, "sim"), lambda _: ready.set())
            if not ready.wait(timeout=240):
                print("the sim node did not come up")
                return 1
            say(f"sim, controller and viewers ({', '.join(versions)}) up")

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

            def measure(version: str, what: str, run) -> None:
                """One measurement in its own trial; a failure is reported, not fatal."""
                new_trial(f"{version}-{what}")
                begin = time.monotonic()
                try:
                    result = run()
                except BudgetSpentError:
                    raise
                except Exception as error:  # Playwright's timeouts, a viewer that died
                    say(f"{version}, {what}: not measured ({type(error).__name__}: {error})")
                    return
                results.setdefault((version, what), []).append(((begin, time.monotonic()), result))
                say(f"{version}, {what} (load {os.getloadavg()[0]:.1f}): measured")

            measurements = [m for m in MEASUREMENTS if args.only is None or m == args.only]
            if args.compositing == "software":
                browser = launch(playwright.chromium)
            else:
                browser = playwright.chromium.launch(
                    executable_path=chromium_path(),
                    args=[a for a in CHROMIUM_ARGS if a != "--disable-gpu"]
                    + list(GPU_COMPOSITING_ARGS),
                    headless=True,
                )
            context = browser.new_context(viewport=VIEWPORT)
            wide = browser.new_context(viewport={**VIEWPORT, "width": 3 * VIEWPORT["width"]})
            for run in range(args.repeat):
                floor = run_floor(context, args.rate, args.seconds)
                results.setdefault(("floor", "blank page"), []).append((None, floor))
                say(f"floor, run {run + 1}: {line(floor)}")
                order = versions if run % 2 == 0 else versions[::-1]
                for what in measurements:
                    for version in order:
                        if what == ONE_PAGE and not version.startswith("after"):
                            continue  # an earlier version may not draw three screens on one page
                        viewer = viewers[version.split(" ")[0]]
                        base = f"http://127.0.0.1:{viewer}/display?token={tokens.view}"
                        if version.startswith("after "):
                            base += f"&{version.split(' ', 1)[1]}"
                        if what == ONE_PAGE:
                            urls = [f"{base}&screens={','.join(SCREENS)}"]
                        else:
                            screens = ("centre",) if what == "one screen" else SCREENS
                            urls = [f"{base}&screen={screen}" for screen in screens]
                        trace = None
                        if args.trace and run == 0 and version == "after" and len(urls) == 1:
                            trace = args.trace
                        measure(
                            version,
                            what,
                            lambda urls=urls, trace=trace, what=what: run_display(
                                wide if what == ONE_PAGE else context, urls, args.seconds, trace
                            ),
                        )
            browser.close()
    except BudgetSpentError as error:
        say(f"stopped: {error}; the figures below are those measured so far")
    finally:
        signal.alarm(0)
        stop(logger)
        for process in reversed(processes):
            stop(process)
    states = np.load(states_file) if states_file.exists() else np.zeros((0, 6))
    shutil.rmtree(folder, ignore_errors=True)

    def during(window) -> np.ndarray:  # seq restarts with every drive
        begin, end = window
        return states[(states[:, 1] >= begin) & (states[:, 1] < end)]

    rows: list[tuple[str, dict | None]] = []
    offsets = []
    threads: dict[str, set[str]] = {}  # version -> where its pages drew
    brackets = []  # a worker's clock minus its page's, bracketed [ms]
    for (version, what), runs in results.items():
        if version == "floor":
            rows.append(
                (
                    f"floor: blank page, websocket at {args.rate:g} Hz",
                    median_figures([result for _, result in runs]),
                )
            )
            continue
        pages = len(runs[0][1])
        for index in range(pages):
            per_run = [
                display_figures(result[index], during(window), args.seconds)
                for window, result in runs
            ]
            offsets += [result[index][3] for _, result in runs]
            threads.setdefault(version, set()).update(
                f"{result[index][5][0]} ({result[index][5][2]})" for _, result in runs
            )
            brackets += [result[index][5][1] for _, result in runs if result[index][5][1]]
            name = f"{version}: {what}" + (f", {SCREENS[index]}" if pages > 1 else "")
            rows.append((name, median_figures(per_run)))
    rate = len(states) / max(states[-1, 1] - states[0, 1], 1e-9) if len(states) > 1 else 0.0
    print(
        f"\npage {VIEWPORT['width']}x{VIEWPORT['height']} px, headless Chromium, software "
        f"rendering, {args.compositing} compositing; {args.repeat} runs of {args.seconds:g} s "
        "each, medians; load "
        f"{load_at_start:.1f} at the start, {os.getloadavg()[0]:.1f} at the end; states "
        f"logged {rate:.0f}/s"
    )
    if offsets:
        spans = np.array([u for _, u in offsets]) * 1e3
        print(
            "page clocks put on ours by CDP's NavigationStart; the round-trip check brackets "
            f"them to ±{np.median(spans):.2f} ms (median; loosest ±{spans.max():.2f} ms)"
        )
    if threads:
        print(
            "pages drew in (with): "
            + "; ".join(f"{v}: {' and '.join(sorted(t))}" for v, t in threads.items())
        )
    if brackets:
        brackets = np.array(brackets)
        away = np.maximum(np.maximum(brackets[:, 0], -brackets[:, 1]), 0.0)
        print(
            "a worker's clock against its page's: the tightest round trip brackets the "
            f"difference to ±{np.median(brackets[:, 1] - brackets[:, 0]) / 2:.2f} ms (median); "
            f"0 lies in it or at most {away.max():.2f} ms away (performance.now() is coarsened "
            "to 0.1 ms in each)"
        )
    width = max([len(name) for name, _ in rows] + [10])
    print(
        " " * width + " " + " ".join(label.rjust(len(fmt.format(0))) for _, label, fmt in COLUMNS)
    )
    for name, figs in rows:
        if figs is None:
            print(f"{name.ljust(width)} no poses applied")
            continue
        cells = [
            fmt.format(figs[key])
            if np.isfinite(figs.get(key, np.nan))
            else " " * len(fmt.format(0))
            for key, _, fmt in COLUMNS
        ]
        print(f"{name.ljust(width)} " + " ".join(cells))
    hop_rows = [(name, figs) for name, figs in rows if figs and "socket p50" in figs]
    if hop_rows:
        print("\nthe delay hop by hop, p50 / p99 ms (medians over runs):")
        for name, meaning in HOPS:
            print(f"  {name}: {meaning}")
        cell = 17
        print(" " * width + " " + " ".join(name.rjust(cell) for name, _ in HOPS))
        for row, figs in hop_rows:
            cells = [
                f"{figs.get(f'{n} p50', np.nan):6.1f} / {figs.get(f'{n} p99', np.nan):6.1f}".rjust(
                    cell
                )
                for n, _ in HOPS
            ]
            print(f"{row.ljust(width)} " + " ".join(cells))
    expected = {("floor", "blank page")} | {
        (v, w)
        for v in versions
        for w in MEASUREMENTS
        if (args.only is None or w == args.only) and (w != ONE_PAGE or v.startswith("after"))
    }
    missing = sorted(expected - set(results))
    if missing:
        print(f"not measured: {', '.join(f'{v}: {w}' for v, w in missing)}")
    return 0 if not missing else 1


if __name__ == "__main__":
    sys.exit(main())
