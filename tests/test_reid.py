"""Several people (issue 6): a person hidden behind another keeps their ID when they come out."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from occlupose.body import BodyShape
from occlupose.camera import Camera, Intrinsics
from occlupose.grid import GridBox
from occlupose.labelling import Label
from occlupose.lifecycle.reid import Lost, LostPeople
from occlupose.tracker import Tracker, TrackerConfig

CAM = Camera.look_at("kinect", Intrinsics(525.0, 525.0, 319.5, 239.5, 640, 480), eye=(3.0, 0.25, 1.9), target=(3.0, 3.4, 0.8))
BOX = GridBox((0.0, 0.0, 0.0), (6.0, 5.0, 2.8), 0.05)


def _label(label_id, x, y):
    centre = np.array([x, y, 0.9])
    return Label(label_id, 400, centre, centre - [0.3, 0.2, 0.9], centre + [0.3, 0.2, 0.9], 6)


def _lost(person_id, x, y, vx=0.0, seen_s=0.0):
    return Lost(person_id, np.array([x, y]), np.array([vx, 0.0]), seen_s, BodyShape())


def test_a_new_label_where_a_lost_person_was_heading_takes_their_id():
    people = LostPeople(window_s=3.0, gate_m=1.0, min_person_cells=150, fps=30.0)
    people.lost = {2: _lost(2, 1.0, 3.0, vx=0.9, seen_s=10.0), 5: _lost(5, 4.0, 3.0, seen_s=10.0)}
    # 1 s later person 2 walked on to about x = 1.9: a label at x = 2.0 is theirs, although it is 1 m from where they were lost
    found, key = people.find(_label(9, 2.0, 3.0), set(), 11.0, {}, {})
    assert found is not None and found.person_id == 2 and key is None and set(people.lost) == {5}
    # the nearest lost person wins, and nobody is taken beyond the gate
    assert people.find(_label(10, 2.5, 3.0), set(), 11.0, {}, {}) == (None, None)
    assert people.find(_label(11, 4.3, 3.4), set(), 11.0, {}, {})[0].person_id == 5 and people.lost == {}


def test_lost_people_are_forgotten_after_the_window_and_reid_can_be_turned_off():
    tracker = Tracker([CAM], BOX, TrackerConfig(reid_window_s=3.0))
    tracker.lost.lost = {2: _lost(2, 1.0, 3.0, seen_s=10.0)}
    assert tracker.lost.find(_label(9, 1.1, 3.0), set(), 13.5, {}, {}) == (None, None) and tracker.lost.lost == {}
    off = Tracker([CAM], BOX, TrackerConfig(reid_window_s=0.0))
    off.lost.lost = {2: _lost(2, 1.0, 3.0, seen_s=10.0)}
    assert off.lost.find(_label(9, 1.0, 3.0), set(), 10.1, {}, {}) == (None, None)


def test_a_person_whose_label_is_missing_this_frame_is_a_candidate_and_is_ended_when_taken():
    tracker = Tracker([CAM], BOX, TrackerConfig())

    class Person:  # the attributes LostPeople.find reads from a PersonTracker
        id, centre, last_seen_s, shape = 2, np.array([1.0, 3.0, 0.9]), 10.0, BodyShape()

    tracker.people = {2: Person(), 7: Person()}
    tracker.people[7].id = 7
    # label 7 is in this frame, so only person 2 (label missing) may be taken
    found, key = tracker.lost.find(_label(9, 1.2, 3.0), {7, 9}, 10.2, tracker.people, {})
    assert found is not None and found.person_id == 2 and key == 2  # the tracker ends person 2's body (Tracker._new_person)


def test_reid_parameters_are_validated():
    with pytest.raises(ValueError, match="reid_window_s"):
        TrackerConfig(reid_window_s=-1.0)
    with pytest.raises(ValueError, match="reid_gate_m"):
        TrackerConfig(reid_gate_m=float("nan"))


def _crossing(tmp_path):
    from occlupose.sim.simulate import simulate
    from occlupose.sim.suite import suite_scenarios

    scenario = next(s for s in suite_scenarios("paper", quick=True) if s.name == "seq14_two_people_crossing")
    return simulate(scenario, tmp_path / "crossing", progress=False, max_frames=96)


def _ids_per_true_person(sequence, config) -> list[set]:
    from occlupose.evaluation.runner import match_people
    from occlupose.io import open_recording

    reader = open_recording(sequence)
    truth = reader.groundtruth().positions_m
    tracker = Tracker(reader.cameras, reader.info.grid, config, seed=1, fps=reader.info.fps)
    ids = [set() for _ in range(truth.shape[1])]
    for frame in reader:
        live = [p for p in tracker.step(frame.depth_m, frame.index, frame.timestamp_s).people if not p.paused]
        joints = np.array([p.joints_m for p in live]).reshape(-1, 15, 3)
        for person, k in match_people(joints, truth[frame.index]).items():
            ids[person].add(live[k].id)
    return ids


def test_two_people_crossing_keep_their_ids(tmp_path):
    """The quick suite's crossing: the person behind is hidden by the other for about 10 frames (2.2 s
    in), their label is lost, and a new one forms as they come out; they keep their ID (issue 6)."""
    sequence = _crossing(tmp_path)
    config = TrackerConfig(n_particles=100, n_layers=3)
    with_reid = _ids_per_true_person(sequence, config)
    without = _ids_per_true_person(sequence, dataclasses.replace(config, reid_window_s=0.0))
    assert all(len(ids) == 1 for ids in with_reid) and len(set.union(*with_reid)) == 2
    assert sum(len(ids) for ids in without) == 3  # the scene does lose a label: without re-identification, a new ID
