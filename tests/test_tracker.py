"""Stage 3 wiring: occlusion state machine, still-person feedback, the tracker's rules, tracker runs."""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from occlupose.body import N_PARTS, PART_NAMES, BodyShape, forward_kinematics, neutral_pose, part_spheres
from occlupose.camera import Camera, Intrinsics
from occlupose.grid import GridBox, OccupancyGrid
from occlupose.labelling import Labeller
from occlupose.occlusion import JOINT_PART, PartVisibility, spheres_seen
from occlupose.scene import Blob, Box, Scene
from occlupose.body import LIMB_DOFS
from occlupose.lifecycle import acquisition, recovery
from occlupose.lifecycle.acquisition import velocity, walking_heading
from occlupose.lifecycle.sizing import GROW_FRAMES, BodySize, initial_body
from occlupose.person import PersonTracker, floor_leg_angles, label_crown
from occlupose.scoring import CROWN_MARGIN_M, Scorer, active_dofs, crown_shortfall, floor_penetration, state_model
from occlupose.tracker import Tracker, TrackerConfig

CAM = Camera.look_at("cam", Intrinsics(160.0, 160.0, 79.5, 59.5, 160, 120), eye=(0.0, -2.9, 2.0), target=(0.0, 1.0, 0.7))
ROOM = (Box((-3, -3, -0.1), (3, 3, 0.0), "floor"), Box((-3, 3, 0), (3, 3.1, 3), "wall"))
BOX = GridBox((-3, -3, 0), (3, 3, 3), 0.05)


def grid_seeing(scene_boxes, frames=3):
    grid = OccupancyGrid(BOX, [CAM])
    depth = Scene((CAM,), scene_boxes).render(0)
    for _ in range(frames):
        grid.update(depth)
    return grid


def test_a_body_in_the_open_is_visible_and_behind_a_wall_is_hidden():
    shape = BodyShape()
    pose = neutral_pose((0.0, 0.5, shape.standing_pelvis_height_m), -np.pi / 2)  # facing the camera
    open_room = grid_seeing(ROOM)
    state = PartVisibility().update(pose, shape, open_room)
    assert state.visible.all() and not state.paused
    screen = ROOM + (Box((-1.5, -0.3, 0.0), (1.5, -0.2, 2.5), "screen"),)  # a tall wall between camera and body
    state = PartVisibility().update(pose, shape, grid_seeing(screen))
    assert not state.visible.any() and state.paused


def test_legs_behind_a_low_wall_are_hidden_and_their_children_follow():
    shape = BodyShape()
    pose = neutral_pose((0.0, 0.5, shape.standing_pelvis_height_m), -np.pi / 2)
    low = ROOM + (Box((-1.5, -0.3, 0.0), (1.5, -0.2, 0.8), "low wall"),)
    machine = PartVisibility()
    state = machine.update(pose, shape, grid_seeing(low))
    names = dict(zip(PART_NAMES, state.visible))
    assert names["torso"] and names["head"]
    assert not names["left_shin"] and not names["right_shin"]
    # a hidden parent hides its child (inheritance, paper III-D)
    for part in range(N_PARTS):
        parent = (-1, 0, 0, 2, 0, 4, 0, 6, 0, 8)[part]
        if parent >= 0 and not state.visible[parent]:
            assert not state.visible[part]
    # back in the open: the shins are visible again and flagged as reappeared
    state = machine.update(pose, shape, grid_seeing(ROOM))
    assert state.visible.all() and state.reappeared[PART_NAMES.index("left_shin")]
    assert len(JOINT_PART) == 15 and state.joints.all()


def test_a_torso_hidden_below_a_seen_head_pauses():
    """The paper (III-D): a hidden torso pauses the person, its children follow it, even with the head
    seen over a chest-high wall (tracking the torso through the head lost: docs/decisions.md)."""
    shape = BodyShape()
    pose = neutral_pose((0.0, 0.5, shape.standing_pelvis_height_m), -np.pi / 2)
    chest_high = grid_seeing(ROOM + (Box((-1.5, -0.3, 0.0), (1.5, -0.2, 1.5), "chest-high wall"),))
    paper = PartVisibility().update(pose, shape, chest_high)
    assert paper.paused and not paper.visible.any()


def test_pixels_without_a_reading_hide_nothing_when_given_as_blank():
    """Ours: a part is hidden only behind a measured surface; where the sensor read nothing from the
    person (dark clothing) the cells are unseen, and the paper's test would hide the part."""
    shape = BodyShape()
    pose = neutral_pose((0.0, 0.5, shape.standing_pelvis_height_m), -np.pi / 2)
    depth = Scene((CAM,), ROOM).render(0)
    body = Scene((CAM,), ROOM + (Box((-0.4, 0.3, 0.0), (0.4, 0.7, 1.9), "person"),)).render(0)
    dark = np.where(np.abs(body["cam"] - depth["cam"]) > 0.05, 0.0, depth["cam"])  # the person's pixels read nothing
    grid = OccupancyGrid(BOX, [CAM])
    for _ in range(3):
        grid.update({"cam": dark})
    paper = PartVisibility().update(pose, shape, grid)
    ours = PartVisibility().update(pose, shape, grid, unknown={"cam": dark <= 0})
    assert paper.paused and not ours.paused and ours.visible.all()
    screened = grid_seeing(ROOM + (Box((-1.5, -0.3, 0.0), (1.5, -0.2, 2.5), "screen"),))
    behind = PartVisibility().update(pose, shape, screened, unknown={"cam": np.zeros(CAM.shape, bool)})
    assert behind.paused  # a measured surface in front still hides


