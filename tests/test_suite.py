"""The built-in paper suite: its quick version renders end to end (issue 3's CI check)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from occlupose.cli import main
from occlupose.io import SequenceReader
from occlupose.sim.suite import SEQUENCES, default_motion_dir, suite_scenarios


@pytest.fixture(scope="module")
def quick_suite(tmp_path_factory):
    out = tmp_path_factory.mktemp("suite")
    started = time.perf_counter()
    assert main(["simulate", "--suite", "paper", str(out), "--quick", "--quiet"]) == 0
    return out, time.perf_counter() - started


def test_the_quick_suite_renders_every_sequence_readably(quick_suite):
    out, seconds = quick_suite
    print(f"quick paper suite rendered in {seconds:.1f} s")
    assert sorted(p.name for p in out.iterdir()) == sorted(spec.name for spec in SEQUENCES)
    for spec in SEQUENCES:
        reader = SequenceReader(out / spec.name)
        assert len(reader) == 150 and reader.info.fps == 30.0
        frame = reader.frame(149)
        for camera in reader.cameras:
            assert (frame.depth_m[camera.name] > 0).mean() > 0.5
        truth = reader.groundtruth()
        assert truth is not None and np.isfinite(truth.positions_m).any()


def test_the_suite_has_the_papers_twelve_and_the_three_extras(quick_suite):
    out, _ = quick_suite
    assert len(SEQUENCES) == 15
    assert len(SequenceReader(out / "seq15_two_cameras_behind_couch").cameras) == 2
    assert SequenceReader(out / "seq14_two_people_crossing").groundtruth().person_ids == (1, 2)
    scenarios = {s.name: s for s in suite_scenarios("paper", quick=True)}
    assert scenarios["seq13_chair_moved"].furniture[0].moves
    assert not scenarios["seq12_no_occlusion"].furniture
    assert all(s.duration_s == 5.0 for s in scenarios.values())
    full = {s.name: s for s in suite_scenarios("paper")}
    assert all(s.duration_s == 50.0 for s in full.values())


def test_ground_truth_has_no_jumps_between_segments(quick_suite):
    """Chained segments start where the previous ends: no joint moves more than 0.35 m in 1/30 s."""
    out, _ = quick_suite
    for spec in SEQUENCES:
        truth = SequenceReader(out / spec.name).groundtruth()
        steps = np.linalg.norm(np.diff(truth.positions_m, axis=0), axis=-1)
        assert np.nanmax(steps) < 0.35, spec.name


def test_full_sequences_keep_people_in_the_room_and_out_of_the_furniture():
    for scenario in suite_scenarios("paper"):
        from occlupose.sim.simulate import Simulation

        sim = Simulation(scenario)
        pelvis = sim.positions[:, :, [9, 12]].mean(axis=2)  # left and right hip
        room = np.array(scenario.room_size_m[:2])
        assert (pelvis[..., :2] > 0.2).all() and (pelvis[..., :2] < room - 0.2).all(), scenario.name
        for item in scenario.furniture:
            if item.kind in ("couch", "chair"):
                continue  # people sit on these
            for t in range(0, scenario.n_frames, 15):
                corners = item.footprint_corners(t / scenario.fps)
                lo, hi = corners.min(axis=0), corners.max(axis=0)
                inside = (pelvis[t, :, :2] > lo + 0.05).all(axis=-1) & (pelvis[t, :, :2] < hi - 0.05).all(axis=-1)
                assert not inside.any(), (scenario.name, item.name, t)


@pytest.mark.skipif(default_motion_dir() is None, reason="../shared/data/motion not found: the suite falls back to procedural motions")
def test_the_suite_draws_on_the_recorded_clips_when_they_are_there():
    files = [seg.file for s in suite_scenarios("paper") for p in s.people for seg in p.segments if seg.file]
    families = {f.split("/")[0] for f in files}
    assert {"bandai_namco_ds1", "bandai_namco_ds2", "cmu_iclone_retarget", "hdm05_asfamc", "skeleton_kinect"} <= families
