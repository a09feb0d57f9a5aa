"""Replay one trial in the 3D view: the car on the road, its trail and the TLC paths.

Without an argument it first simulates one TLC-guided trial of the simulated median
driver on the short test road (about 45 s of driving) and writes its telemetry file;
with a path it replays that file instead. Then it serves the view on 127.0.0.1:8080 and
plays the trial at 2× speed: open the printed address, drag the time slider, change the
speed, and press "Driver" for the participant's view.

    .venv/bin/python examples/viewer/01_replay.py [TELEMETRY.parquet] [--seconds N]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from backend.viewer import ViewerOptions, start_viewer


def simulated_trial(folder: Path) -> Path:
    """Simulate one TLC trial on the road ``test_short`` and write its telemetry."""
    from controller.drive import DriveSpec
    from controller.road import load_road
    from controller.simulation import TrialSpec, simulate_batch
    from controller.telemetry_io import write_telemetry

    drive = DriveSpec(law="tlc", lane_width=3.0, kind="test", seed=1, road="test_short")
    spec = TrialSpec(participant="P01", drive=drive, condition="TLC")
    (frame,) = simulate_batch([spec], load_road(drive.road))
    metadata = {
        "participant": spec.participant,
        "condition": spec.condition,
        "law": drive.law,
        "lane_width": drive.lane_width,
        "kind": drive.kind,
        "road": drive.road,
        "seed": drive.seed,
        "drive": drive.to_dict(),
    }
    return write_telemetry(folder / "P01_TLC_test_3m.parquet", frame, metadata)


def main(path: Path | None, seconds: float | None, port: int = 8080) -> None:
    with tempfile.TemporaryDirectory() as folder:
        if path is None:
            path = simulated_trial(Path(folder))
        viewer = start_viewer(ViewerOptions(replay=path, port=port, camera="chase"))
        try:
            print(f"replaying {path.name} at {viewer.url}   (Ctrl-C stops)")
            viewer.play(speed=2.0)
            started = time.monotonic()
            while seconds is None or time.monotonic() - started < seconds:
                time.sleep(0.5)
        except KeyboardInterrupt:
            pass
        finally:
            viewer.stop()


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("telemetry", nargs="?", type=Path, help="a telemetry .parquet file")
    parser.add_argument("--seconds", type=float, help="stop after this long (default: never)")
    parser.add_argument("--port", type=int, default=8080)
    args = parser.parse_args()
    main(args.telemetry, args.seconds, args.port)
