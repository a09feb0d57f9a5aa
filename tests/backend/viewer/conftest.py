"""Shared pieces of the 3D-view tests: a synthetic trial on a real road, as telemetry."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from controller.road import load_road
from controller.telemetry_io import TELEMETRY_COLUMNS, write_telemetry


def weaving_trial(
    road,
    lane_width: float = 3.0,
    duration: float = 20.0,
    speed: float = 30.0,
    start: float = 20.0,
    rate: float = 100.0,
) -> pd.DataFrame:
    """Telemetry of a car weaving ±0.3 m about the lane centre, built from the road itself.

    Pose, heading error and yaw rate come from the road's exact geometry (x, y, yaw of the
    point at (s, lateral_offset); yaw rate by differentiating the yaw), so every column is
    consistent with every other.
    """
    t = np.arange(0.0, duration, 1.0 / rate)
    s = start + speed * t
    lateral = 0.3 * np.sin(0.5 * t)
    x, y, road_heading = road.pose(s, lateral)
    heading_error = np.arctan2(0.3 * 0.5 * np.cos(0.5 * t), speed)
    yaw = road_heading + heading_error
    frame = pd.DataFrame(
        {
            "t": t,
            "s": s,
            "x": x,
            "y": y,
            "yaw": yaw,
            "lateral_offset": lateral,
            "heading_error": heading_error,
            "course_error": heading_error,  # the body points where the point moves
            "lateral_velocity": np.zeros_like(t),
            "speed": np.full_like(t, speed),
            "yaw_rate": np.gradient(yaw, t),
            "road_curvature": road.curvature_at(s),
            "lane_width": np.full_like(t, lane_width),
            "steering_wheel_angle": 0.05 * np.sin(0.5 * t),
            "steering_wheel_rate": np.zeros_like(t),
            "driver_torque": np.zeros_like(t),
            "guidance_torque": -0.4 * np.sin(0.5 * t),
            "safety_flags": np.zeros_like(t),
            "tlc": np.full_like(t, 2.5),
            "segment": road.segment_index(s),
            "section": road.section_at(s),
        }
    )
    return frame[list(TELEMETRY_COLUMNS)]


@pytest.fixture
def make_trial():
    """The :func:`weaving_trial` builder, for tests that need their own variant."""
    return weaving_trial


@pytest.fixture(scope="session")
def short_road():
    return load_road("test_short")


@pytest.fixture
def replay_file(tmp_path, short_road):
    """A real Parquet telemetry file (5 m lane, 20 s) written with the telemetry schema."""
    frame = weaving_trial(short_road, lane_width=5.0)
    path = tmp_path / "P01_TLC_test_5m.parquet"
    write_telemetry(
        path,
        frame,
        {
            "participant": "P01",
            "condition": "TLC",
            "lane_width": 5.0,
            "kind": "test",
            "road": "test_short",
        },
    )
    return path, frame
