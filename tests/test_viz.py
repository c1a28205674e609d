"""The viewer (issue 6): rerun recordings of stages 1-3 read back from the .rrd file, and the
MP4/GIF fallback read back with Pillow and OpenCV."""

from __future__ import annotations

import collections
import importlib.util
import json
import sys

import cv2
import numpy as np
import pytest
from PIL import Image

from occlupose.camera import Camera, Intrinsics
from occlupose.cli import main
from occlupose.io import open_recording
from occlupose.viz import ViewerError, label_colour, read_poses
from occlupose.viz.rerun_log import _quaternions_from_z
from occlupose.viz.video import draw_skeleton

HAVE_RERUN = importlib.util.find_spec("rerun") is not None
needs_rerun = pytest.mark.skipif(not HAVE_RERUN, reason="rerun-sdk (occlupose[viz]) is not installed")

#: A person walks behind a desk (its legs are hidden), 1 s at 30 fps; tracked from about frame 20.
SCENARIO = {
    "name": "behind_desk", "duration_s": 1.0, "seed": 1, "room": {"size_m": [6.0, 5.0, 2.8]},
    "furniture": [{"type": "desk", "name": "desk", "position_m": [3.0, 2.4], "size_m": [1.4, 0.7, 0.75]}],
    "cameras": [{"name": "kinect", "position_m": [3.0, 0.25, 1.9], "look_at_m": [3.0, 3.4, 0.8]}],
    "people": [{"segments": [{"motion": "walk", "position_m": [2.0, 3.2], "params": {"path_m": [[0, 0], [2.0, 0]]}}]}],
}
LEGS = [6, 7, 8, 9]  # thighs and shins in PART_NAMES order
LEG_JOINTS = [10, 11, 13, 14]  # knees and feet


@pytest.fixture(scope="module")
def tracked(tmp_path_factory):
    """The scene, its poses and the recording ``track --viz --save`` wrote while tracking."""
    from occlupose.sim.scenario import parse_scenario
    from occlupose.sim.simulate import simulate

    root = tmp_path_factory.mktemp("viz")
    seq = simulate(parse_scenario(SCENARIO), root / "seq", progress=False)
    poses, rrd = root / "poses.jsonl", root / "track.rrd"
    viz = ["--viz", "--save", str(rrd)] if HAVE_RERUN else []
    assert main(["track", str(seq), "--out", str(poses), "--particles", "30", "--layers", "2", "--quiet", *viz]) == 0
    lines = [json.loads(text) for text in poses.read_text().splitlines()]
    assert sum(bool(line["people"]) for line in lines) >= 5  # the scene is useful: someone is tracked
    return seq, poses, rrd, lines


@pytest.fixture(scope="module")
def legs_hidden(tracked, tmp_path_factory):
    """The tracked poses, edited: the legs hidden in odd frames, all visible in even ones."""
    _, _, _, lines = tracked
    for line in lines:
        for person in line["people"]:
            odd = line["frame"] % 2 == 1
            person["parts_visible"] = [0 if odd and p in LEGS else 1 for p in range(10)]
            person["joints_visible"] = [0 if odd and j in LEG_JOINTS else 1 for j in range(15)]
    path = tmp_path_factory.mktemp("edited") / "poses.jsonl"
    path.write_text("".join(json.dumps(line) + "\n" for line in lines))
    return path, lines


def _rows(rrd, entity: str, column: str) -> dict[int, list]:
    """frame -> the value of ``column`` logged at ``entity`` on that frame (rows without it left out)."""
    from rerun.chunk import RrdReader

    out = {}
    for chunk in RrdReader(rrd).stream().to_chunks():
        if chunk.entity_path != entity:
            continue
        batch = chunk.to_record_batch()
        if column not in batch.schema.names:
            continue
        for frame, value in zip(batch.column("frame").to_pylist(), batch.column(column).to_pylist()):
            if value is not None:
                out[frame] = value
    return out


def _entities(rrd) -> set[str]:
    from rerun.chunk import RrdReader

    return {chunk.entity_path for chunk in RrdReader(rrd).stream().to_chunks()}


def _frames_of(lines, person_id, keep=lambda person: True) -> set[int]:
    return {line["frame"] for line in lines for p in line["people"] if p["id"] == person_id and keep(p)}


@needs_rerun
def test_track_viz_logs_joints_for_every_tracked_frame_and_hidden_parts_on_their_path(tracked):
    _, _, rrd, lines = tracked
    ids = {p["id"] for line in lines for p in line["people"]}
    for person_id in ids:
        joints = _rows(rrd, f"/world/people/{person_id}/joints", "Points3D:positions")
        assert set(joints) == _frames_of(lines, person_id)
        line = next(line for line in lines if line["frame"] == max(joints))
        (person,) = [p for p in line["people"] if p["id"] == person_id]
        np.testing.assert_allclose(joints[line["frame"]], person["joints"], atol=1e-3)
        hidden = _rows(rrd, f"/world/people/{person_id}/hidden_parts", "Cylinders3D:lengths")
        assert set(hidden) == _frames_of(lines, person_id, lambda p: 0 in p["parts_visible"])
        assert set(_rows(rrd, f"/world/people/{person_id}/skeleton", "LineStrips3D:strips")) == _frames_of(lines, person_id)
    for entity in ("/world/cameras/kinect/depth", "/world/cameras/kinect/mask", "/world/grid/moving", "/world/truth/1/joints"):
        column = {"depth": "DepthImage:buffer", "mask": "SegmentationImage:buffer"}.get(entity.rsplit("/", 1)[1], "Points3D:positions")
        assert set(_rows(rrd, entity, column)) == set(range(30)), entity


