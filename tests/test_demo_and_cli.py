"""The built-in demo and the command line, end to end (issue 4: `make demo` simulates an occlusion
scene, tracks it and scores the poses; issue 2: stages 1-2 on the analytic scene)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from occlupose.cli import main
from occlupose.demo import demo_scenario, print_summary, run_demo
from occlupose.grid import GridBox, HMMParams, ObservationParams
from occlupose.io import open_recording
from occlupose.pipeline import Segmenter
from occlupose.scene import demo_scene

#: The demo, shortened: the person walks into view and is tracked from about 1.5 s on.
SHORT_S = 3.0


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "out"
    return out, run_demo(out, duration_s=SHORT_S, progress=False)


def _naive_errors(poses_lines, truth):
    """Per frame with a tracked person: mean over the 15 joints of the distance to the true joints,
    for the estimated person whose torso is nearest the true torso."""
    errors = []
    for line in poses_lines:
        true = truth[line["frame"]]
        if not line["people"] or not np.isfinite(true).all():
            continue
        candidates = [np.array(p["joints"]) for p in line["people"]]
        best = min(candidates, key=lambda joints: np.linalg.norm(joints[2] - true[2]))
        errors.append(np.mean([np.linalg.norm(best[j] - true[j]) for j in range(15)]))
    return np.array(errors)


def test_the_demo_scene_needs_no_motion_files():
    scenario = demo_scenario()
    assert scenario.n_frames == 300 and scenario.fps == 30 and len(scenario.people) == 1 and len(scenario.cameras) == 1
    assert [s.motion for s in scenario.people[0].segments] == ["walk", "turn", "sit_down", "sit_still", "stand_up"]
    assert all(s.file is None for s in scenario.people[0].segments)
    still = scenario.people[0].segments[3]
    assert still.seat == "couch" and still.start_s < scenario.duration_s - 0.5  # seated before the end
    assert {f.kind for f in scenario.furniture} == {"couch", "desk"}


def test_the_demo_writes_poses_and_scores_them_against_the_ground_truth(demo):
    out, summary = demo
    assert json.loads((out / "summary.json").read_text()) == summary
    lines = [json.loads(text) for text in (out / "poses.jsonl").read_text().splitlines()]
    assert [line["frame"] for line in lines] == list(range(summary["frames"])) and summary["frames"] == int(SHORT_S * 30)
    assert all(math.isclose(line["timestamp_s"], line["frame"] / 30, abs_tol=1e-6) for line in lines)
    tracked = [line for line in lines if line["people"]]
    assert len(tracked) == summary["frames_tracked"] and len(tracked) >= 20
    for line in tracked:
        for person in line["people"]:
            joints = np.array(person["joints"])
            assert joints.shape == (15, 3) and np.isfinite(joints).all() and len(person["pose"]) == 25
            assert 0.0 <= person["confidence"] <= 1.0 and (person["confidence"] == 0.0) >= person["paused"]
            segments, radii = np.array(person["segments"]), np.array(person["radii"])
            assert segments.shape == (10, 2, 3) and radii.shape == (10, 2) and (radii > 0).all()
            # the parts join at the joints: the left upper arm runs shoulder -> elbow, the right shin knee -> ankle
            assert np.allclose(segments[2], joints[[3, 4]], atol=2e-4) and np.allclose(segments[9], joints[[13, 14]], atol=2e-4)
    truth = open_recording(out / "scene").groundtruth().positions_m[:, 0]
    errors = _naive_errors(lines, truth)
    assert len(errors) == summary["frames_scored"] == summary["frames_tracked"]
    assert math.isfinite(summary["mean_joint_error_cm"]) and summary["mean_joint_error_cm"] == round(100 * errors.mean(), 2)
    assert summary["share_under_20cm"] == round(float((errors < 0.2).mean()), 4)
    assert summary["mean_joint_error_cm"] < 40  # a real fit: a pose guessed at the label is about a metre off
    assert sum(phase["frames_scored"] for phase in summary["by_phase"].values()) == summary["frames_scored"]
    assert summary["tracking_fps"] > 0 and all(math.isfinite(v) and v >= 0 for v in summary["mean_stage_ms"].values())
    assert summary["skipped_frames"] == 0


def test_the_demo_poses_are_what_occlupose_track_writes(demo, tmp_path):
    out, _ = demo
    assert main(["track", str(out / "scene"), "--out", str(tmp_path / "poses.jsonl"), "--quiet"]) == 0
    assert (tmp_path / "poses.jsonl").read_text() == (out / "poses.jsonl").read_text()  # same writer, same tracker, same seed
    import numba

    before = numba.get_num_threads()
    try:
        assert main(["track", str(out / "scene"), "--out", str(tmp_path / "one.jsonl"), "--threads", "1", "--quiet"]) == 0
        assert numba.get_num_threads() == 1
    finally:
        numba.set_num_threads(before)
    assert (tmp_path / "one.jsonl").read_text() == (out / "poses.jsonl").read_text()  # one thread: the same poses
    assert main(["track", str(out / "scene"), "--out", str(tmp_path / "none.jsonl"), "--threads", "0", "--quiet"]) == 2
    assert not (tmp_path / "none.jsonl").exists()


def test_the_demo_prints_its_figures(demo, capsys):
    out, summary = demo
    print_summary(summary, out)
    text = capsys.readouterr().out
    assert f"mean joint error against the ground truth: {summary['mean_joint_error_cm']:.1f} cm" in text
    assert f"frames under 20 cm: {100 * summary['share_under_20cm']:.0f} %" in text
    assert f"speed: {summary['tracking_fps']:.1f} fps" in text


def test_the_demo_replaces_its_own_output_and_says_when_nobody_was_tracked(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["demo", "--out", str(out), "--seconds", "0.2", "--quiet"]) == 0  # before the person walks into view
    assert main(["demo", "--out", str(out), "--seconds", "0.2", "--quiet"]) == 0  # its own folder: replaced
    text = capsys.readouterr().out
    assert text.count("nobody was tracked") == 2
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == 6 and summary["frames_tracked"] == 0 and summary["mean_joint_error_cm"] is None
    assert len((out / "poses.jsonl").read_text().splitlines()) == 6


def test_the_demo_refuses_a_folder_it_did_not_write(tmp_path):
    (tmp_path / "mine.txt").write_text("keep me")
    with pytest.raises(FileExistsError, match="not an earlier demo"):
        run_demo(tmp_path, duration_s=1.0, progress=False)
    assert (tmp_path / "mine.txt").read_text() == "keep me"


@pytest.mark.parametrize("seconds", [0, 0.05, -1.0, 61.0, float("nan"), "10", True])
def test_the_demo_rejects_a_bad_duration(seconds, tmp_path):
    with pytest.raises(ValueError, match=r"Expected duration_s in \[0.1, 60\] seconds"):
        run_demo(tmp_path / "out", duration_s=seconds, progress=False)
    assert not (tmp_path / "out").exists()


def test_cli_demo_rejects_bad_seconds(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["demo", "--seconds", "0"])
    assert exit_info.value.code == 2 and "expected seconds in [0.1, 60], got 0" in capsys.readouterr().err


def test_cli_info_and_label_on_the_demo_sequence(demo, tmp_path, capsys):
    out, _ = demo
    assert main(["info", str(out / "scene")]) == 0
    text = capsys.readouterr().out
    assert "90 frames at 30 fps" in text and "camera kinect: 640x480" in text and "ground truth: 1 person(s)" in text
    labels_csv = tmp_path / "labels.csv"
    assert main(["label", str(out / "scene"), "--out", str(labels_csv), "--quiet"]) == 0
    rows = labels_csv.read_text().splitlines()
    assert rows[0].startswith("frame,timestamp_s,label,n_cells") and len(rows) > 30  # the walking person
    assert main(["label", str(out / "scene"), "--out", str(labels_csv), "--quiet"]) == 2  # no overwrite


def test_off_a_terminal_a_stage_reports_one_line_and_a_skipped_frame_once(demo, tmp_path, capsys, caplog):
    """Issue 22: a log or CI gets one line per stage, not a bar's carriage-return redraws; a skipped
    frame is reported by its log line only (the SkippedFrameWarning is for library users)."""
    import shutil
    import warnings

    from occlupose.io import SkippedFrameWarning

    out, _ = demo
    scene = tmp_path / "scene"
    shutil.copytree(out / "scene", scene)
    png = scene / "depth" / "kinect" / "000005.png"
    png.write_bytes(png.read_bytes()[:100])  # truncated
    capsys.readouterr()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert main(["label", str(scene), "--out", str(tmp_path / "labels.csv")]) == 0
    err = capsys.readouterr().err
    assert "\r" not in err
    stage = [line for line in err.splitlines() if line.startswith("stages 1-2:")]
    assert stage == [stage[0]] and "89/90 frames in" in stage[0], err
    assert not [w for w in caught if issubclass(w.category, SkippedFrameWarning)]
    assert [r.getMessage() for r in caplog.records if "skipping frame" in r.getMessage()] == [
        next(r.getMessage() for r in caplog.records if "skipping frame 5" in r.getMessage())]


def test_the_progress_helper_is_a_bar_on_a_terminal_only():
    import io

    from occlupose.progress import progress

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    log, tty = io.StringIO(), Terminal()
    assert list(progress(range(3), desc="stage", unit="frame", stream=log)) == [0, 1, 2]
    assert log.getvalue().startswith("stage: 3 frames in ") and log.getvalue().count("\n") == 1
    with progress(total=4, desc="evaluate", unit="job", initial=1, stream=log) as bar:
        bar.update()
        bar.set_postfix_str("a job")
    assert "evaluate: 2/4 jobs in " in log.getvalue()
    assert list(progress(range(3), desc="stage", stream=tty)) == [0, 1, 2] and "\r" in tty.getvalue()
    quiet = io.StringIO()
    assert list(progress(range(3), desc="stage", enabled=False, stream=quiet)) == [0, 1, 2] and quiet.getvalue() == ""


def test_stages12_on_the_analytic_scene_find_the_person_and_the_moved_box():
    """Issue 2 (the former demo): one label for the walking blob, the moved box fades after psi."""
    scene = demo_scene(n_frames=150)
    segmenter = Segmenter(scene.cameras, GridBox(scene.grid_min_m, scene.grid_max_m, 0.05))
    tracks: dict[int, list] = {}
    for frame in range(150):
        for label in segmenter.step(scene.render(frame), frame).labels.labels:
            tracks.setdefault(label.id, []).append((frame, label.centre_m))
    (blob,), (box,) = scene.blobs, [b for b in scene.boxes if b.move_frame is not None]
    low, high = box.at(100)
    by_what: dict[str, list] = {}
    for seen in tracks.values():
        frames, centres = [f for f, _ in seen], np.array([c for _, c in seen])
        to_blob = np.median(np.linalg.norm(centres[:, :2] - np.array([blob.centre_at(f) for f in frames])[:, :2], axis=1))
        to_box = np.median(np.linalg.norm(centres[:, :2] - ((low + high) / 2)[:2], axis=1))
        what = "person" if to_blob < min(to_box, 0.5) else "box" if to_box < 0.5 else "unexplained"
        by_what.setdefault(what, []).append(frames)
    assert set(by_what) == {"person", "box"}
    (person,) = by_what["person"]  # one ID for the whole walk
    assert person[0] <= 77 and person[-1] == 149
    moved, *fragments = sorted(by_what["box"])
    assert moved[0] == 50
    # the moved box fades into the background after about the time psi implies (76 frames for a cell
    # read as fully occupied, see test_grid; cells on the noise ramp of f take a little longer)
    assert 70 <= moved[-1] - 50 <= 100
    # while it turns static cell by cell, leftover pieces may be labelled for a few frames
    assert all(len(f) <= 15 and f[0] > 110 for f in fragments)


def test_cli_reports_a_bad_sequence_in_one_line(tmp_path, capsys):
    (tmp_path / "sequence.toml").write_text("fps = 30\n")
    assert main(["info", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "missing field 'frame_count'" in err and err.count("\n") == 1


def test_an_empty_or_broken_recording_is_an_error_not_a_run_of_zero_frames(small_demo_dir, tmp_path, capsys):
    """Issue 21: a sequence folder whose depth folder is missing, or whose every frame is bad, is exit status 2
    with a line naming the folder and what is missing, and leaves no poses file (was: "0 frames, 360 skipped", 0)."""
    import shutil

    seq = tmp_path / "seq"
    shutil.copytree(small_demo_dir, seq)
    shutil.rmtree(seq / "depth" / "kinect")
    out = tmp_path / "poses.jsonl"
    for command in (["info", str(seq)], ["track", str(seq), "--out", str(out), "--quiet"]):
        assert main(command) == 2
        err = capsys.readouterr().err
        assert f"occlupose: {seq}: the depth images of camera 'kinect' are missing: expected a folder" in err, err
        assert err.count("\n") == 1 and not out.exists()
    shutil.copytree(small_demo_dir / "depth", seq / "depth", dirs_exist_ok=True)
    for png in (seq / "depth" / "kinect").iterdir():
        png.write_bytes(png.read_bytes()[:60])  # every frame truncated
    assert main(["track", str(seq), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert f"occlupose: {seq}: none of the 10 frames could be read (frame 0: {seq}/depth/kinect/000000.png: " in err, err
    assert not out.exists()


def test_defaults_are_the_papers():
    hmm = HMMParams()
    assert (hmm.alpha, hmm.beta, hmm.gamma) == (0.01, 0.1, 0.4) and np.isclose(hmm.psi, np.exp(-38))
    assert ObservationParams().f_unknown == 0.5


def test_the_documented_sequence_toml_example_is_valid(tmp_path):
    from pathlib import Path

    from occlupose.io import read_sequence_info

    readme = (Path(__file__).resolve().parents[1] / "docs" / "formats.md").read_text()
    example = readme.split("```toml\n", 1)[1].split("```", 1)[0]
    (tmp_path / "sequence.toml").write_text(example)
    info = read_sequence_info(tmp_path)
    assert info.frame_count == 150 and info.grid.n_cells == 864_000
    assert info.cameras[0].T_world_camera[2, 3] == 2.2


def test_the_readme_python_example_runs_and_prints_the_poses_track_writes(demo, capsys):
    """Issue 22: the README's Python example, run as written on the demo's scene, prints per frame and
    person the head that `make demo` wrote to poses.jsonl (the same tracker, seed and frames)."""
    import re
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    code = re.search(r"## Python\n.*?```python\n(.*?)```", readme, re.S).group(1)
    assert 10 <= len(code.strip().splitlines()) <= 20 and '"demo_output/scene"' in code
    out, _ = demo
    exec(compile(code.replace('"demo_output/scene"', repr(str(out / "scene"))), "README.md", "exec"), {})
    printed = [re.fullmatch(r"(\d+) (\d+) \[(.*)\] (\d+) (\S+)", line).groups() for line in capsys.readouterr().out.splitlines()]
    written = [(line["frame"], person["id"], person["joints"][0])
               for line in map(json.loads, (out / "poses.jsonl").read_text().splitlines()) for person in line["people"]]
    assert written and len(printed) == len(written)
    for (frame, person, head, _, _), (true_frame, true_person, true_head) in zip(printed, written):
        assert (int(frame), int(person)) == (true_frame, true_person)
        assert np.allclose([float(x) for x in head.split()], true_head, atol=1e-3)
