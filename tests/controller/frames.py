"""Test helper: the inputs of the guidance laws and of TLC, read from telemetry rows."""

from __future__ import annotations


def law_inputs(frame, lane_width: float) -> tuple:
    """(lateral_offset, course_error, speed, path_curvature, road_curvature, lane_width) of
    the front-axle centre for the rows of a telemetry frame, in the order `guidance_torque`
    takes them after the law; pass ``sideslip=law_sideslip(frame)`` with them."""
    from controller.vehicle import front_axle_motion

    axle_speed, curvature, _ = front_axle_motion(
        frame["speed"], frame["heading_error"], frame["course_error"], frame["yaw_rate"]
    )
    return (
        frame["lateral_offset"].to_numpy(),
        frame["course_error"].to_numpy(),
        axle_speed,
        curvature,
        frame["road_curvature"].to_numpy(),
        lane_width,
    )


def law_sideslip(frame):
    """The front-axle sideslip (course − heading) of the rows: the laws' ``sideslip=``."""
    return (frame["course_error"] - frame["heading_error"]).to_numpy()