def test_spheres_are_read_unread_or_seen_past():
    """spheres_read: a sphere is read where its pixel measured a surface no farther than its back,
    unread where no camera holding it read anything, and neither where the pixel saw past it."""
    from occlupose.occlusion import spheres_read

    shape = BodyShape()
    pose = neutral_pose((0.0, 0.5, shape.standing_pelvis_height_m), -np.pi / 2)
    spheres = part_spheres(forward_kinematics(pose[None], shape).segments, shape.radii(), 5)[0]
    body = Scene((CAM,), ROOM + (Box((-0.4, 0.3, 0.0), (0.4, 0.7, 1.9), "person"),)).render(0)["cam"]
    empty = Scene((CAM,), ROOM).render(0)["cam"]
    read, unread = spheres_read(spheres, [CAM], {"cam": body})
    assert read.all() and not unread.any()  # the box stands where the body is: every sphere is read
    read, unread = spheres_read(spheres, [CAM], {"cam": np.zeros(CAM.shape)})
    assert unread.all() and not read.any()  # nothing read anywhere
    read, unread = spheres_read(spheres, [CAM], {"cam": empty})
    assert not read.any() and not unread.any()  # the wall behind: seen past the body
    other = Camera.look_at("other", CAM.intrinsics, eye=(0.0, 3.5, 2.0), target=(0.0, 0.0, 0.7))
    read, unread = spheres_read(spheres, [CAM, other], {"cam": np.zeros(CAM.shape), "other": np.zeros(CAM.shape)})
    assert unread.all()
    behind = Camera.look_at("behind", CAM.intrinsics, eye=(0.0, -2.9, 2.0), target=(0.0, -6.0, 0.7))  # looks away
    read, unread = spheres_read(spheres, [behind], {"behind": np.zeros(CAM.shape)})
    assert not unread.any()  # in no image: not unread


def test_a_leg_more_unread_than_read_is_not_searched():
    """PersonTracker._unread_legs: both parts of a leg whose spheres meet no reading are flagged; a
    leg the sensor reads is not."""
    shape = BodyShape()
    config = TrackerConfig()
    person = SimpleNamespace(config=config, cameras=[CAM], shape=shape,
                             pose=neutral_pose((0.0, 0.5, shape.standing_pelvis_height_m), -np.pi / 2))
    body = Scene((CAM,), ROOM + (Box((-0.4, 0.3, 0.0), (0.4, 0.7, 1.9), "person"),)).render(0)["cam"]
    assert not PersonTracker._unread_legs(person, {"cam": body}).any()
    trousers = body.copy()
    rows = np.arange(CAM.shape[0])[:, None] * np.ones(CAM.shape[1])[None]
    segments = forward_kinematics(person.pose[None], shape).segments[0]
    pelvis_row = CAM.project(segments[0, 0][None])[0][0, 1]  # the torso's proximal end
    trousers[rows > pelvis_row] = 0.0  # everything below the pelvis reads nothing
    flags = PersonTracker._unread_legs(person, {"cam": trousers})
    legs = [PART_NAMES.index(n) for n in ("left_thigh", "left_shin", "right_thigh", "right_shin")]
    assert flags[legs].all() and not np.delete(flags, legs).any()


def test_floor_penetration_counts_what_is_under_the_floor():

    shape = BodyShape()
    radii = shape.radii()
    standing = forward_kinematics(neutral_pose((0.0, 0.0, shape.standing_pelvis_height_m), 0.0)[None], shape).segments
    sunk = standing - np.array([0.0, 0.0, 0.2])
    assert floor_penetration(standing, radii)[0] == pytest.approx(0.0, abs=0.05)
    lowest = np.minimum(sunk[0, :, 0, 2] - radii[:, 0], sunk[0, :, 1, 2] - radii[:, 1])
    expected = np.sum(np.maximum(-lowest, 0.0) ** 2) / 0.01
    assert floor_penetration(sunk, radii)[0] == pytest.approx(expected) and expected > 5
    assert floor_penetration(sunk, radii, floor_z=-0.5)[0] == 0.0


def test_crown_shortfall_counts_how_far_the_body_stays_under_the_crown():
    shape = BodyShape()
    radii = shape.radii()
    standing = forward_kinematics(neutral_pose((0.0, 0.0, shape.standing_pelvis_height_m), 0.0)[None], shape).segments
    top = np.max(np.maximum(standing[0, :, 0, 2] + radii[:, 0], standing[0, :, 1, 2] + radii[:, 1]))
    assert top == pytest.approx(shape.standing_height_m, abs=0.03)  # the head's cap is the crown
    assert crown_shortfall(standing, radii, top - 0.3)[0] == 0.0  # one-sided: a body above the crown costs nothing here
    assert crown_shortfall(standing, radii, top + CROWN_MARGIN_M)[0] == 0.0  # within the margin: nothing
    assert crown_shortfall(standing, radii, top + CROWN_MARGIN_M + 0.2)[0] == pytest.approx(4.0)  # 20 cm more: (0.2 / 0.1)^2
    sunk = standing - np.array([0.0, 0.0, 0.4])
    assert crown_shortfall(np.concatenate([standing, sunk]), radii, top).tolist() == pytest.approx([0.0, 9.0])


