"""Road specs shared by the road tests: straights, an arc and clothoids (an S-curve too)."""

from __future__ import annotations

from controller.road import RoadSpec

SPIRAL_ROAD = RoadSpec(
    name="spirals",
    start_x=12.0,
    start_y=-3.0,
    start_heading=0.3,
    segments=[
        {"type": "straight", "length": 100.0},
        {"type": "clothoid", "length": 60.0, "curvature_start": 0.0, "curvature_end": 1 / 200},
        {"type": "arc", "length": 100.0, "radius": 200.0, "direction": "left"},
        {"type": "clothoid", "length": 60.0, "curvature_start": 1 / 200, "curvature_end": 0.0},
        {"type": "straight", "length": 100.0},
        {"type": "clothoid", "length": 50.0, "curvature_start": 0.0, "curvature_end": -1 / 300},
        {"type": "clothoid", "length": 80.0, "curvature_start": -1 / 300, "curvature_end": 1 / 300},
        {"type": "clothoid", "length": 50.0, "curvature_start": 1 / 300, "curvature_end": 0.0},
        {"type": "straight", "length": 50.0},
    ],
)
