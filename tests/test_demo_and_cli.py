"""The built-in demo and the command line, end to end (issue 2: `make demo` prints the labels it found)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from occlupose.cli import main
from occlupose.demo import run_demo
from occlupose.grid import HMMParams, ObservationParams


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "out"
    return out, run_demo(out, n_frames=150, progress=False)


def test_demo_finds_the_person_and_the_moved_box(demo):
    out, summary = demo
    by_what = {}
    for label in summary["labels"]:
        by_what.setdefault(label["matches"], []).append(label)
    assert set(by_what) == {"person", "box (moved at frame 50)"}
    (person,) = by_what["person"]  # one ID for the whole walk
    assert person["first_frame"] <= 77 and person["last_frame"] == 149
    box, *fragments = by_what["box (moved at frame 50)"]
    assert box["first_frame"] == 50
    # the moved box fades into the background after about the time psi implies (76 frames for a cell
    # read as fully occupied, see test_grid; cells on the noise ramp of f take a little longer)
    assert 70 <= box["last_frame"] - 50 <= 100
    # while it turns static cell by cell, leftover pieces may be labelled for a few frames
    assert all(f["frames_seen"] <= 15 and f["first_frame"] > 110 for f in fragments)
    assert summary["skipped_frames"] == 0
    assert json.loads((out / "summary.json").read_text()) == summary
    rows = (out / "labels.csv").read_text().splitlines()
    assert rows[0].startswith("frame,timestamp_s,label") and len(rows) > 100


def test_demo_refuses_a_folder_it_did_not_write(tmp_path):
    (tmp_path / "mine.txt").write_text("keep me")
    with pytest.raises(FileExistsError, match="not an earlier demo"):
        run_demo(tmp_path, n_frames=2, progress=False)
    assert (tmp_path / "mine.txt").read_text() == "keep me"


def test_cli_info_and_label_on_the_demo_sequence(demo, tmp_path, capsys):
    out, _ = demo
    assert main(["info", str(out / "scene")]) == 0
    text = capsys.readouterr().out
    assert "150 frames at 30 fps" in text and "camera kinect: 640x480" in text
    labels_csv = tmp_path / "labels.csv"
    assert main(["label", str(out / "scene"), "--out", str(labels_csv), "--quiet"]) == 0
    assert labels_csv.read_text() == (out / "labels.csv").read_text()  # same pipeline, same result
    assert main(["label", str(out / "scene"), "--out", str(labels_csv), "--quiet"]) == 2  # no overwrite


def test_cli_reports_a_bad_sequence_in_one_line(tmp_path, capsys):
    (tmp_path / "sequence.toml").write_text("fps = 30\n")
    assert main(["info", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "missing field 'frame_count'" in err and err.count("\n") == 1


def test_defaults_are_the_papers():
    hmm = HMMParams()
    assert (hmm.alpha, hmm.beta, hmm.gamma) == (0.01, 0.1, 0.4) and np.isclose(hmm.psi, np.exp(-38))
    assert ObservationParams().f_unknown == 0.5


def test_the_readme_sequence_toml_example_is_valid(tmp_path):
    from pathlib import Path

    from occlupose.io import read_sequence_info

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    example = readme.split("```toml\n", 1)[1].split("```", 1)[0]
    (tmp_path / "sequence.toml").write_text(example)
    info = read_sequence_info(tmp_path)
    assert info.frame_count == 150 and info.grid.n_cells == 864_000
    assert info.cameras[0].T_world_camera[2, 3] == 2.2
