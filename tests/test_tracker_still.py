"""Issue 4: a person seated and nearly still for 60 s stays tracked, with one ID and a bounded error.

The paper's HMM (III-A) turns an occupied cell that keeps still static after psi's ~76 frames, so a
seated person who barely moves would fade into the background and be lost. The tracker holds the
cells inside a tracked body "moving" (``TrackerConfig.hold_still_people``,
``OccupancyGrid.hold_moving``). Here a simulated person walks in, sits down on a couch (no table in
front: the legs stay in view, so the test measures the still-person feedback, not the occlusion
handling) and sits nearly still (procedural ``sit_still``: breathing, slow head and hand motion)
for 60 s. A control run without the feedback must lose the person within those 60 s, so the test
can fail.

To keep the suite affordable the scene is rendered once, at 15 fps (its 900 seated frames are still
12 times the 76 frames psi needs), straight into both trackers (no files), each with 40 particles x
2 layers; the control stops once it has lost the person for 4 s.
"""

from __future__ import annotations

import numpy as np
import pytest

from occlupose.demo import frame_joint_error
from occlupose.grid import GridBox
from occlupose.joints import N_JOINTS
from occlupose.sim.scenario import parse_scenario
from occlupose.sim.simulate import Simulation
from occlupose.sim.skeleton import BodyDimensions
from occlupose.sim.suite import Choreography
from occlupose.tracker import Tracker, TrackerConfig

FPS = 15.0
SEATED_S = 60.0
SEED = 4
FAST = dict(n_particles=40, n_layers=2)
LOST_FRAMES = int(4 * FPS)


def _scenario():
    """Walk in from the left edge of the view, turn, sit down on the couch (about 9.4 s in), sit
    still for 60 s; the scene ends as the sitting still does. Returns it and the sit-still start (s)."""
    base = {"name": "seated_still_60s", "duration_s": 10.0, "fps": FPS, "seed": SEED, "room": {"size_m": [6.0, 5.0, 2.8]},
            "furniture": [{"type": "couch", "name": "couch", "position_m": [2.0, 4.45]}],
            "cameras": [{"name": "kinect", "sensor": "kinect_v1", "position_m": [3.0, 0.25, 1.9], "look_at_m": [3.0, 3.4, 0.8]}]}
    draft = parse_scenario(base, base["name"])
    person = Choreography(draft, BodyDimensions(1.75, 1.0), np.random.default_rng([SEED, 0]), (0.35, 3.85), 0.0)
    person.walk((2.0, 3.85)).sit("couch", SEATED_S)
    *_, still, stand_up = person.segments
    assert still["motion"] == "sit_still" and stand_up["motion"] == "stand_up"
    people = [{"id": 1, "segments": person.segments[:-1]}]
    return parse_scenario({**base, "duration_s": stand_up["start_s"], "people": people}, base["name"]), still["start_s"]


@pytest.fixture(scope="module")
def runs():
    """Render the scene once, frame by frame, and track each frame twice: with the still-person
    feedback (every frame) and without it (until it has lost the seated person for 4 s).
    Returns the first sit-still frame, and per run (keyed by hold_still_people) the tracked IDs
    and the joint error (NaN when nobody is tracked) of each frame."""
    scenario, still_s = _scenario()
    still_from = int(np.ceil(still_s * FPS))
    sim = Simulation(scenario)
    box = GridBox((0.0, 0.0, 0.0), scenario.room_size_m, scenario.grid_resolution_m)
    trackers = {hold: Tracker(sim.cameras, box, TrackerConfig(method="ours", hold_still_people=hold, **FAST), seed=0, fps=FPS)
                for hold in (True, False)}
    ids = {True: [], False: []}
    errors = {True: [], False: []}
    for frame in range(scenario.n_frames):
        depth_m = sim.render_frame(frame).depth_m
        truth = sim.positions[frame, 0, :N_JOINTS]
        for hold, tracker in list(trackers.items()):
            estimate = tracker.step(depth_m, frame, frame / FPS)
            ids[hold].append(tuple(p.id for p in estimate.people))
            errors[hold].append(frame_joint_error([p.joints_m for p in estimate.people], truth))
            if not hold and frame >= still_from + LOST_FRAMES and not any(ids[hold][-LOST_FRAMES:]):
                del trackers[hold]  # the control has shown what it can show: stop paying for it
    return still_from, ids, {hold: np.array(e) for hold, e in errors.items()}


def test_a_person_seated_still_for_60_s_keeps_one_id(runs):
    still_from, ids, _ = runs
    held = ids[True]
    assert len(held) - still_from >= SEATED_S * FPS - 1  # the whole 60 s of sitting still were tracked
    seated = held[still_from:]
    lost = [i for i, frame in enumerate(seated) if len(frame) != 1]
    assert not lost, f"no single tracked person at {lost[0] / FPS:.1f} s of the 60 s (IDs {seated[lost[0]]})"
    assert len(set(seated)) == 1, f"the seated person changed ID: {sorted(set(seated))}"
    assert held[still_from - int(2 * FPS)] == seated[0]  # the ID it sat down with


def test_the_seated_pose_stays_accurate_for_60_s(runs):
    # measured with the tracker of ae2e38a (scene seed 4, tracker seed 0): mean 16.5 cm over the
    # 60 s, 95th percentile 20.0 cm, last 10 s 17.4 cm, worst frame 23.5 cm
    still_from, _, errors = runs
    seated = errors[True][still_from:]
    assert np.isfinite(seated).all()
    assert seated.mean() < 0.25
    assert np.percentile(seated, 95) < 0.30
    assert seated[-int(10 * FPS):].mean() < 0.25  # no slow drift as the cells would turn static


def test_without_the_feedback_the_seated_person_is_lost(runs):
    # control: the paper's grid alone absorbs the still person (measured at ae2e38a and 46f850a: first
    # lost 5.5 s after the sitting still began, psi's 76 frames plus the time the cells take to turn
    # static once they are read as occupied; flickering for 0.3 s, then lost for good)
    still_from, ids, _ = runs
    control = ids[False]
    assert control[still_from], "the person was not tracked when the sitting still began: the control shows nothing"
    assert len(control) < still_from + SEATED_S * FPS, "the person was never lost without the feedback"
    assert not any(control[-LOST_FRAMES:])
