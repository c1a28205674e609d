"""The floor fit knows when it does not know (issue 21): a plausible floor is accepted with its
uncertainty (simulated rooms through every sensor preset), an implausible plane is refused (a rolled
camera, a wall only, the real ROS bags of a robot's head camera that sees no floor)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from occlupose.camera import Camera
from occlupose.cli import main
from occlupose.io.placement import CameraPose, FloorFit, estimate_floor, floor_problem, place_camera
from occlupose.sim.render import Primitives, render
from occlupose.sim.sensor import apply_sensor
from occlupose.sim.sensor_models import SENSOR_PRESETS

REAL = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "real" / "tue_people_recognition"
BAGS = sorted(REAL.glob("*.bag"))
INFO_TOPIC = "/hero/head_rgbd_sensor/rgb/camera_info"
needs_bags = pytest.mark.skipif(not BAGS, reason=f"the real ROS bags are not at {REAL} (../shared/data is a developer resource)")


def _room_view(sensor: str, pose: CameraPose, seed: int = 0, room=(6.0, 5.0, 2.6)):
    """A room with a table and a cupboard, seen by ``sensor`` from ``pose``: ``(camera, depth_m)``."""
    model = SENSOR_PRESETS[sensor]
    camera = Camera("c", model.intrinsics, pose.T_world_camera())
    boxes = [(3.0, 2.0, 0.375, 0.6, 0.4, 0.375, 0.3), (5.6, 1.0, 0.9, 0.3, 0.5, 0.9, 0.0)]
    clean = render(camera, Primitives.build(room=(0.0, 0.0, 0.0, *room), boxes=boxes, box_ids=[1, 2]))
    return camera, apply_sensor(clean.depth_m, model, np.random.default_rng(seed), clean.normal_camera)


def _angles(T_world_camera):
    up = T_world_camera[2, :3]
    return T_world_camera[2, 3], math.degrees(-math.asin(up[2])), math.degrees(math.atan2(-up[0], -up[1]))


@pytest.mark.parametrize("sensor", sorted(SENSOR_PRESETS))
@pytest.mark.parametrize("pose", [CameraPose(0.2, 0.3, 2.3, 35.0, 30.0, 0.0), CameraPose(0.2, 2.5, 1.0, 0.0, 8.0, 3.0)],
                         ids=["high-corner", "low-level"])
def test_a_floor_in_view_is_found_with_an_honest_uncertainty(sensor, pose):
    camera, depth = _room_view(sensor, pose)
    placed, how = place_camera(camera, depth)
    assert how.known and how.source == "floor", str(how)
    height, pitch, roll = _angles(placed.T_world_camera)
    errors = np.abs(np.array([height - pose.z_m, pitch - pose.pitch_deg, roll - pose.roll_deg]))
    assert errors[0] < 0.03 and errors[1] < 1.0 and errors[2] < 1.0, (errors, how.floor.spread)
    # the stated +- spread is the size of the error, not a decoration: within twice it, or 1 cm / 0.3 deg
    assert (errors <= np.maximum(2 * np.array(how.floor.spread), (0.01, 0.3, 0.3))).all(), (errors, how.floor.spread)
    assert f"{height:.3f} m high (+-{how.floor.spread[0]:.3f})" in str(how)
    assert how.floor.under_share < 0.01 and how.floor.area_share > 0.1


def test_a_rolled_camera_or_a_wall_only_is_refused():
    camera, depth = _room_view("kinect_v1", CameraPose(0.2, 0.3, 2.0, 35.0, 30.0, 35.0))
    estimate = estimate_floor(camera, depth)
    assert abs(estimate.roll_deg - 35.0) < 1.0  # a floor, but no upright camera sees it so
    assert floor_problem(estimate) == "the best plane would roll the camera 35 deg, more than the 20 deg an upright camera allows"
    assert floor_problem(estimate, FloorFit(max_roll_deg=40.0)) is None
    camera, depth = _room_view("kinect_v1", CameraPose(5.0, 2.5, 1.3, 0.0, -10.0, 0.0))  # 1 m from a wall, looking up
    with pytest.warns(UserWarning, match="no floor in view"):
        placed, how = place_camera(camera, depth)
    assert not how.known and "pass --camera-pose" in str(how) and how.floor is None


def test_a_table_top_with_the_floor_seen_beyond_it_is_no_floor():
    """Nothing is seen through a floor: a camera 1.3 m high over a 2 x 2.4 m table, the floor seen only beyond
    it; the table top is the lowest large plane (0.55 m under the camera), but 1.4 % of the readings are under it."""
    model = SENSOR_PRESETS["kinect_v2"]
    camera = Camera("c", model.intrinsics, CameraPose(0.3, 2.5, 1.3, 0.0, 30.0, 0.0).T_world_camera())
    prims = Primitives.build(room=(0.0, 0.0, 0.0, 6.0, 5.0, 2.6), boxes=[(1.5, 2.5, 0.375, 1.0, 1.2, 0.375, 0.0)],
                             box_ids=[1])
    clean = render(camera, prims)
    depth = apply_sensor(clean.depth_m, model, np.random.default_rng(0), clean.normal_camera)
    estimate = estimate_floor(camera, depth)
    assert abs(estimate.height_m - 0.55) < 0.02 and 0.01 < estimate.under_share < 0.03
    assert floor_problem(estimate).startswith("the best plane has 1.4% of the readings well under it")
    with pytest.warns(UserWarning, match="no floor in view"):
        assert not place_camera(camera, depth)[1].known


@needs_bags
@pytest.mark.parametrize("bag", BAGS, ids=[b.stem for b in BAGS])
def test_the_real_head_camera_bags_have_no_floor_in_view(bag, tmp_path, capsys):
    """The README of ../shared/data/real: a robot's head camera, about 1.0-1.4 m high, the floor not in view.
    Before issue 21 the fit gave 1.65-2.15 m, pitched 43-68 deg and rolled 38-64 deg, with no warning."""
    assert main(["info", str(bag), "--info-topic", INFO_TOPIC]) == 0
    text = capsys.readouterr().out
    assert "1 frames at 30 fps (RosbagReader)" in text
    assert "640x480, fx 537.032 fy 537.564 cx 320.66 cy 227.698" in text and "at an unknown place" in text
    assert "camera pose unknown: no floor in view of the first frame (" in text and "pass --camera-pose" in text
    out = tmp_path / "poses.jsonl"
    assert main(["track", str(bag), "--info-topic", INFO_TOPIC, "--out", str(out), "--quiet"]) == 2
    assert "tracking needs the camera's pose, and it is unknown: no floor in view" in capsys.readouterr().err
    assert not out.exists()
    # with the pose given (a head camera 1.2 m high, pitched 10 deg down), the frame is read and tracked
    pose = ["--camera-pose", "0,0,1.2,0,10,0"]
    assert main(["track", str(bag), "--info-topic", INFO_TOPIC, "--out", str(out), "--quiet", *pose]) == 0
    assert [json.loads(line)["frame"] for line in out.read_text().splitlines()] == [0]
    assert "1 frames in" in capsys.readouterr().out
