"""The varied suite (issue 18): drawn scenes, their checks and tags, the new furniture, open sides,
dark clothing, and the command line."""

from __future__ import annotations

import json
import re
import warnings
from pathlib import Path

import numpy as np
import pytest

from occlupose.cli import main
from occlupose.io import read_depth_png
from occlupose.sim.furniture import DEFAULT_SIZES, preset_boxes
from occlupose.sim.scenario import ScenarioError, load_scenario, parse_scenario
from occlupose.sim.simulate import Simulation, simulate
from occlupose.sim.suite import default_motion_dir
from occlupose.sim.varied import (TAGS, check_scene, draw_scene, draw_situation, measure_tags,
                                  scenario_toml, tracks as _tracks, varied_scenes)
from occlupose.sim.varied_rooms import VariedDistribution

MOTION_DIR = default_motion_dir()
DOCS = Path(__file__).resolve().parents[1] / "docs" / "varied.md"


@pytest.fixture(autouse=True)
def _quiet_fallbacks():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # clips absent without ../shared: their procedural fallbacks, with a warning
        yield


@pytest.fixture(scope="module")
def scenes():
    """Eight quick scenes of seed 3 (drawn only)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return varied_scenes(8, 3, quick=True, motion_dir=MOTION_DIR)


# ------------------------------------------------------------------------------ reproducibility
def test_the_same_seed_draws_the_same_scenes_byte_for_byte(scenes):
    again = varied_scenes(3, 3, quick=True, motion_dir=MOTION_DIR)
    assert [scenario_toml(s) for s in again] == [scenario_toml(s) for s in scenes[:3]]
    other = varied_scenes(3, 4, quick=True, motion_dir=MOTION_DIR)
    assert all(scenario_toml(a) != scenario_toml(b) for a, b in zip(other, scenes))


def test_a_rendered_scene_is_the_same_bytes_twice(scenes, tmp_path):
    scenario = scenes[0].scenario
    a, b = (simulate(scenario, tmp_path / name, progress=False, max_frames=3) for name in ("a", "b"))
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert len(files) > 5
    for name in files:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


def test_worker_processes_render_the_same_bytes_as_one_process(scenes, tmp_path):
    from dataclasses import replace

    from occlupose.sim.simulate import simulate_many

    short = [replace(s.scenario, duration_s=0.1) for s in scenes[:2]]
    one = simulate_many([(sc, tmp_path / "one" / sc.name, {"note.txt": sc.name}) for sc in short], 1, progress=False)
    two = simulate_many([(sc, tmp_path / "two" / sc.name, {"note.txt": sc.name}) for sc in short], 2, progress=False)
    assert [p.name for p in two] == [sc.name for sc in short]
    for a, b in zip(one, two):
        files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
        assert len(files) > 5 and Path("note.txt") in files
        for name in files:
            assert (a / name).read_bytes() == (b / name).read_bytes(), name
    with pytest.raises(ValueError, match="Expected n_jobs an integer >= 1, got 0"):
        simulate_many([], 0)


def test_the_scenario_file_reads_back_as_the_scene(scenes, tmp_path):
    for scene in scenes:
        path = tmp_path / f"{scene.scenario.name}.toml"
        path.write_text(scenario_toml(scene))
        back = load_scenario(path)
        assert back.tags == scene.tags and back.open_sides == scene.scenario.open_sides
        assert back.people == scene.scenario.people and back.furniture == scene.scenario.furniture
        assert back.cameras == scene.scenario.cameras


# ------------------------------------------------------------------------------ validity and tags
def test_every_drawn_scene_passes_its_checks_and_the_tags_are_what_it_shows(scenes):
    for scene in scenes:
        scenario = scene.scenario
        positions, present = _tracks(scenario)
        assert check_scene(scenario, positions, present) == []
        assert measure_tags(scenario, positions, present, scene.tags) == scene.tags
        assert scenario.duration_s == 5.0 and 1 <= len(scenario.people) <= 3 and len(scenario.cameras) in (1, 2)
        x, y, z = scenario.room_size_m
        assert 3.0 <= x <= 9.0 and 3.0 <= y <= 7.0 and 2.4 <= z <= 3.0
        for camera in scenario.cameras:
            assert 0.5 <= camera.position_m[2] <= 2.7
        for person in scenario.people:
            assert 1.50 <= person.height_m <= 1.95
        assert ("two_people" in scene.tags) == (len(scenario.people) >= 2)
        assert sum(t.startswith("sensor:") for t in scene.tags) == 1


def test_rejected_draws_are_reported_with_their_reason():
    rejected = [r for i in range(12) for r in draw_scene(i, 3, True, MOTION_DIR).rejected]
    assert rejected, "some of twelve draws are expected to be rejected"
    assert all(isinstance(attempt, int) and reason for attempt, reason in rejected)


def _one_walker(**person):
    return parse_scenario({
        "name": "check", "duration_s": 2.0, "seed": 1, "room": {"size_m": [6.0, 5.0, 2.8]},
        "cameras": [{"name": "c", "sensor": "kinect_v1", "position_m": [3.0, 0.2, 1.5], "look_at_m": [3.0, 3.0, 1.0]}],
        "furniture": [{"type": "box", "name": "box", "position_m": [3.0, 3.0], "size_m": [0.8, 0.8, 0.8]}],
        "people": [{"id": 1, "segments": [{"motion": "idle", "position_m": [2.0, 3.0], "params": {"duration_s": 3.0}}], **person},
                   {"id": 2, "segments": [{"motion": "idle", "position_m": [4.4, 3.0], "params": {"duration_s": 3.0}}]}]})


@pytest.mark.parametrize("change, reason", [
    (lambda p: p[:, 0] + [0.0, 0.0, 0.8], r"person 1's feet off the floor"),
    (lambda p: p[:, 0] - [0.0, 0.0, 0.2], r"person 1's feet below the floor"),
    (lambda p: p[:, 0] + [1.0, 0.0, 0.0], r"person 1 inside furniture"),
    (lambda p: p[:, 0] - [2.5, 0.0, 0.0], r"person 1 leaves the room"),
    (lambda p: p[:, 1] - [0.1, 0.0, 0.0], r"people 1 and 2 collide"),
    (lambda p: p[:, 0] + [0.0, -2.2, 0.0], r"person 1 in view only 0 %"),
])
def test_the_checks_find_each_kind_of_invalid_scene(change, reason):
    scenario = _one_walker()
    positions, present = _tracks(scenario)
    assert check_scene(scenario, positions, present) == []
    moved = positions.copy()
    moved[:, 0] = change(positions)
    problems = check_scene(scenario, moved, present)
    assert len(problems) == 1 and re.match(reason, problems[0]), problems


def test_a_seated_person_is_not_off_the_floor():
    scenario = parse_scenario({
        "name": "seated", "duration_s": 1.0, "seed": 1, "room": {"size_m": [6.0, 5.0, 2.8]},
        "cameras": [{"name": "c", "sensor": "kinect_v1", "position_m": [3.0, 0.2, 1.5], "look_at_m": [3.0, 3.0, 1.0]}],
        "furniture": [{"type": "armchair", "name": "seat", "position_m": [3.0, 3.5]}],
        "people": [{"id": 1, "segments": [{"motion": "sit_still", "seat": "seat", "params": {"duration_s": 2.0}}]}]})
    positions, present = _tracks(scenario)
    lifted = positions.copy()
    lifted[..., 2] += 0.1  # feet dangling 10 cm more: still seated
    assert check_scene(scenario, lifted, present) == []
    assert "seated_at_start" in measure_tags(scenario, positions, present)


def test_tags_measured_on_hand_made_scenes():
    scenario = _one_walker()
    tags = measure_tags(scenario)
    assert {"present_at_start", "two_people", "sensor:kinect_v1"} <= set(tags)
    assert "legs_hidden" not in tags and "background_out_of_range" not in tags and "camera_high" not in tags
    behind = parse_scenario({
        "name": "behind", "duration_s": 2.0, "seed": 1, "room": {"size_m": [6.0, 9.0, 2.8], "open_sides": ["y+"]},
        "cameras": [{"name": "c", "sensor": "azure_kinect_nfov_unbinned", "position_m": [3.0, 0.2, 2.3], "look_at_m": [3.0, 3.0, 1.0]}],
        "furniture": [{"type": "counter", "name": "counter", "position_m": [3.0, 2.2], "size_m": [2.0, 0.6, 1.05]}],
        "people": [{"id": 1, "segments": [{"motion": "idle", "position_m": [3.0, 2.9], "params": {"duration_s": 3.0}}]}]})
    tags = measure_tags(behind)
    assert {"present_at_start", "legs_hidden", "background_out_of_range", "camera_high", "open_side"} <= set(tags)


def test_tag_shares_match_the_documented_distribution():
    """Over 200 quick scenes of another seed than the one docs/varied.md was measured on, every
    tag's share is within 10 points of its documented share."""
    if MOTION_DIR is None:
        pytest.skip("../shared/data/motion is absent: the documented shares were measured with its clips")
    documented = {}
    for line in DOCS.read_text().splitlines():
        cells = [c.strip(" `") for c in line.strip().strip("|").split("|")]
        if len(cells) >= 5 and (cells[0] in TAGS or cells[0].startswith("sensor:")):
            documented[cells[0]] = float(cells[4].rstrip(" %")) / 100
    assert set(TAGS) <= set(documented), sorted(set(TAGS) - set(documented))
    counts = dict.fromkeys(documented, 0)
    n = 200
    for i in range(n):
        for tag in draw_scene(i, 7, True, MOTION_DIR).tags:
            counts[tag] += 1
    off = {tag: (round(counts[tag] / n, 3), share) for tag, share in documented.items() if abs(counts[tag] / n - share) > 0.10}
    assert not off, off