def test_label_crown_is_the_top_of_the_labels_points_near_the_body():
    """A person (a 1.75 m capsule) and a 2.0 m post 0.8 m beside them, both in the label: the crown
    near the person is their top, not the post's; near nothing it is None."""
    person = Blob((0.0, 1.0), (0.0, 1.0), 0, 1)
    post = Blob((0.8, 1.0), (0.8, 1.0), 0, 1, height_m=2.0, radius_m=0.1)
    empty = Scene((CAM,), ROOM, (), n_frames=1).render(0)[CAM.name]
    depth = Scene((CAM,), ROOM, (person, post), n_frames=1).render(0)[CAM.name]
    masks = {CAM.name: np.where(np.abs(depth - empty) > 0.05, 3, 0)}
    crown = label_crown([CAM], {CAM.name: depth}, masks, 3, (0.0, 1.0))
    assert crown == pytest.approx(1.75, abs=0.05)
    assert label_crown([CAM], {CAM.name: depth}, masks, 3, (0.8, 1.0)) == pytest.approx(2.0, abs=0.05)
    assert label_crown([CAM], {CAM.name: depth}, masks, 3, (-2.0, 1.0)) is None  # no point of the label near
    assert label_crown([CAM], {CAM.name: depth}, masks, 4, (0.0, 1.0)) is None  # another label


def test_spheres_are_seen_through_any_camera():
    shape = BodyShape()
    pose = neutral_pose((0.0, 0.5, shape.standing_pelvis_height_m), 0.0)
    spheres = part_spheres(forward_kinematics(pose[None], shape).segments, shape.radii(), 5)[0]
    assert spheres_seen(spheres, grid_seeing(ROOM)).mean() > 0.8


def test_holding_a_still_blob_keeps_it_labelled_past_the_psi_time():
    blob = Blob((-0.5, 0.5), (0.0, 0.5), start_frame=0, end_frame=10)  # walks 10 frames, then stands still
    scene = Scene((CAM,), ROOM, (blob,), n_frames=200)
    held, free = OccupancyGrid(BOX, [CAM]), OccupancyGrid(BOX, [CAM])
    seen = {"held": 0, "free": 0}
    labellers = {"held": Labeller(), "free": Labeller()}
    for frame in range(200):
        depth = scene.render(frame)
        for name, grid in (("held", held), ("free", free)):
            grid.update(depth)
            if labellers[name].step(grid, depth).labels:
                seen[name] = frame
        a, b = blob.segment_at(frame)
        held.hold_moving(np.linspace(a, b, 8), np.full(8, blob.radius_m + 0.05))
    assert seen["free"] < 120  # without feedback the still blob fades (the hazard of issue 2)
    assert seen["held"] == 199  # with it, it stays a label


def test_the_tracker_runs_and_the_same_seed_gives_the_same_poses():
    blob = Blob((-1.0, 0.5), (1.0, 0.5), start_frame=0, end_frame=20, height_m=1.75, radius_m=0.2)
    scene = Scene((CAM,), ROOM, (blob,), n_frames=14)
    config = TrackerConfig(n_particles=40, n_layers=2)
    runs = []
    for _ in range(2):
        tracker = Tracker([CAM], BOX, config, seed=3)
        runs.append([tracker.step(scene.render(f), f) for f in range(14)])
    people = [p for frame in runs[0] for p in frame.people]
    assert people and all(p.joints_m.shape == (15, 3) and p.pose.shape == (25,) for p in people)
    for a, b in zip(runs[0], runs[1]):
        for pa, pb in zip(a.people, b.people):
            np.testing.assert_array_equal(pa.pose, pb.pose)


def test_cli_track_writes_one_json_line_per_frame(tmp_path, capsys):
    import json

    from occlupose.cli import main
    from occlupose.sim.scenario import parse_scenario
    from occlupose.sim.simulate import simulate

    scenario = parse_scenario({
        "name": "w", "duration_s": 1.0, "seed": 1, "room": {"size_m": [6.0, 5.0, 2.8]},
        "cameras": [{"name": "kinect", "position_m": [3.0, 0.25, 1.9], "look_at_m": [3.0, 3.4, 0.8]}],
        "people": [{"segments": [{"motion": "walk", "position_m": [2.0, 3.2], "params": {"path_m": [[0, 0], [2.0, 0]]}}]}],
    })
    seq = simulate(scenario, tmp_path / "seq", progress=False)
    out = tmp_path / "poses.jsonl"
    assert main(["track", str(seq), "--out", str(out), "--particles", "30", "--layers", "2", "--quiet"]) == 0
    lines = [json.loads(line) for line in out.read_text().splitlines()]
    assert [line["frame"] for line in lines] == list(range(30))
    tracked = [p for line in lines for p in line["people"]]
    assert tracked and len(tracked[-1]["joints"]) == 15 and len(tracked[-1]["pose"]) == 25
    assert "fps" in capsys.readouterr().out
    assert main(["track", str(seq), "--out", str(out), "--quiet"]) == 2  # no overwrite without --force


