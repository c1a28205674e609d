"""The simulator end to end: scenarios to recordings with ground truth, and the realism checks
that need whole scenes (issue 3)."""

from __future__ import annotations

import numpy as np
import pytest

from occlupose.io import SequenceReader, read_depth_png
from occlupose.joints import JOINT_INDEX
from occlupose.sim.scenario import parse_scenario
from occlupose.sim.simulate import Simulation, simulate
from occlupose.sim.skeleton import SIM_INDEX

ROOM = {"size_m": [6.0, 5.0, 2.8]}
CAMERA = {"name": "kinect", "sensor": "kinect_v1", "position_m": [3.0, 0.25, 1.9], "look_at_m": [3.0, 3.4, 0.8]}


def seated_behind_table(duration_s=1.0, table="desk"):
    return parse_scenario({
        "name": "seated", "duration_s": duration_s, "seed": 4, "room": ROOM, "cameras": [CAMERA],
        "furniture": [{"type": "couch", "name": "couch", "position_m": [3.0, 4.45]},
                      {"type": table, "name": "table", "position_m": [3.0, 3.3], "size_m": [1.4, 0.7, 0.75]}],
        "people": [{"id": 1, "segments": [{"motion": "sit_still", "seat": "couch", "params": {"duration_s": duration_s}}]}],
    })


def walker(duration_s=1.0, seed=5, cameras=(CAMERA,)):
    return parse_scenario({
        "name": "walker", "duration_s": duration_s, "seed": seed, "room": ROOM, "cameras": list(cameras),
        "furniture": [{"type": "box", "position_m": [3.0, 2.6], "size_m": [1.0, 0.4, 0.45]}],
        "people": [{"id": 7, "segments": [{"motion": "walk", "position_m": [2.0, 3.2], "params": {"path_m": [[0, 0], [2.0, 0]]}}]}],
    })


def test_a_seated_person_behind_a_table_has_hidden_legs_and_a_visible_head():
    sim = Simulation(seated_behind_table())
    truth = sim.render_frame(10)
    visible = truth.joints_visible[0, 0]
    for joint in ("left_knee", "right_knee", "left_foot", "right_foot"):
        assert not visible[SIM_INDEX[joint]], joint
    for joint in ("head", "neck", "left_shoulder", "right_shoulder"):
        assert visible[SIM_INDEX[joint]], joint
    pelvis = sim.positions[10, 0, [SIM_INDEX["left_hip"], SIM_INDEX["right_hip"]]].mean(axis=0)
    assert pelvis[2] == pytest.approx(0.42 + 0.08, abs=0.02)  # on the couch's seat


def test_behind_an_open_table_the_knees_are_hidden_but_the_feet_show_between_its_legs():
    visible = Simulation(seated_behind_table(table="table")).render_frame(10).joints_visible[0, 0]
    assert not visible[SIM_INDEX["left_knee"]] and not visible[SIM_INDEX["right_knee"]]
    assert visible[SIM_INDEX["left_foot"]] or visible[SIM_INDEX["right_foot"]]
    assert visible[SIM_INDEX["head"]]


def test_simulate_writes_a_native_sequence_with_masks_and_ground_truth(tmp_path):
    out = simulate(walker(), tmp_path / "seq", progress=False)
    reader = SequenceReader(out)
    assert len(reader) == 30 and reader.info.grid.resolution_m == 0.05
    frame = reader.frame(15)
    truth = reader.groundtruth()
    assert truth.person_ids == (7,)
    mask = read_depth_png(out / "masks" / "kinect" / "000015.png", (480, 640))
    assert set(np.unique(mask)) == {0, 7}
    person = mask == 7
    assert person.sum() > 2000 and (frame.depth_m["kinect"][person] > 0).all()
    # the person's pixels back-project near the ground-truth skeleton
    camera = reader.cameras[0]
    v, u = np.nonzero(person)
    points = camera.backproject(np.column_stack([u, v]).astype(float), frame.depth_m["kinect"][person])
    torso = truth.positions_m[15, 0, JOINT_INDEX["torso"]]
    assert np.median(np.linalg.norm(points[:, :2] - torso[:2], axis=1)) < 0.25
    rows = (out / "groundtruth" / "joint_visibility.csv").read_text().splitlines()
    assert rows[0] == "frame,person,joint,camera,visible" and len(rows) == 1 + 30 * 15
    assert (out / "scenario.json").exists()


def test_the_same_seed_gives_the_same_frames_and_another_seed_does_not():
    a, b, c = Simulation(walker(seed=5)), Simulation(walker(seed=5)), Simulation(walker(seed=6))
    fa, fb, fc = a.render_frame(12), b.render_frame(12), c.render_frame(12)
    np.testing.assert_array_equal(fa.depth_m["kinect"], fb.depth_m["kinect"])
    assert not np.array_equal(fa.depth_m["kinect"], fc.depth_m["kinect"])


def test_two_cameras_see_what_one_cannot():
    side = {"name": "side", "sensor": "kinect_v2", "position_m": [5.75, 3.2, 1.9], "look_at_m": [2.5, 3.2, 0.6]}
    sim = Simulation(walker(cameras=(CAMERA, side)))
    truth = sim.render_frame(10)
    assert truth.depth_m["side"].shape == (424, 512)
    feet = [SIM_INDEX["left_foot"], SIM_INDEX["right_foot"]]
    assert truth.joints_visible[1, 0, feet].any()  # the side camera sees a foot over the low box


def test_a_camera_looking_at_nothing_is_refused():
    from occlupose.sim.scenario import ScenarioError

    up = dict(CAMERA, look_at_m=[3.0, 0.3, 2.7])  # at the ceiling right above it
    with pytest.raises(ScenarioError, match="looks at nothing"):
        Simulation(walker(cameras=(up,)))


def test_the_example_scenario_in_the_readme_loads_and_renders(tmp_path):
    from pathlib import Path

    from occlupose.sim.scenario import load_scenario

    scenario = load_scenario(Path(__file__).resolve().parents[1] / "examples" / "living_room.toml")
    assert scenario.n_frames == 600 and [f.kind for f in scenario.furniture] == ["couch", "desk", "chair"]
    sim = Simulation(scenario)
    seated = sim.render_frame(300).joints_visible[0, 0]  # 10 s: on the couch behind the desk
    assert seated[SIM_INDEX["head"]] and not seated[SIM_INDEX["left_knee"]]
    steps = np.linalg.norm(np.diff(sim.positions, axis=0), axis=-1)
    assert steps.max() < 0.35


def test_a_camera_with_its_own_image_size_gets_the_sensor_noise_on_that_image():
    """Explicit intrinsics (here 320x240) used to fail against the sensor model's own 640x480."""
    scenario = parse_scenario({
        "name": "small", "duration_s": 0.2, "seed": 1, "room": {"size_m": [6.0, 5.0, 2.8]},
        "cameras": [{"name": "kinect", "position_m": [3.0, 0.25, 1.9], "look_at_m": [3.0, 3.4, 0.8],
                     "fx": 262.5, "fy": 262.5, "cx": 159.5, "cy": 119.5, "width": 320, "height": 240}],
        "people": [{"segments": [{"motion": "walk", "position_m": [2.0, 3.2], "params": {"path_m": [[0, 0], [2.0, 0]]}}]}],
    })
    truth = Simulation(scenario).render_frame(0)
    depth = truth.depth_m["kinect"]
    assert depth.shape == (240, 320) and (depth > 0).mean() > 0.9
    assert (truth.masks["kinect"] == 1).sum() > 100  # the person is in it
