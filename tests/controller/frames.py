"""Test helper: the inputs of the guidance laws and of TLC, read from telemetry rows."""

from __future__ import annotations


def law_inputs(frame, lane_width: float) -> tuple:
    """(lateral_offset, heading_error, speed, path_curvature, road_curvature, lane_width)
    of the rows of a telemetry frame, in the order `guidance_torque` takes them after the
    law."""
    return (
        frame["lateral_offset"].to_numpy(),
        frame["heading_error"].to_numpy(),
        frame["speed"].to_numpy(),
        (frame["yaw_rate"] / frame["speed"]).to_numpy(),
        frame["road_curvature"].to_numpy(),
        lane_width,
    )