def test_the_situation_is_drawn_once_per_scene():
    dist = VariedDistribution()
    first = [draw_situation(np.random.default_rng([5, i]), dist) for i in range(300)]
    assert first == [draw_situation(np.random.default_rng([5, i]), dist) for i in range(300)]
    share = lambda key: np.mean([bool(s[key]) for s in first])
    assert abs(share("present_at_start") - dist.p_present_at_start) < 0.1
    assert abs(np.mean([s["people"] >= 2 for s in first]) - 0.4) < 0.1
    assert {s["sensor"] for s in first} == set(dist.sensors)


def test_a_distribution_with_an_unknown_sensor_is_refused():
    with pytest.raises(ValueError, match="Expected sensors among kinect_v1, .*, got lidar"):
        VariedDistribution(sensors=("lidar",))


@pytest.mark.parametrize("count, seed, message", [(0, 1, "count an integer >= 1, got 0"), (2, -1, "seed an integer >= 0, got -1"),
                                                   (1.5, 1, "count an integer >= 1, got 1.5"), (2, "1", "seed an integer >= 0, got '1'")])
def test_varied_scenes_rejects_bad_arguments(count, seed, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        varied_scenes(count, seed)


# ------------------------------------------------------------------------------ the new parts
@pytest.mark.parametrize("kind", ["counter", "bed", "armchair", "bookshelf", "wall"])
def test_new_furniture_fills_its_footprint_and_height(kind):
    w, d, h = DEFAULT_SIZES[kind]
    boxes = np.array(preset_boxes(kind, (w, d, h)))
    lo, hi = boxes[:, :3] - boxes[:, 3:6], boxes[:, :3] + boxes[:, 3:6]
    assert (lo[:, 0] >= -w / 2 - 1e-9).all() and (hi[:, 0] <= w / 2 + 1e-9).all()
    assert (lo[:, 1] >= -d / 2 - 1e-9).all() and (hi[:, 1] <= d / 2 + 1e-9).all()
    assert lo[:, 2].min() == pytest.approx(0.0) and (hi[:, 2].max() == pytest.approx(h) or kind == "bed")
    if kind in ("counter", "bookshelf", "wall"):  # solid: a ray at mid-height through the front meets it
        mid = boxes[(lo[:, 2] < h / 2) & (hi[:, 2] > h / 2)]
        assert len(mid) and (mid[:, 3] * 2 >= 0.9 * w).all()


def _corridor(open_sides):
    return parse_scenario({
        "name": "open", "duration_s": 0.1, "seed": 2, "room": {"size_m": [4.0, 4.0, 2.6], "open_sides": open_sides},
        "cameras": [{"name": "c", "sensor": "kinect_v1", "position_m": [2.0, 0.1, 1.3], "look_at_m": [2.0, 3.0, 1.3]}],
        "furniture": [{"type": "box", "position_m": [1.0, 2.0]}]})


def test_an_open_side_gives_no_reading_where_the_wall_was(tmp_path):
    closed = Simulation(_corridor([])).render_frame(0).depth_m["c"]
    opened = Simulation(_corridor(["y+"])).render_frame(0).depth_m["c"]
    centre = (slice(200, 280), slice(280, 360))  # straight ahead, level: the far wall 3.9 m away
    assert np.median(closed[centre]) == pytest.approx(3.9, abs=0.05)
    assert (opened[centre] == 0).mean() > 0.99
    with pytest.raises(ScenarioError, match=r"'open_sides' must list distinct sides among x-, x\+, y-, y\+, got \['z\+'\]"):
        _corridor(["z+"])


def test_dark_clothing_reads_no_depth_on_what_it_covers():
    base = {"name": "dark", "duration_s": 0.1, "seed": 3, "room": {"size_m": [6.0, 5.0, 2.8]},
            "cameras": [{"name": "c", "sensor": "kinect_v1", "position_m": [3.0, 0.2, 1.2], "look_at_m": [3.0, 3.0, 0.9]}]}
    person = {"id": 1, "segments": [{"motion": "idle", "position_m": [3.0, 2.5], "yaw_deg": -90.0, "params": {"duration_s": 1.0}}]}
    plain = Simulation(parse_scenario({**base, "people": [person]})).render_frame(0)
    dark = Simulation(parse_scenario({**base, "people": [{**person, "dark_clothing": "trousers"}]})).render_frame(0)
    rows = lambda mask: np.flatnonzero(mask.any(axis=1))
    legs_plain, legs_dark = plain.masks["c"], dark.masks["c"]
    top = rows(legs_plain == 1).min()
    height = rows(legs_plain == 1).max() - top
    shins = slice(top + int(0.55 * height), top + int(0.8 * height))  # knees and shins: trousers, no feet
    assert (legs_dark[shins] == 1).sum() < 0.2 * (legs_plain[shins] == 1).sum()
    head_rows = slice(top, top + 15)
    assert (legs_dark[head_rows] == 1).sum() == (legs_plain[head_rows] == 1).sum()
    with pytest.raises(ScenarioError, match="'dark_clothing' must be one of top, trousers, got 'cape'"):
        parse_scenario({**base, "people": [{**person, "dark_clothing": "cape"}]})


# ------------------------------------------------------------------------------ command line
def test_cli_renders_a_varied_suite_with_its_files(tmp_path, capsys):
    out = tmp_path / "varied"
    assert main(["simulate", "--suite", "varied", str(out), "--count", "1", "--seed", "2", "--quick", "--quiet"]) == 0
    assert "rendered 1 scenes of the varied suite (seed 2)" in capsys.readouterr().out
    summary = json.loads((out / "suite.json").read_text())
    assert summary["count"] == 1 and summary["scenes"][0]["name"] == "varied000"
    scene = out / "varied000"
    assert load_scenario(scene / "scenario.toml").tags == tuple(summary["scenes"][0]["tags"])
    assert json.loads((scene / "scenario.json").read_text())["tags"] == summary["scenes"][0]["tags"]
    assert len(list((scene / "depth").rglob("*.png"))) == 150 * len(load_scenario(scene / "scenario.toml").cameras)
    depth = read_depth_png(sorted((scene / "depth").rglob("*.png"))[0])
    assert depth.max() > 0


@pytest.mark.parametrize("argv, message", [
    (["--count", "0"], "--count must be an integer >= 1, got '0'"),
    (["--seed", "-1"], "--seed must be an integer >= 0, got '-1'"),
    (["--seed", "1.5"], "--seed must be an integer >= 0, got '1.5'"),
    (["--count", "two"], "--count must be an integer >= 1, got 'two'"),
    (["--sensors", "kinect_v1,lidar"], "--sensors: unknown sensor 'lidar' (expected some of: kinect_v1, "),
    (["--jobs", "0"], "--jobs must be an integer >= 1, got '0'"),
])
def test_cli_rejects_bad_varied_flags_in_one_line(argv, message, tmp_path, capsys):
    assert main(["simulate", "--suite", "varied", str(tmp_path / "out"), *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"occlupose: {message}") and "\n" not in err
    assert not (tmp_path / "out").exists()


def test_cli_varied_flags_belong_to_the_varied_suite(tmp_path, capsys):
    assert main(["simulate", "--suite", "paper", str(tmp_path / "out"), "--count", "3"]) == 2
    assert "--count, --seed and --sensors are for --suite varied" in capsys.readouterr().err