@needs_rerun
def test_view_draws_visible_and_hidden_parts_apart_and_faded(tracked, legs_hidden, tmp_path):
    seq = tracked[0]
    poses, lines = legs_hidden
    rrd = tmp_path / "view.rrd"
    assert main(["view", str(seq), "--poses", str(poses), "--save", str(rrd), "--quiet"]) == 0
    person_id = next(p["id"] for line in lines for p in line["people"])
    frames = _frames_of(lines, person_id)
    visible = _rows(rrd, f"/world/people/{person_id}/parts", "Cylinders3D:lengths")
    hidden = _rows(rrd, f"/world/people/{person_id}/hidden_parts", "Cylinders3D:lengths")
    assert set(visible) == frames and set(hidden) == {f for f in frames if f % 2 == 1}
    assert all(len(visible[f]) == (6 if f % 2 else 10) for f in frames) and all(len(v) == 4 for v in hidden.values())
    colours = _rows(rrd, f"/world/people/{person_id}/hidden_parts", "Cylinders3D:colors")
    assert all((c & 0xFF) < 255 for value in colours.values() for c in value)  # RGBA packed: alpha below opaque
    line = next(line for line in lines if line["frame"] == max(hidden))
    segments = np.array(line["people"][0]["segments"])[LEGS]
    lengths = np.linalg.norm(segments[:, 1] - segments[:, 0], axis=1)
    np.testing.assert_allclose(hidden[line["frame"]], lengths, atol=1e-4)


@needs_rerun
def test_view_without_poses_logs_stages_1_2_like_occlupose_label(tracked, tmp_path):
    seq = tracked[0]
    rrd, labels_csv = tmp_path / "stages12.rrd", tmp_path / "labels.csv"
    assert main(["view", str(seq), "--save", str(rrd), "--background-every", "10", "--quiet"]) == 0
    assert not any(e.startswith("/world/people") for e in _entities(rrd))
    assert set(_rows(rrd, "/world/grid/static", "Points3D:positions")) == {0, 10, 20}
    assert set(_rows(rrd, "/world/grid/hidden", "Points3D:positions")) == {0, 10, 20}
    assert main(["label", str(seq), "--out", str(labels_csv), "--quiet"]) == 0
    expected = collections.defaultdict(set)
    for row in labels_csv.read_text().splitlines()[1:]:
        frame, _, label = row.split(",")[:3]
        expected[int(frame)].add(int(label))
    logged = _rows(rrd, "/world/labels", "Boxes3D:class_ids")
    assert expected and {f: set(ids) for f, ids in logged.items()} == dict(expected)


@needs_rerun
def test_the_depth_image_is_logged_in_stored_units_with_the_cameras_meter(tracked):
    seq, _, rrd, _ = tracked
    reader = open_recording(seq)
    camera = reader.cameras[0]
    buffers = _rows(rrd, "/world/cameras/kinect/depth", "DepthImage:buffer")
    meters = _rows(rrd, "/world/cameras/kinect/depth", "DepthImage:meter")
    (meter,) = meters[12]
    assert meter == pytest.approx(1.0 / camera.depth_scale)
    (buffer,) = buffers[12]  # one image: its bytes
    depth = np.frombuffer(np.asarray(buffer, dtype=np.uint8).tobytes(), dtype=np.uint16).reshape(camera.shape) / meter
    np.testing.assert_allclose(depth, reader.frame(12).depth_m[camera.name], atol=camera.depth_scale / 2 + 1e-6)


