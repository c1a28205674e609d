"""Issue 19: a person whose clothing the sensor cannot read (no reading on 90 % of its pixels): a dark top, dark trousers.

The paper's occlusion test (III-D) takes a part for hidden when the grid does not see its cells, and
a cell behind a pixel with no reading is not seen: the torso of a person in a dark top reads hidden
and the tracking pauses although nothing stands in front of them. Ours: a part is hidden only where a
measured surface stands in front of it (pixels with no reading hide nothing), a part drawn on a pixel
that reads nothing where a static surface was measured before costs nothing (it cannot tell), and no
body part goes through the floor. Here a person in a dark top walks across a room in front of a wall
the sensor reads; the same frames are tracked by OURS and by the paper's occlusion test (a tracker
whose people see no blank pixels), which must pause, so the test can fail.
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
from occlupose.tracker import PersonTracker, Tracker, TrackerConfig

FPS = 15.0
SEED = 11
FAST = dict(n_particles=40, n_layers=2)


def _dark_scenario(name: str, duration_s: float, clothing: str, stream: int, start_xy, moves, height_m: float = 1.75,
                   room=None, furniture=()):
    """One person (``height_m``) in dark ``clothing`` in a 6 x 5 m room (``room``: extra room keys,
    e.g. an open side) before one Kinect v1; ``moves(choreography)`` gives their motion from ``start_xy``."""
    base = {"name": name, "duration_s": duration_s, "fps": FPS, "seed": SEED, "room": {"size_m": [6.0, 5.0, 2.8], **(room or {})},
            **({"furniture": list(furniture)} if furniture else {}),
            "cameras": [{"name": "kinect", "sensor": "kinect_v1", "position_m": [3.0, 0.25, 1.9], "look_at_m": [3.0, 3.4, 0.8]}]}
    draft = parse_scenario(base, base["name"])
    person = Choreography(draft, BodyDimensions(height_m, 1.0), np.random.default_rng([SEED, stream]), start_xy, 0.0)
    moves(person)
    people = [{"id": 1, "dark_clothing": clothing, "segments": person.segments}]
    return parse_scenario({**base, "people": people}, base["name"])


def _scenario():
    """A dark top: a person walks across the room."""
    return _dark_scenario("dark_top", 6.0, "top", 0, (0.6, 3.3), lambda person: person.walk((5.4, 3.3), speed=0.8))


@pytest.fixture(scope="module")
def runs():
    """Per run (ours; the paper's occlusion test, where every pixel without a reading leaves its
    cells unseen): per frame, the paused flags of the people and the joint error of those not paused."""
    scenario = _scenario()
    sim = Simulation(scenario)
    box = GridBox((0.0, 0.0, 0.0), scenario.room_size_m, scenario.grid_resolution_m)
    frames = [sim.render_frame(frame).depth_m for frame in range(scenario.n_frames)]
    out = {}
    for name in ("ours", "paper"):
        tracker = Tracker(sim.cameras, box, TrackerConfig(method="ours", **FAST), seed=0, fps=FPS)
        with pytest.MonkeyPatch.context() as patch:
            if name == "paper":
                ours = PersonTracker.step

                def paper_step(self, label, grid, depth_m, masks, rng, soft_ok=None, unknown=None, blank=None):
                    return ours(self, label, grid, depth_m, masks, rng, soft_ok, unknown, None)

                patch.setattr(PersonTracker, "step", paper_step)
            paused, errors = [], []
            for frame, depth_m in enumerate(frames):
                estimate = tracker.step(depth_m, frame, frame / FPS)
                paused.append([p.paused for p in estimate.people])
                live = [p.joints_m for p in estimate.people if not p.paused]
                errors.append(frame_joint_error(live, sim.positions[frame, 0, :N_JOINTS]))
        out[name] = (paused, np.array(errors))
    return out


def test_a_person_in_a_dark_top_is_tracked_not_paused(runs):
    paused, errors = runs["ours"]
    tracked = [k for k, flags in enumerate(paused) if flags]
    assert tracked, "nobody was ever tracked"
    after = range(tracked[0], len(paused))
    live = np.mean([not all(paused[k]) if paused[k] else False for k in after])
    assert live >= 0.9, f"tracked (not paused) in {live:.0%} of the frames after acquisition"
    assert np.nanmedian(errors[tracked[0]:]) < 0.15, f"median error {100 * np.nanmedian(errors[tracked[0]:]):.1f} cm"


def test_the_papers_occlusion_test_pauses_the_same_person(runs):
    """The control: with no-reading pixels hiding the cells behind them, the torso reads hidden."""
    paused, _ = runs["paper"]
    frames = [flags for flags in paused if flags]
    assert frames and np.mean([all(flags) for flags in frames]) > 0.5


def _trousers_scenario():
    """Dark trousers: a person walks in front of a wall the sensor reads, then stands still."""
    return _dark_scenario("dark_trousers", 4.0, "trousers", 1, (1.2, 3.3),
                          lambda person: person.walk((2.8, 3.3), speed=0.8).idle(3.0))


def test_legs_the_sensor_cannot_read_stand_on_the_floor():
    """Dark trousers: nothing hides the legs, so the occlusion test calls them visible, but their
    pixels read nothing and cost nothing wherever the legs are drawn. Ours treats such legs as hidden
    ones (standing on the floor under the pelvis); the control (the legs estimated anyway) lets them
    float, so the test can fail."""
    from occlupose.joints import JOINT_INDEX

    scenario = _trousers_scenario()
    sim = Simulation(scenario)
    box = GridBox((0.0, 0.0, 0.0), scenario.room_size_m, scenario.grid_resolution_m)
    frames = [sim.render_frame(frame).depth_m for frame in range(scenario.n_frames)]
    legs = [JOINT_INDEX[n] for n in ("left_knee", "left_foot", "right_knee", "right_foot")]
    still = range(int(2.5 * FPS), scenario.n_frames)  # standing still (the walk ends at 2 s)
    out = {}
    for name in ("ours", "estimated"):
        tracker = Tracker(sim.cameras, box, TrackerConfig(method="ours", **FAST), seed=0, fps=FPS)
        with pytest.MonkeyPatch.context() as patch:
            if name == "estimated":
                patch.setattr(PersonTracker, "_unread_legs", lambda self, depth_m: np.zeros(10, dtype=bool))
            errors, unread = [], []
            for frame, depth_m in enumerate(frames):
                estimate = tracker.step(depth_m, frame, frame / FPS)
                if frame in still and estimate.people:
                    person = estimate.people[0]
                    errors.append(np.linalg.norm(person.joints_m[legs] - sim.positions[frame, 0, legs], axis=1).mean())
                    unread.append(not person.parts_visible[6] and not person.parts_visible[8])
        assert len(errors) == len(still), f"{name}: the person was tracked in {len(errors)} of {len(still)} still frames"
        out[name] = (float(np.median(errors)), float(np.mean(unread)))
    (ours, unread), (control, _) = out["ours"], out["estimated"]
    # measured when written: ours 13.6 cm (the legs taken for unread in 61 % of the still frames; the
    # pelvis, in the trousers too, is placed by the torso's upper part alone), the control 33.0 cm
    assert unread > 0.5, f"the legs were taken for unread in {unread:.0%} of the still frames"
    assert ours < 0.2, f"legs on the floor: median knee and ankle error {100 * ours:.1f} cm"
    assert control > 1.5 * ours, f"control {100 * control:.1f} cm against ours {100 * ours:.1f} cm"


def _behind_table_scenario():
    """A dark top behind a table, the wall behind out of the sensor's reach (the room open on that
    side): a person of 1.55 m walks behind the table and stands there."""
    table = {"type": "table", "name": "table", "position_m": [3.0, 2.55], "yaw_deg": 0.0, "size_m": [1.6, 0.8, 0.76]}
    return _dark_scenario("dark_top_behind_table", 7.0, "top", 2, (1.0, 3.3), lambda person: person.walk((3.0, 3.3), speed=0.8).idle(4.5),
                          height_m=1.55, room={"open_sides": ["y+"]}, furniture=[table])


def test_a_body_does_not_sink_behind_the_table_under_its_own_head():
    """A dark top reads nothing and, with no wall read behind it, each torso pixel drawn there costs the
    mismatch; behind the table a drawn torso costs nothing (the occlusion-aware pixels). Without the
    crown prior the body crouches behind the table, its head under the person's measured one; with
    it the body's top stays at the highest point the label measures above it. The control (the
    prior off) must sink, so the test can fail."""
    from occlupose.joints import JOINT_INDEX

    scenario = _behind_table_scenario()
    sim = Simulation(scenario)
    box = GridBox((0.0, 0.0, 0.0), scenario.room_size_m, scenario.grid_resolution_m)
    frames = [sim.render_frame(frame).depth_m for frame in range(scenario.n_frames)]
    head, standing = JOINT_INDEX["head"], range(int(3.0 * FPS), scenario.n_frames)  # behind the table from 2.5 s
    sunk = {}
    for prior in (50.0, 0.0):
        tracker = Tracker(sim.cameras, box, TrackerConfig(method="ours", crown_prior=prior, **FAST), seed=0, fps=FPS)
        drops = []
        for frame, depth_m in enumerate(frames):
            estimate = tracker.step(depth_m, frame, frame / FPS)
            live = [p for p in estimate.people if not p.paused]
            if frame in standing:
                assert live, f"crown_prior {prior}: nobody tracked at frame {frame}"
                drops.append(sim.positions[frame, 0, head, 2] - live[0].joints_m[head, 2])
        sunk[prior] = float(np.max(drops))
    # measured when written: the head at most 12.5 cm under the true one with the prior (which allows
    # CROWN_MARGIN_M, 10 cm), 25.2 cm without it
    assert sunk[50.0] < 0.15, f"with the crown prior the head sank {100 * sunk[50.0]:.1f} cm under the person's"
    assert sunk[0.0] > 0.18, f"the control sank only {100 * sunk[0.0]:.1f} cm: the test cannot fail"
