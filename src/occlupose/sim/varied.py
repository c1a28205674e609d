"""The ``varied`` suite: scenes drawn at random from a documented distribution (issue 18).

The ``paper`` suite's fifteen scenes were designed by hand and the tracker was tuned on them. This
suite draws rooms, furniture, cameras, sensors, people and their motions from the distribution of
:class:`VariedDistribution` (docs/varied.md lists it with the tags' expected shares), so that a
figure measured on it is a measurement, not a fit. Scene ``i`` of seed ``s`` is drawn from
``numpy.random.default_rng([s, i, attempt])``: the same seed gives the same scenes, byte for byte.

Every drawn scene is checked (:func:`check_scene`): nobody inside furniture, a wall or another
person, feet on the floor or on a seat, everyone inside the room, and everyone in view of some
camera for most of the time they are there. A scene that fails is drawn again (next ``attempt``);
what was rejected, and why, is kept (:class:`DrawnScene.rejected`) and written to ``suite.json``.

Its tags (:func:`measure_tags`) are measured on the drawn scene, not taken from what was intended:
``present_at_start`` (a person in view at frame 0), ``seated_at_start``, ``legs_hidden`` (for 1 s or
more a person's torso is seen while both knees and both ankles are seen by no camera: furniture in
the way or out of the image), ``background_out_of_range`` (over 10 % of some camera's image has
nothing within its sensor's range), ``camera_high`` (a camera 2 m or more above the floor),
``two_people`` (two or more), ``three_people``, ``two_cameras``, ``moved_furniture``, ``dropout``
(someone wears clothing the sensor cannot read), ``still_and_passer``, ``open_side`` and the
sensor (``sensor:<name>``).
"""

from __future__ import annotations

import json
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .checks import TAGS, check_scene, measure_tags, tracks
from .scenario import Scenario, ScenarioError, parse_scenario
from .varied_people import _Draw
from .varied_rooms import VariedDistribution

__all__ = ["DrawnScene", "draw_scene", "varied_scenes", "check_scene", "measure_tags", "render_varied",
           "scenario_toml", "TAGS"]

_MAX_ATTEMPTS = 100
_SITUATION_ROUNDS = 5


@dataclass(frozen=True, eq=False)
class DrawnScene:
    """A valid scene: its scenario dictionary (as written to ``scenario.toml``), the parsed scenario,
    its measured tags and the attempts rejected before it (``(attempt, reason)``)."""

    data: dict
    scenario: Scenario
    tags: tuple[str, ...]
    rejected: tuple[tuple[int, str], ...] = field(default=())


# ------------------------------------------------------------------------------ the draw
def draw_situation(rng, dist: VariedDistribution) -> dict:
    """What a scene shows, drawn once per scene (its geometry is drawn again until valid, so a
    situation that is hard to build is not drawn less often than the distribution says)."""
    u = lambda: float(rng.random())
    count = int(rng.choice([1, 2, 3], p=np.array(dist.people_weights) / sum(dist.people_weights)))
    present = u() < dist.p_present_at_start
    seated = present and u() < dist.p_seated_given_present
    situation = {
        "sensor": str(rng.choice(list(dist.sensors))),
        "open_kind": str(rng.choice(["far", "doorway", "corridor"])) if u() < dist.p_open_side else None,
        "corner": u() < dist.p_corner,
        "two_cameras": u() < dist.p_two_cameras,
        "people": count,
        "still_and_passer": count >= 2 and u() < dist.p_still_and_passer,
        "present_at_start": present,
        "seated_at_start": seated,
        "moving_at_start": present and not seated and u() < dist.p_moving_given_present,
        "legs_hidden": u() < dist.p_legs_hidden,
        "moved_furniture": u() < dist.p_moved_furniture,
        "dropout": str(rng.choice(["top", "trousers"])) if u() < dist.p_dropout else None,
    }
    situation["dropout_person"] = int(rng.integers(1, count + 1))
    return situation


def _clean(value):
    """JSON/TOML-safe copy: numpy scalars to Python, floats rounded, None dropped."""
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items() if v is not None}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return round(float(value), 4)
    return value


