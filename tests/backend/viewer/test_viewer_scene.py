"""The pure scene geometry of the 3D view, checked against independent computations.

- lane edges and markings: the road's own inverse query (``local_coordinates``);
- mesh: triangle areas and orientations by cross products, total area = length × width;
- rotations: viser's ``transforms.SO3`` and scipy's ``Rotation`` (two other packages);
- uncertainty paths: Menger curvature of point triples, and a brute-force forward
  simulation of the rigid body until its wheel crosses the boundary.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from backend.viewer import scene
from controller.guidance import DEFAULT_VEHICLE_WIDTH, TLC_PARAMS, tlc_torque
from controller.road import load_road


@pytest.fixture(scope="module")
def paper_road():
    return load_road("oudshoorn2018")


@pytest.mark.parametrize("lane_width", [3.0, 5.0])
def test_lane_edges_are_half_a_width_from_the_centre(paper_road, lane_width):
    left, right = scene.lane_edges(paper_road, lane_width, step=10.0)
    stations = scene.road_stations(paper_road, 10.0)
    for points, expected in ((left, 0.5 * lane_width), (right, -0.5 * lane_width)):
        s, lateral = paper_road.local_coordinates(points[:, 0], points[:, 1])
        np.testing.assert_allclose(lateral, expected, atol=1e-8)
        np.testing.assert_allclose(s, stations, atol=1e-7)
        assert np.all(points[:, 2] == 0.0)


def test_markings_straddle_the_edges(paper_road):
    vertices, _ = scene.lane_marking(paper_road, 1.5, marking_width=0.15, step=20.0)
    _, lateral = paper_road.local_coordinates(vertices[:, 0], vertices[:, 1])
    np.testing.assert_allclose(lateral[0::2], 1.5 - 0.075, atol=1e-8)
    np.testing.assert_allclose(lateral[1::2], 1.5 + 0.075, atol=1e-8)
    assert np.all(vertices[:, 2] > 0.0)  # painted on top of the asphalt


@pytest.mark.parametrize("lane_width", [3.0, 5.0])
def test_road_surface_faces_up_and_covers_length_times_width(paper_road, lane_width):
    shoulder = 0.6
    vertices, faces = scene.road_surface(paper_road, lane_width, shoulder=shoulder)
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    normal_z = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    assert np.all(normal_z > 0.0), "every triangle must be counter-clockwise seen from above"
    area = 0.5 * normal_z.sum()
    # A strip symmetric about the centre line has area = centre length × width, exactly for
    # arcs too; the chords of the sampling lose only ~Δθ²/6 of it.
    expected = paper_road.length * (lane_width + 2 * shoulder)
    assert area == pytest.approx(expected, rel=1e-5)
    assert faces.max() == len(vertices) - 1


def test_strip_rejects_swapped_offsets(short_road):
    with pytest.raises(ValueError, match="left_offset"):
        scene.strip_mesh(short_road, 1.0, -1.0)
    with pytest.raises(ValueError, match="lane_width"):
        scene.lane_edges(short_road, 0.0)
    with pytest.raises(ValueError, match="shape"):
        scene.polyline_segments(np.zeros((4, 2)))


def test_ground_plane_lies_under_the_whole_road(paper_road):
    vertices, faces = scene.ground_plane(paper_road, margin=100.0)
    _, x, y, _ = paper_road.centreline(1.0)
    assert vertices[:, 0].min() < x.min() - 99 and vertices[:, 0].max() > x.max() + 99
    assert vertices[:, 1].min() < y.min() - 99 and vertices[:, 1].max() > y.max() + 99
    assert np.all(vertices[:, 2] < 0.0)
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    assert np.all(np.cross(b - a, c - a)[:, 2] > 0.0)


@settings(max_examples=50, deadline=None)
@given(yaw=st.floats(-10.0, 10.0), x=st.floats(-1e4, 1e4), y=st.floats(-1e4, 1e4))
def test_vehicle_pose_matches_viser_transforms(yaw, x, y):
    from viser import transforms as tf

    T = scene.T_world_vehicle(x, y, yaw)
    expected = tf.SE3.from_rotation_and_translation(
        tf.SO3.from_z_radians(yaw), np.array([x, y, 0.0])
    ).as_matrix()
    np.testing.assert_allclose(T, expected, atol=1e-9)
    wxyz, position = scene.wxyz_position(T)
    reference = tf.SO3.from_z_radians(yaw).wxyz
    assert min(np.abs(wxyz - reference).max(), np.abs(wxyz + reference).max()) < 1e-9
    np.testing.assert_allclose(position, [x, y, 0.0])


def test_quaternion_of_any_rotation_matches_scipy():
    rotations = Rotation.random(200, random_state=7)
    for matrix, quat in zip(rotations.as_matrix(), rotations.as_quat(), strict=True):
        T = np.eye(4)
        T[:3, :3] = matrix
        wxyz, _ = scene.wxyz_position(T)
        reference = np.array([quat[3], quat[0], quat[1], quat[2]])  # scipy is x, y, z, w
        assert min(np.abs(wxyz - reference).max(), np.abs(wxyz + reference).max()) < 1e-9


def test_driver_camera_sits_at_the_eye_and_looks_along_the_heading():
    x, y, yaw = 120.0, -40.0, 0.7
    pose = scene.driver_camera(x, y, yaw)
    eye = np.array(scene.VEHICLE.eye)
    expected = np.array(
        [
            x + eye[0] * math.cos(yaw) - eye[1] * math.sin(yaw),
            y + eye[0] * math.sin(yaw) + eye[1] * math.cos(yaw),
            eye[2],
        ]
    )
    np.testing.assert_allclose(pose.position, expected, atol=1e-12)
    view = pose.look_at - pose.position
    heading = np.array([math.cos(yaw), math.sin(yaw)])
    assert np.dot(view[:2], heading) / np.linalg.norm(view[:2]) == pytest.approx(1.0)
    assert abs(view[2]) / np.linalg.norm(view) < 0.05  # near-level gaze
    chase = scene.chase_camera(x, y, yaw)
    assert np.dot(chase.position[:2] - [x, y], heading) < 0  # behind the car
    assert chase.position[2] > 1.0


def _menger_curvature(points):
    a, b, c = points[:-2, :2], points[1:-1, :2], points[2:, :2]
    ab, bc, ca = b - a, c - b, a - c
    cross = ab[:, 0] * (c - a)[:, 1] - ab[:, 1] * (c - a)[:, 0]
    lengths = np.linalg.norm(ab, axis=1) * np.linalg.norm(bc, axis=1) * np.linalg.norm(ca, axis=1)
    return 2.0 * cross / lengths


def _state_on(road, s, lateral, heading_error, speed, extra_curvature):
    x, y, road_heading = road.pose(s, lateral)
    road_curvature = road.curvature_at(s)
    return {
        "x": x,
        "y": y,
        "yaw": road_heading + heading_error,
        "lateral_offset": lateral,
        "heading_error": heading_error,
        "speed": speed,
        "yaw_rate": speed * (road_curvature + extra_curvature),
        "road_curvature": road_curvature,
    }


def _brute_force_crossing(road, state, curvature, side, lane_width, dt=1e-4, limit=10.0):
    """First time the wheel on ``side`` crosses that boundary, by stepping the rigid body."""
    sign = 1.0 if side == "left" else -1.0
    q = sign * 0.5 * DEFAULT_VEHICLE_WIDTH
    n = int(limit / dt)
    t = np.arange(n + 1) * dt
    yaw = state["yaw"] + curvature * state["speed"] * t
    # Exact integration of (cos ψ, sin ψ)·v with ψ linear in t, by the trapezoid rule on a
    # fine grid: independent of the closed forms in the code under test.
    vx = state["speed"] * np.cos(yaw)
    vy = state["speed"] * np.sin(yaw)
    x = state["x"] + np.concatenate([[0.0], np.cumsum(0.5 * (vx[1:] + vx[:-1]) * dt)])
    y = state["y"] + np.concatenate([[0.0], np.cumsum(0.5 * (vy[1:] + vy[:-1]) * dt)])
    wheel_x = x - q * np.sin(yaw)
    wheel_y = y + q * np.cos(yaw)
    _, lateral = road.local_coordinates(wheel_x, wheel_y)
    over = np.flatnonzero(sign * lateral >= 0.5 * lane_width)
    return t[over[0]] if over.size else math.inf


@pytest.mark.parametrize(
    ("s", "lateral", "heading_error", "extra_curvature"),
    [(100.0, 0.2, 0.004, 0.0), (450.0, -0.3, -0.006, 0.0008), (450.0, 0.4, 0.0, -0.001)],
    ids=["straight", "left-curve-drifting-right", "left-curve-drifting-out"],
)
@pytest.mark.parametrize("lane_width", [3.0, 5.0])
def test_uncertainty_paths_have_curvature_kappa_plus_minus_lambda_and_end_at_the_boundary(
    short_road, s, lateral, heading_error, extra_curvature, lane_width
):
    state = _state_on(short_road, s, lateral, heading_error, 36.1, extra_curvature)
    left, right = scene.uncertainty_paths(**state, lane_width=lane_width, horizon=5.0, points=60)
    kappa = state["yaw_rate"] / state["speed"]
    _, details = tlc_torque(
        lateral, heading_error, 36.1, kappa, state["road_curvature"], lane_width, details=True
    )
    for path, sign in ((left, 1.0), (right, -1.0)):
        expected_curvature = kappa + sign * TLC_PARAMS.curvature_uncertainty
        assert path.curvature == pytest.approx(expected_curvature)
        np.testing.assert_allclose(_menger_curvature(path.centre), expected_curvature, rtol=1e-5)
        assert path.tlc == pytest.approx(details[f"tlc_{path.side}"])
        assert path.duration == path.tlc  # all well inside the 5 s horizon here
        # The path's wheel ends exactly on its boundary (road curvature is constant there).
        _, end_lateral = short_road.local_coordinates(*path.wheel[-1, :2])
        assert end_lateral == pytest.approx(sign * 0.5 * lane_width, abs=1e-7)
        # ... and a brute-force simulation of the body crosses there too.
        crossing = _brute_force_crossing(
            short_road, state, expected_curvature, path.side, lane_width
        )
        assert crossing == pytest.approx(path.tlc, abs=2e-4)
        np.testing.assert_allclose(path.centre[0, :2], [state["x"], state["y"]])
        assert f"TLC {path.side} {path.tlc:.2f} s" == path.label


def test_paths_stop_at_the_horizon_and_label_it(short_road):
    state = _state_on(short_road, 100.0, 0.0, 0.0, 36.1, 0.0)
    left, right = scene.uncertainty_paths(**state, lane_width=5.0, horizon=0.1)
    for path in (left, right):
        assert path.tlc > 0.1
        assert path.duration == 0.1
        travelled = np.sum(np.linalg.norm(np.diff(path.centre[:, :2], axis=0), axis=1))
        assert travelled == pytest.approx(36.1 * 0.1, rel=1e-3)
        assert path.label == f"TLC {path.side} > 0.1 s"


def test_standing_still_never_crosses(short_road):
    state = _state_on(short_road, 100.0, 0.0, 0.0, 0.0, 0.0)
    left, _ = scene.uncertainty_paths(**state, lane_width=3.0)
    assert math.isinf(left.tlc)
    assert left.label == "TLC left ∞"
    np.testing.assert_allclose(left.centre[:, :2], [[state["x"], state["y"]]] * len(left.centre))


def test_scene_frame_from_a_telemetry_row(short_road):
    state = _state_on(short_road, 300.0, 0.1, 0.002, 30.0, 0.0)
    row = {
        **state,
        "t": 4.5,
        "s": 300.0,
        "lane_width": 3.0,
        "tlc": 2.0,
        "guidance_torque": -0.3,
        "steering_wheel_angle": 0.01,
    }
    frame = scene.scene_frame(row)
    assert (frame.x, frame.y) == pytest.approx((state["x"], state["y"]))
    assert frame.yaw == pytest.approx(state["yaw"])
    assert frame.t == 4.5 and frame.lane_width == 3.0
    text = scene.readout_markdown(frame, short_road.length)
    assert "108.0 km/h" in text and "+0.10 m" in text and "-0.30 N·m" in text
    del row["yaw"]
    with pytest.raises(ValueError, match="yaw"):
        scene.scene_frame(row)


def test_trail_keeps_spacing_and_capacity():
    trail = scene.Trail(spacing=2.0, capacity=5)
    kept = [trail.add(0.5 * i, 0.0) for i in range(40)]
    assert sum(kept) == 10
    points = trail.points()
    assert points.shape == (5, 3)
    np.testing.assert_allclose(np.diff(points[:, 0]), 2.0)
    assert points[-1, 0] == 18.0
    with pytest.raises(ValueError):
        scene.Trail(spacing=0.0)


def test_decimated_path_keeps_one_point_per_spacing_and_the_last():
    x = np.linspace(0.0, 101.0, 2000)
    points = scene.decimate_path(x, np.zeros_like(x), spacing=5.0)
    gaps = np.diff(points[:-1, 0])
    assert np.all(gaps >= 5.0 - 0.06) and np.all(gaps <= 5.0 + 0.06)
    assert points[-1, 0] == 101.0 and points[0, 0] == 0.0


def test_boxes_are_closed_with_outward_faces():
    bases = np.array([[0.0, 0.0, 0.0], [10.0, -3.0, 0.5]])
    vertices, faces = scene.boxes_mesh(bases, [0.3, -1.2], size=(0.2, 0.1, 1.5))
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    # Divergence theorem: Σ a·(b × c)/6 over outward faces is the enclosed volume.
    volume = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0
    assert volume == pytest.approx(2 * 0.2 * 0.1 * 1.5)
    # Each box alone is closed: every edge is used once in each direction.
    for box in range(2):
        f = faces[12 * box : 12 * (box + 1)]
        edges = {(int(f[i, j]), int(f[i, (j + 1) % 3])) for i in range(12) for j in range(3)}
        assert len(edges) == 36 and all((q, p) in edges for p, q in edges)
    np.testing.assert_allclose(vertices[:8, 2].min(), 0.0)
    np.testing.assert_allclose(vertices[8:, 2].max(), 2.0)


def test_delineator_posts_stand_beside_both_edges(short_road):
    _, _, bases = scene.delineator_posts(short_road, 3.0, spacing=50.0, clearance=1.0)
    count = int(short_road.length // 50.0) + 1
    assert bases.shape == (2 * count, 3)
    s, lateral = short_road.local_coordinates(bases[:, 0], bases[:, 1])
    np.testing.assert_allclose(lateral[:count], 2.5, atol=1e-8)
    np.testing.assert_allclose(lateral[count:], -2.5, atol=1e-8)
    np.testing.assert_allclose(s[:count], 50.0 * np.arange(count), atol=1e-7)


def test_display_chunks_hold_the_whole_road_once_inside_their_circles(paper_road):
    """The participant screens' road in chunks: together exactly the triangles of the whole
    road's meshes (compared as sets of corner coordinates), each chunk about 100 m long and
    every vertex inside its chunk's bounding circle, which the page's culling relies on."""
    from backend.viewer.display import display_scene

    data = display_scene(paper_road, 3.0)
    half = 1.5
    whole = [
        scene.road_surface(paper_road, 3.0),
        scene.lane_marking(paper_road, half),
        scene.lane_marking(paper_road, -half),
        scene.delineator_posts(paper_road, 3.0)[:2],
    ]
    assert [layer["name"] for layer in data["layers"]] == [
        "road_surface", "left_edge", "right_edge", "posts"
    ]  # fmt: skip

    def triangles(vertices, faces) -> set:
        corners = np.round(np.asarray(vertices).reshape(-1, 3), 3)[np.asarray(faces).reshape(-1, 3)]
        return {tuple(map(tuple, triangle)) for triangle in corners}

    lengths = []
    for layer, (vertices, faces) in enumerate(whole):
        chunked = [triangles(c["vertices"], c["layers"][layer]) for c in data["chunks"]]
        assert sum(map(len, chunked)) == len(faces)  # no triangle twice
        assert set().union(*chunked) == triangles(vertices, faces)
    for chunk in data["chunks"]:
        points = np.asarray(chunk["vertices"]).reshape(-1, 2 + 1)[:, :2]
        assert np.linalg.norm(points - chunk["centre"], axis=1).max() <= chunk["radius"]
        lengths.append(chunk["s"][1] - chunk["s"][0])
    assert data["chunks"][0]["s"][0] == 0.0 and data["chunks"][-1]["s"][1] == paper_road.length
    assert all(a["s"][1] == b["s"][0] for a, b in itertools.pairwise(data["chunks"]))
    assert min(lengths) >= 90.0 and max(lengths) <= 110.0


def test_display_outlines_bound_the_flat_layers_triangles(paper_road):
    """Each chunk's outline of a flat layer (what the 2D canvas fills) runs through every
    vertex of that layer once and encloses the area of its triangles (shoelace formula over
    the outline against the triangles' own areas), counter-clockwise from above."""
    from backend.viewer.display import display_scene

    data = display_scene(paper_road, 3.0)
    flat = len(data["layers"]) - 1  # the posts stand up: no outline
    for chunk in data["chunks"]:
        points = np.asarray(chunk["vertices"]).reshape(-1, 3)[:, :2]
        assert len(chunk["outlines"]) == flat
        for layer, outline in enumerate(chunk["outlines"]):
            faces = np.asarray(chunk["layers"][layer]).reshape(-1, 3)
            assert sorted(outline) == sorted(set(faces.ravel().tolist()))
            x, y = points[outline].T
            area = 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
            a, b, c = (points[faces[:, k]] for k in range(3))
            u, v = b - a, c - a
            triangles = 0.5 * (u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0])
            assert np.all(triangles > 0.0)
            assert area == pytest.approx(float(triangles.sum()), rel=1e-6)


def test_display_posts_list_each_posts_corners(paper_road):
    """Each chunk's ``posts`` are the corners of its posts, one box each: together exactly
    the vertices of the posts layer's triangles, eight per post, and each post's triangles
    use only its own corners."""
    from backend.viewer.display import display_scene

    data = display_scene(paper_road, 3.0)
    total = 0
    for chunk in data["chunks"]:
        faces = np.asarray(chunk["layers"][-1]).reshape(-1, 12, 3)
        assert len(chunk["posts"]) == len(faces)
        for corners, post in zip(chunk["posts"], faces, strict=True):
            assert len(corners) == 8 and sorted(corners) == sorted(set(post.ravel().tolist()))
        total += len(faces)
    assert total == 2 * (int(paper_road.length // 50.0) + 1)