def test_the_configuration_and_the_tracker_reject_bad_values():
    for bad in ({"min_person_cells": -1}, {"heading_prior": -1.0}, {"body_height_m": 3.0}, {"body_width_m": 0.05},
                {"method": "kalman"}, {"floor_z_m": float("nan")}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            TrackerConfig(**bad)
    with pytest.raises(ValueError, match="fps"):
        Tracker([CAM], BOX, TrackerConfig(), fps=0.0)


def _history(n, step_m, cells=400, top=1.8, across=0.55, dt_s=0.0):
    """Rows as :func:`acquisition.observe` makes them; ``dt_s`` 0: no timestamps (all 0)."""
    return [np.array([0.1 + i * step_m, 0.5, top, across, cells, i * dt_s]) for i in range(n)]


def test_the_walking_direction_uses_the_recording_frame_rate_and_formed_labels_only():
    cells = TrackerConfig().min_person_cells
    walking = _history(6, 0.03)  # 3 cm a frame: 0.9 m/s at 30 fps, 0.15 m/s at 5 fps
    assert walking_heading(walking, cells, 30.0) == pytest.approx(0.0, abs=1e-9)
    assert walking_heading(walking, cells, 5.0) is None  # too slow to tell at 5 fps
    forming = _history(6, 0.03, cells=50)  # a label still growing is not a walking person yet
    assert walking_heading(forming, cells, 30.0) is None


def test_the_walking_speed_counts_the_frames_a_live_source_dropped():
    """A live source that keeps one frame in three (processed frames 0.1 s apart at a nominal 30 fps)."""
    cells = TrackerConfig().min_person_cells
    slow = _history(6, 0.02, dt_s=0.1)  # 0.2 m/s over the timestamps, 0.6 m/s by frame count at 30 fps
    assert velocity(slow, 30.0) == pytest.approx([0.2, 0.0])
    assert walking_heading(slow, cells, 30.0) is None
    assert walking_heading(_history(6, 0.02), cells, 30.0) == pytest.approx(0.0, abs=1e-9)  # no timestamps: 30 fps is believed
    assert walking_heading(_history(6, 0.04, dt_s=0.1), cells, 30.0) == pytest.approx(0.0, abs=1e-9)  # 0.4 m/s
    assert velocity(_history(1, 0.02, dt_s=0.1), 30.0).tolist() == [0.0, 0.0]


def test_the_body_is_sized_from_the_label_unless_configured():
    config, res = TrackerConfig(), BOX.resolution_m
    rows = _history(5, 0.0, top=1.80, across=0.52) + _history(1, 0.0, cells=50, top=0.9, across=0.2)  # one forming frame
    shape = initial_body(rows, config, res)
    assert shape == BodyShape.from_dimensions(1.80 + 0.025, 0.52 - 0.10)
    wide = initial_body(_history(6, 0.0, top=1.80, across=1.2), config, res)  # a walking label, widened by the stride
    assert wide == BodyShape.from_dimensions(1.825, 1.15 * 0.259 * 1.825)
    fixed = initial_body(rows, TrackerConfig(body_height_m=1.6, body_width_m=0.4), res)
    assert fixed == BodyShape.from_dimensions(1.6, 0.4)


def test_hidden_legs_stand_on_the_floor_under_the_pelvis():

    shape = BodyShape.from_dimensions(1.75)
    for root_z, pitch in ((shape.standing_pelvis_height_m, 0.0), (0.55, 0.0), (0.50, 0.2)):
        pose = neutral_pose((0.0, 0.0, root_z), 0.0)  # facing +x
        pose[4] = pitch
        hip, knee = floor_leg_angles(root_z, pitch, shape)
        pose[[17, 20, 21, 24]] = hip, knee, hip, knee
        joints = forward_kinematics(pose[None], shape).joints[0]
        knees, ankles = joints[[10, 13]], joints[[11, 14]]
        np.testing.assert_allclose(ankles[:, 2], shape.ankle_height_m, atol=0.02)  # on the floor
        np.testing.assert_allclose(knees[:, 0], ankles[:, 0], atol=0.02)  # the shin vertical
        assert (knees[:, 0] >= -0.02).all()  # the knees forward, never behind
    assert floor_leg_angles(0.45, 0.0, shape)[1] > np.radians(75)  # seated: the thigh about horizontal


def test_a_person_started_again_after_a_pause_keeps_the_facing_it_had():
    """A restart after a pause (reinit_after_frames) starts from the yaw held while paused, not from
    the cameras' side with a wide spread, where a cylinder body could come back facing away."""
    from occlupose.labelling import Label

    label = Label(1, 400, np.array([0.0, 1.0, 0.9]), np.array([-0.2, 0.8, 0.0]), np.array([0.2, 1.2, 1.8]), 30)
    shape = BodyShape.from_dimensions(1.75)
    config = TrackerConfig(n_particles=400, n_layers=2)
    person = PersonTracker(label, [CAM], config, np.random.default_rng(0), None, shape, None)
    to_camera = np.arctan2(-2.9 - 1.0, 0.0)  # the camera is at y = -2.9, the person at y = 1
    assert np.isclose(person.pose[3], to_camera)
    yaw = person.filter.particles[:, 3]
    assert np.std(np.angle(np.exp(1j * (yaw - to_camera)))) > 1.0  # unknown: searched widely
    person._start(label, np.random.default_rng(1), None, facing=2.0)  # paused facing yaw 2.0
    yaw = person.filter.particles[:, 3]
    assert np.isclose(person.pose[3], 2.0) and np.std(yaw - 2.0) < 0.4
    person.heading = -1.0  # walking: where it walks wins
    person._start(label, np.random.default_rng(1), None, facing=2.0)
    assert np.isclose(person.pose[3], -1.0)


def test_the_torso_yaw_is_searched_only_while_some_limb_is():
    """A round torso and head show no facing: without a limb the yaw is left as it is."""
    from occlupose.body import DOF_INDEX, PART_DOFS

    every = np.ones(N_PARTS, bool)
    assert active_dofs(every).tolist() == list(range(25))
    torso_and_head = np.zeros(N_PARTS, bool)
    torso_and_head[[0, 1]] = True  # bent behind a table: arms and legs hidden
    assert DOF_INDEX["torso_yaw"] == 3
    assert active_dofs(torso_and_head).tolist() == [0, 1, 2, 4, 5, 6, 7, 8]
    one_forearm = torso_and_head.copy()
    one_forearm[3] = True  # one forearm seen: it shows the facing
    assert active_dofs(one_forearm).tolist() == sorted(list(range(9)) + list(PART_DOFS[3]))
    # the filter keeps the yaw column as it was, whatever the weights say of it
    from occlupose.filters import Combined, ParticleFilter

    rng = np.random.default_rng(0)
    particles = ParticleFilter(state_model(), Combined(30, 2, 0.3))
    particles.init(np.zeros(25), np.full(25, 0.2), rng)
    before = particles.particles.copy()
    estimate = particles.step(lambda x, dofs: -np.abs(x[:, 3]) - np.abs(x[:, 0]), rng, active=active_dofs(torso_and_head))
    assert np.array_equal(particles.particles[:, 3], before[:, 3]) and not np.array_equal(particles.particles[:, 0], before[:, 0])
    assert np.isclose(estimate.mean[3], np.arctan2(np.sin(before[:, 3]).mean(), np.cos(before[:, 3]).mean()))


def test_a_scaled_body_keeps_its_build_and_from_dimensions_is_its_standing_height():
    for height in (1.3, 1.75, 2.0):
        assert BodyShape.from_dimensions(height).standing_height_m == pytest.approx(height, rel=2e-3)
    small, tall = BodyShape.from_dimensions(1.3, 0.4), BodyShape.from_dimensions(1.8, 0.4 * 1.8 / 1.3)
    grown = small.scaled(1.8 / 1.3)
    np.testing.assert_allclose(grown.radii(), tall.radii())
    np.testing.assert_allclose(grown.lengths(), tall.lengths())
    assert grown.shoulder_half_width_m == pytest.approx(tall.shoulder_half_width_m)
    with pytest.raises(ValueError, match="positive finite factor"):
        small.scaled(0.0)


def _grow_fixture(head_top_m, beside_top_m=None, height=1.3):
    """A person and their BodySize for BodySize.grow, one label whose column over the head (at x = y = 0)
    reaches ``head_top_m`` and, 20 cm beside it, a raised hand reaching ``beside_top_m``."""
    from occlupose.labelling import Label, LabelFrame

    box = GridBox((-1, -1, 0), (1, 1, 2.5), 0.05)
    volume = np.zeros(box.shape, np.int32)
    volume[19:21, 19:21, : int(round(head_top_m / 0.05))] = 7  # cells around (0, 0)
    if beside_top_m is not None:
        volume[23, 19:21, : int(round(beside_top_m / 0.05))] = 7  # x = 0.175 m
    label = Label(7, int((volume == 7).sum()), np.zeros(3), np.zeros(3), np.ones(3), 10)
    shape = BodyShape.from_dimensions(height)
    lifts = []
    person = SimpleNamespace(shape=shape,
                             pose=neutral_pose((0.0, 0.0, shape.standing_pelvis_height_m), 0.0),
                             filter=SimpleNamespace(translate=lambda dofs, delta: lifts.append((dofs, float(delta[0])))))
    person.rescale = lambda height_m: PersonTracker.rescale(person, height_m)
    joints = np.zeros((15, 3))
    joints[0] = (0.01, -0.02, height - 0.1)  # the head
    estimate = SimpleNamespace(paused=False, joints_m=joints)
    return person, BodySize(0.0, 30.0), LabelFrame((label,), volume, (0, 0, 0)), box, estimate, lifts


def test_a_body_built_too_short_grows_to_the_head_the_label_shows_and_never_shrinks():
    person, size, labels, box, estimate, lifts = _grow_fixture(1.80)
    pelvis = person.shape.standing_pelvis_height_m
    grew = [size.grow(person, 7, labels, box, estimate) for _ in range(GROW_FRAMES)]
    assert grew == [False] * (GROW_FRAMES - 1) + [True]  # only once the top has stayed up for GROW_FRAMES
    assert person.shape.standing_height_m == pytest.approx(1.80 + 0.025, abs=1e-6)  # as initial_body measures it
    lift = person.shape.standing_pelvis_height_m - pelvis
    assert lift > 0.1 and person.pose[2] == pytest.approx(pelvis + lift) and lifts == [((2,), pytest.approx(lift))]
    # a label no higher than the body (seated again) does not shrink it; a paused frame restarts the count
    person, size, labels, box, estimate, _ = _grow_fixture(1.0, height=1.75)
    assert not any(size.grow(person, 7, labels, box, estimate) for _ in range(3 * GROW_FRAMES))
    assert person.shape.standing_height_m == pytest.approx(1.75, rel=2e-3)
    person, size, labels, box, estimate, _ = _grow_fixture(1.80)
    for frame in range(2 * GROW_FRAMES - 2):
        estimate.paused = frame == GROW_FRAMES - 2
        assert not size.grow(person, 7, labels, box, estimate)


def test_a_hand_raised_beside_the_head_does_not_grow_the_body():
    person, size, labels, box, estimate, _ = _grow_fixture(1.30, beside_top_m=2.0)
    assert not any(size.grow(person, 7, labels, box, estimate) for _ in range(2 * GROW_FRAMES))
    assert person.shape.standing_height_m == pytest.approx(1.3, rel=2e-3)
    assert TrackerConfig().grow_body and not TrackerConfig(grow_body=False).grow_body


def test_the_scorer_draws_moved_parts_over_cached_bases_as_the_full_sigma_would():
    """A partition's layers: the fixed parts are drawn once per distinct particle and reused while
    the particles are copies of those (resampling), re-drawn when a new one appears."""
    from occlupose.body import PARTITION_DOFS
    from occlupose.hypotheses import Likelihood, LikelihoodParams
    from occlupose.raycast import render

    shape = BodyShape()
    truth = neutral_pose((0.0, 0.5, shape.standing_pelvis_height_m), -np.pi / 2)
    body = forward_kinematics(truth[None], shape).segments
    blank = Likelihood(CAM, np.zeros(CAM.shape), np.zeros(CAM.shape, bool), LikelihoodParams(subsample=1))
    depth = render(blank.rois[0], body[0], shape.radii())  # the observation: the true pose's own depth
    likelihood = Likelihood(CAM, depth, depth > 0)
    visible = np.ones(N_PARTS, bool)
    visible[PART_NAMES.index("left_shin")] = False  # a hidden part: neither drawn nor scored
    prior = 5.0
    scorer = Scorer(likelihood, shape, visible, prior)
    rng = np.random.default_rng(3)
    arm = np.array(PARTITION_DOFS["left_arm"])

    def full(particles):
        segs = forward_kinematics(particles, shape).segments
        return -likelihood.sigma(segs, shape.radii(), visible) - prior * np.sum(particles[:, LIMB_DOFS] ** 2, axis=1)

    distinct = truth + rng.normal(0, 0.05, (6, truth.size))  # six distinct settings of the fixed parts
    particles = distinct[rng.integers(0, 6, 40)]
    particles[:, arm] += rng.normal(0, 0.2, (40, arm.size))
    np.testing.assert_allclose(scorer(particles, arm), full(particles), rtol=1e-12, atol=1e-9)
    assert scorer._bases[0].sigma.size == len(np.unique(particles[:, :6], axis=0))
    resampled = particles[rng.integers(0, 40, 40)]  # copies: the bases are reused
    resampled[:, arm] += rng.normal(0, 0.1, (40, arm.size))
    bases = scorer._bases
    np.testing.assert_allclose(scorer(resampled, arm), full(resampled), rtol=1e-12, atol=1e-9)
    assert scorer._bases is bases
    fresh = resampled.copy()
    fresh[7, :6] += 0.03  # a particle whose fixed parts no base holds: drawn anew
    np.testing.assert_allclose(scorer(fresh, arm), full(fresh), rtol=1e-12, atol=1e-9)
    assert scorer._bases is not bases


def _blob_taken_for_a_person(end_xy, end_frame: int):
    """A person-sized blob walking from (-1, 0.5) to ``end_xy`` over ``end_frame`` frames (10 fps, 6 s
    rendered), tracked until the tracker takes it for a person. Returns the scene, the tracker and
    the next frame."""
    blob = Blob((-1.0, 0.5), end_xy, start_frame=0, end_frame=end_frame, height_m=1.75, radius_m=0.2)
    scene = Scene((CAM,), ROOM, (blob,), n_frames=60)
    tracker = Tracker([CAM], BOX, TrackerConfig(n_particles=40, n_layers=2), seed=3, fps=10.0)
    frame = 0
    while not tracker.people and frame < 40:
        tracker.step(scene.render(frame), frame)
        frame += 1
    assert tracker.people, "the blob was never taken for a person"
    return scene, tracker, frame


@pytest.mark.parametrize("astray_s", [1.0, 1e9])
def test_a_body_that_left_its_label_is_started_again_from_it_after_a_second(astray_s, monkeypatch):
    """A body 1.5 m from its label (it followed a phantom, or the fragment it was built from) is
    started again from the label once its pelvis has been outside the label's box for ASTRAY_S;
    with the rule out of reach it stays where it went."""
    monkeypatch.setattr(recovery, "ASTRAY_S", astray_s)
    scene, tracker, frame = _blob_taken_for_a_person(end_xy=(0.0, 0.5), end_frame=10)
    person = next(iter(tracker.people.values()))
    away = np.array([1.5, 0.0, 0.0])
    person.pose = person.pose + np.concatenate([away, np.zeros(22)])
    person.filter.translate((0, 1, 2), away)
    for f in range(frame, frame + 14):  # 1.4 s at 10 fps
        estimate = tracker.step(scene.render(f), f)
    label = tracker.last_labels.labels[0]
    pelvis = estimate.people[0].pose[:2]
    inside = np.all(pelvis >= label.bbox_min_m[:2] - 0.3) and np.all(pelvis <= label.bbox_max_m[:2] + 0.3)
    assert inside == (astray_s < 100)


@pytest.mark.parametrize("agreement, restarts", [(0.3, True), (0.7, False)])
def test_a_body_that_explains_its_pixels_poorly_for_a_second_is_started_again(agreement, restarts, monkeypatch):
    """Issue 19's recovery: an agreement under POOR_AGREEMENT for more than POOR_S of frames starts
    the body again from its label (facing searched afresh); a good one does not."""
    from occlupose.hypotheses import Likelihood

    scene, tracker, frame = _blob_taken_for_a_person(end_xy=(1.0, 0.5), end_frame=60)
    starts = []
    ours = PersonTracker._start
    monkeypatch.setattr(PersonTracker, "_start", lambda self, *a, **k: (starts.append(frame), ours(self, *a, **k))[1])
    monkeypatch.setattr(Likelihood, "agreement", lambda self, *a, **k: agreement)
    person = next(iter(tracker.people.values()))
    poor_frames = int(round(recovery.POOR_S * 10.0))
    for frame in range(frame, frame + poor_frames + 3):
        tracker.step(scene.render(frame), frame)
    assert bool(starts) == restarts and person.recovery.poor_frames <= poor_frames


def _still_scene(with_person: bool, with_cupboard: bool, stand: bool = False):
    """A simulated room, 4 s at 10 fps: a person (1.75 m) standing idle from the first frame, and/or a
    cupboard of a person's height (0.6 x 0.5 x 1.8 m), and/or a coat stand (a post 0.2 x 0.2 x 1.7 m).
    Returns the Simulation and its grid box."""
    from occlupose.sim.scenario import parse_scenario
    from occlupose.sim.simulate import Simulation

    scene = {"name": "still", "duration_s": 4.0, "fps": 10.0, "seed": 3, "room": {"size_m": [6.0, 5.0, 2.8]},
             "cameras": [{"name": "kinect", "sensor": "kinect_v1", "position_m": [3.0, 0.25, 1.9], "look_at_m": [3.0, 3.4, 0.8]}]}
    scene["furniture"] = ([{"type": "box", "name": "cupboard", "position_m": [2.0, 3.4], "size_m": [0.6, 0.5, 1.8]}] * with_cupboard
                          + [{"type": "box", "name": "coat stand", "position_m": [4.2, 3.4], "size_m": [0.2, 0.2, 1.7]}] * stand)
    if with_person:
        scene["people"] = [{"id": 1, "height_m": 1.75, "segments": [
            {"motion": "idle", "start_s": 0.0, "position_m": [3.6, 3.0], "yaw_deg": -90.0, "params": {"duration_s": 4.0}}]}]
    scenario = parse_scenario(scene, "still")
    return Simulation(scenario), GridBox((0.0, 0.0, 0.0), scenario.room_size_m, scenario.grid_resolution_m)


def _track_scene(scene: dict, joint: int, frames: int = 40):
    """Simulate the scenario ``scene`` and track it (OURS, 40 particles x 2 layers, seed 3): the simulation,
    and per frame the tracked people's joint ``joint`` (world metres)."""
    from occlupose.sim.scenario import parse_scenario
    from occlupose.sim.simulate import Simulation

    scenario = parse_scenario(scene, scene["name"])
    sim = Simulation(scenario)
    box = GridBox((0.0, 0.0, 0.0), scenario.room_size_m, scenario.grid_resolution_m)
    tracker = Tracker(sim.cameras, box, TrackerConfig(n_particles=40, n_layers=2), seed=3, fps=scenario.fps)
    return sim, [[p.joints_m[joint] for p in tracker.step(sim.render_frame(f).depth_m, f).people] for f in range(frames)]


def test_a_person_standing_still_behind_a_counter_from_the_first_frame_is_found():
    """Issue 19: the search for still people took only clusters that reach the floor. A person standing
    still a step behind a kitchen counter (legs hidden: their cluster stops at the counter's top) is
    found within 3 s: what is under a cluster may be hidden from the cameras; and the never-seen space
    behind the counter and the person is no longer static cells that join them into one cluster."""
    scene = {"name": "still", "duration_s": 4.0, "fps": 10.0, "seed": 3, "room": {"size_m": [6.0, 5.0, 2.8]},
             "cameras": [{"name": "kinect", "sensor": "kinect_v1", "position_m": [3.0, 0.25, 1.9], "look_at_m": [3.0, 3.4, 0.8]}],
             "furniture": [{"type": "counter", "name": "counter", "position_m": [3.6, 2.55], "size_m": [1.6, 0.6, 0.95]}],
             "people": [{"id": 1, "height_m": 1.75, "segments": [
                 {"motion": "idle", "start_s": 0.0, "position_m": [3.6, 3.2], "yaw_deg": -90.0, "params": {"duration_s": 4.0}}]}]}
    _, found = _track_scene(scene, joint=0)
    assert any(found[:30]) and all(found[30:]), [len(f) for f in found]  # found within 3 s, kept
    assert all(len(f) == 1 and abs(f[0][0] - 3.6) < 0.3 for f in found[30:])  # the person, nothing else


def test_a_person_standing_still_far_from_a_noisy_camera_is_found_and_kept():
    """Issue 19, sixth round (dev varied029: a person idle 6.5 m from a Kinect v1 was not tracked for 5.9 s).
    At that range the sensor reads in 12 cm steps: the floor's STATIC cells rise about 14 cm and join the
    still person to the walls, the person's cells spread 1.1 m along the line of sight, and a body that fits
    explains under half of its pixels within the paper's D = 10 cm. The search leaves out each column's
    floor noise band, measures the cluster across the line of sight, and the confidence judges depth
    against the sensor's error at that range: found within 3 s and kept (before: never found)."""
    scene = {"name": "far", "duration_s": 4.0, "fps": 10.0, "seed": 3, "room": {"size_m": [9.0, 7.0, 2.6]},
             "cameras": [{"name": "kinect", "sensor": "kinect_v1", "position_m": [8.8, 0.2, 2.0], "look_at_m": [4.0, 3.5, 1.0]}],
             "furniture": [{"type": "bookshelf", "name": "shelf", "position_m": [0.3, 5.0], "size_m": [0.4, 0.9, 2.0]}],
             "people": [{"id": 1, "height_m": 1.75, "segments": [
                 {"motion": "idle", "start_s": 0.0, "position_m": [3.6, 4.6], "yaw_deg": -40.0, "params": {"duration_s": 4.0}}]}]}
    sim, found = _track_scene(scene, joint=2)
    assert np.linalg.norm(np.array([3.6, 4.6, 1.0]) - sim.cameras[0].T_world_camera[:3, 3]) > 6.5
    assert any(found[:30]) and all(found[30:]), [len(f) for f in found]  # found within 3 s, kept
    assert all(len(f) == 1 and np.linalg.norm(f[0][:2] - (3.6, 4.6)) < 0.3 for f in found[30:])


def test_a_person_standing_still_from_the_first_frame_is_found_and_a_cupboard_is_not():
    """The paper finds people by motion only. A person standing still from the first frame is found
    by the search for still people (a static, person-shaped cluster woken to MOVING) within 3 s and
    kept; a cupboard of a person's height has no head (it is as wide at the top as below) and is
    never taken for a person; without the search the still person is never found."""
    config = TrackerConfig(n_particles=40, n_layers=2)
    sim, box = _still_scene(True, True)
    frames = [sim.render_frame(f).depth_m for f in range(40)]
    tracker = Tracker(sim.cameras, box, config, seed=3, fps=10.0)
    found = [[p.joints_m[0] for p in tracker.step(d, f).people] for f, d in enumerate(frames)]
    assert any(found[:30]) and all(found[30:]), [len(f) for f in found]  # found within 3 s, kept
    assert all(len(f) == 1 and abs(f[0][0] - 3.6) < 0.3 for f in found[30:])  # the person, not the cupboard (x = 2.0)
    off = Tracker(sim.cameras, box, replace(config, find_still_people=False), seed=3, fps=10.0)
    assert not any(off.step(d, f).people for f, d in enumerate(frames[:30]))  # the paper's: never found


@pytest.mark.parametrize("agreement, kept", [(0.3, False), (0.7, True)])
def test_a_woken_cluster_the_body_does_not_explain_is_dropped_and_not_woken_again(agreement, kept, monkeypatch):
    """The probation of a body built on a woken cluster: over its first second of frames not paused,
    a median agreement under STILL_AGREEMENT drops it with its label, and the place is not woken
    again; over it, it is kept. (What a post or a cupboard scores is in docs/decisions.md: a body
    folds its arms over a post 0.2 m wide and explains it, which is why the shape test comes first.)"""
    monkeypatch.setattr(acquisition, "STILL_HEAD_RATIO", 10.0)  # let the cupboard through the shape test
    sim, box = _still_scene(False, True)
    frames = [sim.render_frame(f).depth_m for f in range(5)]  # the tracker's own search runs at frame 5

    def ready(rejected=()):
        tracker = Tracker(sim.cameras, box, TrackerConfig(n_particles=40, n_layers=2), seed=3, fps=10.0)
        tracker.still.rejected = list(rejected)
        for f, depth in enumerate(frames):
            tracker.step(depth, f)
        return tracker

    tracker = ready()
    assert tracker.still.wake(tracker.segmenter.grid, tracker.last_labels, tracker.people, 0.5) == 1  # the cupboard, woken
    spot = tracker.still.seeds[0][0]
    person = SimpleNamespace(probation=[], probation_xy=spot)
    tracker.people[42] = person
    estimate = SimpleNamespace(paused=False, confidence=agreement)
    dropped = [tracker.still.judge(person, SimpleNamespace(id=42), estimate) for _ in range(10)]  # 1 s at 10 fps
    assert dropped == [False] * 9 + [not kept]
    assert (42 in tracker.still.not_people) == (not kept) and tracker.still.holds_back(42, 0.5) == (not kept)
    again = ready(tracker.still.rejected)  # the same place, still static: woken again only if it was kept
    assert again.still.wake(again.segmenter.grid, again.last_labels, again.people, 0.5) == int(kept)


@pytest.mark.parametrize("built_m", [1.45, 2.0])
def test_a_body_built_the_wrong_size_is_resized_to_the_person_within_5_cm(built_m):
    """Issue 19: the standing height is re-estimated, up or down, from the top of the head measured on
    the depth pixels while the person is upright; within 5 cm after 2 s upright in view, then held.
    A person 1.75 m tall walks across the room; their body, once built, is set to ``built_m``."""
    from occlupose.sim.scenario import parse_scenario
    from occlupose.sim.simulate import Simulation
    from occlupose.sim.skeleton import BodyDimensions
    from occlupose.sim.suite import Choreography

    fps = 15.0
    base = {"name": "resize", "duration_s": 7.0, "fps": fps, "seed": 5, "room": {"size_m": [7.0, 5.0, 2.8]},
            "cameras": [{"name": "kinect", "sensor": "kinect_v1", "position_m": [3.5, 0.25, 1.9], "look_at_m": [3.5, 3.4, 0.9]}]}
    draft = parse_scenario(base, "resize")
    walker = Choreography(draft, BodyDimensions(1.75, 1.0), np.random.default_rng([5, 0]), (0.8, 3.4), 0.0)
    walker.walk((6.2, 3.4), speed=0.8)
    scenario = parse_scenario({**base, "people": [{"id": 1, "segments": walker.segments}]}, "resize")
    sim = Simulation(scenario)
    box = GridBox((0.0, 0.0, 0.0), scenario.room_size_m, scenario.grid_resolution_m)
    tracker = Tracker(sim.cameras, box, TrackerConfig(n_particles=40, n_layers=2), seed=1, fps=fps)
    person, changed_at = None, None
    for frame in range(scenario.n_frames):
        tracker.step(sim.render_frame(frame).depth_m, frame, frame / fps)
        if person is None and tracker.people:
            person = next(iter(tracker.people.values()))
            person.shape = person.shape.scaled(built_m / person.shape.standing_height_m)
            person.size.heights.clear()
            person.size.held, changed_at = False, frame
    assert person is not None and frame - changed_at >= 3 * fps
    assert person.size.held
    assert abs(person.shape.standing_height_m - 1.75) < 0.05, person.shape.standing_height_m