# ------------------------------------------------------------------------------ the suite
def draw_scene(index: int, seed: int, quick: bool = False, motion_dir=None, dist: VariedDistribution = VariedDistribution()) -> DrawnScene:
    """Scene ``index`` of the varied suite of ``seed``: its situation drawn from ``default_rng([seed, index])``,
    its geometry from ``default_rng([seed, index, attempt])`` for attempt 1, 2, ... until valid (at most
    100). A situation that no geometry realises in 100 attempts is drawn again (``default_rng([seed,
    index, 0, round])``, at most 5 rounds); every rejected attempt is kept with its reason."""
    name = f"varied{index:03d}"
    duration = 5.0 if quick else 20.0
    rejected = []
    for round_ in range(_SITUATION_ROUNDS):
        situation = draw_situation(np.random.default_rng([seed, index] if round_ == 0 else [seed, index, 0, round_]), dist)
        for attempt in range(_MAX_ATTEMPTS):
            rng = np.random.default_rng([seed, index, attempt + 1] if round_ == 0 else [seed, index, attempt + 1, round_])
            draw = _Draw(rng, dist, situation, name, duration, int(rng.integers(0, 2**31)), motion_dir)
            try:
                draw.room()
                draw.cameras()
                draw.furnish()
                draw.people()
                data = _clean(draw.scene_dict(draw.plans))
                scenario = parse_scenario(data, name, str(motion_dir or "."))
                positions, present = tracks(scenario, [plan["_motions"] for plan in draw.plans])
                problems = check_scene(scenario, positions, present)
            except ValueError as exc:  # ScenarioError, or a motion that cannot be made (a path turning back on itself)
                problems = [str(exc)]
            if problems:
                rejected.append((round_ * _MAX_ATTEMPTS + attempt, problems[0]))
                continue
            tags = measure_tags(scenario, positions, present, draw.intent)
            data["tags"] = list(tags)
            return DrawnScene(data, parse_scenario(data, name, str(motion_dir or ".")), tags, tuple(rejected))
    raise ScenarioError(f"{name} (seed {seed}): no valid scene in {_SITUATION_ROUNDS} situations of {_MAX_ATTEMPTS} attempts; "
                        f"last: {rejected[-1][1]}")


def varied_scenes(count: int, seed: int, quick: bool = False, motion_dir=None, dist: VariedDistribution = VariedDistribution()) -> list[DrawnScene]:
    """The ``count`` scenes of the varied suite of ``seed`` (drawing and checking only, no rendering)."""
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
        raise ValueError(f"Expected count an integer >= 1, got {count!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"Expected seed an integer >= 0, got {seed!r}")
    return [draw_scene(i, int(seed), quick, motion_dir, dist) for i in range(int(count))]


def scenario_toml(scene: DrawnScene) -> str:
    import tomli_w

    return tomli_w.dumps(scene.data)


def render_varied(out_dir, count: int, seed: int, quick: bool = False, motion_dir=None, progress: bool = True,
                  dist: VariedDistribution = VariedDistribution(), jobs: int = 1) -> list[Path]:
    """Draw and render the varied suite into ``out_dir/<scene>`` (each with its ``scenario.toml``), and
    ``out_dir/suite.json`` (the distribution, every scene's tags and the rejected draws). ``jobs``:
    worker processes rendering scenes side by side (the files do not depend on it)."""
    from .simulate import simulate_many
    from ..io.sequence import _atomic_write_text

    out = Path(out_dir)
    scenes = varied_scenes(count, seed, quick, motion_dir, dist)
    out.mkdir(parents=True, exist_ok=True)
    folders = simulate_many([(s.scenario, out / s.scenario.name, {"scenario.toml": scenario_toml(s)}) for s in scenes],
                            jobs, progress)
    reasons: dict[str, int] = {}
    for scene in scenes:
        for _, reason in scene.rejected:
            key = re.sub(r"\[[-\d., ]+\]", "[...]", reason.split(" at ")[0].split(" (")[0])  # numbers and lists of them
            key = re.sub(r"-?\d+(\.\d+)?", "N", key)
            reasons[key] = reasons.get(key, 0) + 1
    summary = {"suite": "varied", "seed": int(seed), "count": int(count), "quick": bool(quick), "distribution": _clean(asdict(dist)),
               "scenes": [{"name": s.scenario.name, "tags": list(s.tags), "rejected": [list(r) for r in s.rejected]} for s in scenes],
               "rejected": sum(len(s.rejected) for s in scenes), "rejected_by_reason": dict(sorted(reasons.items()))}
    _atomic_write_text(out / "suite.json", json.dumps(summary, indent=1) + "\n")
    return folders
