"""What the live 3D view costs when nobody watches it (issue 16): CPU per thread, no browser.

A publisher process plays the rig's traffic (``vehicle/state`` at ``--state-hz``, 1 kHz
by default, and 100 Hz telemetry in batches of ten, as the sim node sends them); each view
(this checkout's, and with ``--compare-with DIR`` another checkout's, e.g. ``git archive
main | tar -x -C /tmp/before``) runs in a process of its own with no client on the view or
the participant screens, the runs alternate ``--reps`` times, and each prints the CPU its
process and each of its threads used over ``--seconds`` (from /proc), as % of one core.

    .venv/bin/python benchmarks/bench_view_idle.py [--seconds 15] [--reps 3]
        [--compare-with DIR] [--state-hz 1000]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BASE_PORT = int(os.environ.get("BENCH_VIEW_PORTS", "17660"))

PUBLISHER = textwrap.dedent(
    """
    import sys, time
    from backend.core.config import ZenohSettings
    from controller.messages import Telemetry, VehicleState
    from controller.road import load_road
    from controller.telemetry_io import TELEMETRY_NUMERIC_COLUMNS
    from controller.zenoh_session import key, make_config
    import zenoh

    rig, listen, state_hz = sys.argv[1], sys.argv[2], float(sys.argv[3])
    road = load_road("oudshoorn2018")
    columns = tuple(TELEMETRY_NUMERIC_COLUMNS)
    with zenoh.open(make_config(ZenohSettings(listen=[listen], connect=[]))) as session:
        states = session.declare_publisher(key(rig, "vehicle/state"))
        telemetry = session.declare_publisher(key(rig, "telemetry"))
        period, started, step, rows = 1.0 / state_hz, time.monotonic(), 0, []
        while True:
            t = step * period
            s = 20.0 + 25.0 * t
            states.put(VehicleState(seq=step, t=t, s=s, lateral_offset=0.1, heading_error=0.0,
                speed=25.0, yaw_rate=0.0, road_curvature=road.curvature_at(s), lane_width=3.0,
                steering_wheel_angle=0.0, lateral_velocity=0.0, course_error=0.0).to_bytes())
            if step % max(1, round(state_hz / 100)) == 0:
                x, y, yaw = road.pose(s, 0.1)
                values = dict.fromkeys(columns, 0.0)
                values.update(t=t, s=s, x=x, y=y, yaw=yaw, lateral_offset=0.1, speed=25.0,
                    lane_width=3.0, tlc=3.0, road_curvature=road.curvature_at(s))
                rows.append(tuple(float(values[c]) for c in columns))
                if len(rows) == 10:
                    telemetry.put(Telemetry(columns, tuple(rows)).to_bytes())
                    rows = []
            step += 1
            delay = started + step * period - time.monotonic()
            if delay > 0:
                time.sleep(delay)
    """
)

VIEW = textwrap.dedent(
    """
    import json, os, sys, threading, time
    from backend.core.config import ZenohSettings
    from backend.viewer import ViewerOptions, ViewerServer

    rig, connect, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3])
    viewer = ViewerServer(ViewerOptions(port=0, rig=rig, display_port=0,
                                        zenoh=ZenohSettings(listen=[], connect=[connect])))

    def ticks():
        out = {}
        for tid in os.listdir("/proc/self/task"):
            try:
                stat = open(f"/proc/self/task/{tid}/stat").read()
                comm = open(f"/proc/self/task/{tid}/comm").read().strip()
            except OSError:
                continue
            fields = stat.rsplit(")", 1)[1].split()
            out[int(tid)] = (comm, int(fields[11]) + int(fields[12]))
        return out

    deadline = time.monotonic() + 60
    while not viewer.stats["samples_received"] and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(2.0)  # settle
    names = {t.native_id: t.name for t in threading.enumerate()}
    before, wall0, cpu0 = ticks(), time.monotonic(), time.process_time()
    time.sleep(seconds)
    after, wall, cpu = ticks(), time.monotonic() - wall0, time.process_time() - cpu0
    hz = os.sysconf("SC_CLK_TCK")
    threads = {}
    for tid, (comm, total) in after.items():
        name = names.get(tid, comm)
        used = (total - before.get(tid, (comm, total))[1]) / hz
        threads[name] = threads.get(name, 0.0) + 100.0 * used / wall
    result = {"process": 100.0 * cpu / wall, "threads": threads, "stats": viewer.stats,
              "display": vars(viewer.display.stats)}
    viewer.stop()
    print("RESULT " + json.dumps(result))
    """
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=15.0)
    parser.add_argument("--reps", type=int, default=3)
    parser.add_argument("--state-hz", type=float, default=1000.0)
    parser.add_argument("--compare-with", type=Path, help="another checkout's root, run too")
    args = parser.parse_args()

    versions = [("this", ROOT)]
    if args.compare_with:
        versions.append(("other", args.compare_with.resolve()))
    endpoint = f"tcp/127.0.0.1:{BASE_PORT}"
    rig = f"viewidle{os.getpid()}"
    folder = Path(tempfile.mkdtemp(prefix="bench-view-idle-"))
    (folder / "publisher.py").write_text(PUBLISHER)
    (folder / "view.py").write_text(VIEW)
    publisher = subprocess.Popen(
        [sys.executable, str(folder / "publisher.py"), rig, endpoint, str(args.state_hz)],
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    results: dict[str, list[dict]] = {name: [] for name, _ in versions}
    try:
        time.sleep(2.0)
        for rep in range(args.reps):
            for name, root in versions:
                out = subprocess.run(
                    [sys.executable, str(folder / "view.py"), rig, endpoint, str(args.seconds)],
                    cwd=root,
                    env={**os.environ, "PYTHONPATH": str(root)},
                    capture_output=True,
                    text=True,
                    timeout=args.seconds + 120,
                )
                line = next((x for x in out.stdout.splitlines() if x.startswith("RESULT ")), None)
                if line is None:
                    print(f"{name} rep {rep}: no result\n{out.stderr[-2000:]}")
                    continue
                result = json.loads(line[7:])
                results[name].append(result)
                busy = sorted(result["threads"].items(), key=lambda kv: -kv[1])[:5]
                load = os.getloadavg()[0]
                print(
                    f"{name:5s} rep {rep}: process {result['process']:5.1f} % of a core "
                    f"(load {load:.1f}); busiest threads: "
                    + ", ".join(f"{n} {v:.1f}" for n, v in busy)
                    + f"; frames {result['stats']['frames_drawn']}, display poses "
                    f"{result['display']['poses_sent']}",
                    flush=True,
                )
    finally:
        publisher.kill()
        publisher.wait()
    for name, runs in results.items():
        if runs:
            values = [r["process"] for r in runs]
            print(
                f"{name}: median {statistics.median(values):.1f} % of a core "
                f"(min {min(values):.1f}, max {max(values):.1f}, {len(values)} runs)"
            )


if __name__ == "__main__":
    main()