@needs_rerun
def test_a_missing_rerun_is_a_one_line_hint(tracked, tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "rerun", None)  # import rerun raises ImportError
    assert main(["view", str(tracked[0]), "--save", str(tmp_path / "x.rrd"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "pip install 'occlupose[viz]'" in err and err.count("\n") == 1
    assert not (tmp_path / "x.rrd").exists()


def test_bad_poses_files_and_arguments_are_one_line_errors(tracked, tmp_path, capsys):
    seq, poses, _, _ = tracked
    bad = tmp_path / "bad.jsonl"
    bad.write_text(poses.read_text().splitlines()[0] + "\n{not json\n")
    with pytest.raises(ViewerError, match=r"bad.jsonl, line 2: expected a JSON object, got invalid JSON"):
        read_poses(bad)
    line = next(json.loads(t) for t in poses.read_text().splitlines() if json.loads(t)["people"])
    line["people"][0]["joints"] = line["people"][0]["joints"][:14]
    bad.write_text(json.dumps(line) + "\n")
    with pytest.raises(ViewerError, match=r"bad.jsonl, line 1: expected 'joints' a finite 15x3 array, got shape \(14, 3\)"):
        read_poses(bad)
    with pytest.raises(ViewerError, match="missing.jsonl: No such file"):
        read_poses(tmp_path / "missing.jsonl")
    assert main(["view", str(seq), "--save", str(tmp_path / "x.rrd"), "--background-every", "0", "--quiet"]) == 2
    assert main(["render-video", str(seq), "--poses", str(poses), "--out", str(tmp_path / "x.avi")]) == 2
    assert main(["render-video", str(seq), "--poses", str(poses), "--out", str(tmp_path / "x.gif"), "--camera", "nope"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 3 and "background_every an integer >= 1 (frames), got 0" in err[0]
    assert "end in .mp4 or .gif, got 'x.avi'" in err[1] and "--camera among ['kinect'], got 'nope'" in err[2]
    if HAVE_RERUN:
        assert main(["view", str(seq), "--save", str(tmp_path / "no" / "x.rrd"), "--quiet"]) == 2
        assert "Expected the .rrd file in an existing folder" in capsys.readouterr().err


def _joint_pixel(seq, line) -> tuple[int, int, tuple]:
    """(u, v) of the first tracked person's torso joint in the first camera, and the person's RGB."""
    camera = open_recording(seq).cameras[0]
    person = line["people"][0]
    uv, _ = camera.project(np.array(person["joints"])[2])
    return int(round(uv[0])), int(round(uv[1])), label_colour(person["id"])


@pytest.mark.parametrize("suffix", [".gif", ".mp4"])
def test_render_video_writes_every_frame_with_the_skeleton_where_the_joints_project(tracked, tmp_path, suffix):
    seq, poses, _, lines = tracked
    out = tmp_path / f"poses{suffix}"
    assert main(["render-video", str(seq), "--poses", str(poses), "--out", str(out), "--truth"]) == 0
    line = [line for line in lines if line["people"]][-1]
    u, v, rgb = _joint_pixel(seq, line)
    if suffix == ".gif":
        with Image.open(out) as gif:
            assert gif.n_frames == 30 and gif.size == (640, 480)
            gif.seek(line["frame"])
            frame = np.asarray(gif.convert("RGB"))
    else:
        video = cv2.VideoCapture(str(out))
        frames = []
        while True:
            ok, image = video.read()
            if not ok:
                break
            frames.append(image)
        video.release()
        assert len(frames) == 30 and frames[0].shape == (480, 640, 3)
        frame = frames[line["frame"]][:, :, ::-1]
    patch = frame[v - 1:v + 2, u - 1:u + 2].reshape(-1, 3).mean(axis=0)
    assert np.abs(patch - rgb).max() < 40, (patch, rgb)
    assert np.abs(frame[5, 600].astype(float) - rgb).max() > 80  # a corner of the room is not skeleton-coloured


def test_hidden_joints_are_hollow_and_visible_ones_filled():
    camera = Camera.look_at("cam", Intrinsics(200.0, 200.0, 99.5, 99.5, 200, 200), eye=(0.0, -3.0, 1.0), target=(0.0, 0.0, 1.0))
    joints = np.zeros((15, 3))
    joints[:, 2] = np.linspace(1.5, 0.1, 15)  # a vertical line of joints; the head on top, bones below it
    rgb = (255, 0, 0)
    (u, v), _ = camera.project(joints[0])
    u, v = int(round(u)), int(round(v))
    for head_visible, centre_is_coloured in ((True, True), (False, False)):
        image = np.zeros((200, 200, 3), dtype=np.uint8)
        visible = np.ones(15, dtype=bool)
        visible[0] = head_visible
        draw_skeleton(image, camera, joints, visible, rgb, joint_radius_px=5)
        assert (image[v - 3, u] == (0, 0, 255)).all() == centre_is_coloured  # BGR; 3 px above the head, off the bones
        assert head_visible or image[v - 6, u, 2] > 100  # the hollow circle's ring


def test_quaternions_turn_z_onto_the_part_axes():
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(6)
    directions = np.vstack([rng.normal(size=(20, 3)), [[0, 0, 1.0], [0, 0, -1.0], [0, 0, -2.0]]])
    q = _quaternions_from_z(directions)
    unit = directions / np.linalg.norm(directions, axis=1, keepdims=True)
    np.testing.assert_allclose(Rotation.from_quat(q).apply([0.0, 0.0, 1.0]), unit, atol=1e-9)


def test_label_colours_are_distinct_and_zero_is_black():
    colours = [label_colour(i) for i in range(1, 21)]
    assert label_colour(0) == (0, 0, 0) and len(set(colours)) == 20
    assert all(max(c) == 255 for c in colours)
