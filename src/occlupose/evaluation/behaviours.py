"""Stage 1's two behaviours against OpenCV's subtractors (issue 5): on :func:`chair_scenario`, an empty
room whose chair is moved, how many frames each method takes to release the moved chair's pixels,
and how much false foreground it shows in the empty room. The methods and the mask scores are
:mod:`occlupose.evaluation.background`'s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..io import open_recording
from .background import _RELEASE_SHARE, DEFAULT_METHODS, TUNED, HMMMaskParams, _bold_best, _check_methods, _fmt, _run, _truth

__all__ = ["BehaviourRow", "chair_scenario", "moved_region", "background_behaviours", "behaviour_table_markdown"]


@dataclass(frozen=True)
class BehaviourRow:
    """One method on the chair scenario: frames after the move until the chair's pixels are
    released (under 5 % foreground for good; ``released`` False: still not at the last frame,
    ``release_frames`` is then the frames seen), and false foreground in the empty room."""

    method: str
    release_frames: int
    released: bool
    false_pixels_per_frame: float
    false_cells_per_frame: float | None  # HMM methods only


def chair_scenario(duration_s: float = 30.0, move_at_s: float = 20.0, seed: int = 2015):
    """The suite's seq13 room with nobody in it: its chair (2.3, 2.3) is moved to (3.9, 2.4) at
    ``move_at_s`` over 1.5 s (the full suite's 20 s by default, when MOG2's automatic learning
    rate has settled at 1 / history), seen by the suite's Kinect."""
    from ..sim.scenario import parse_scenario
    from ..sim.suite import KINECT, ROOM, SEQUENCES

    if not 0 < move_at_s < duration_s - 1.5:
        raise ValueError(f"Expected 0 < move_at_s < duration_s - 1.5 s (the move lasts 1.5 s), got {move_at_s!r} and {duration_s!r}")
    spec = next(s for s in SEQUENCES if s.name == "seq13_chair_moved")
    chair = dict(spec.furniture[0], name="chair")
    chair["moves"] = [{**chair["moves"][0], "at_s": float(move_at_s)}]
    return parse_scenario({"name": "chair_moved_empty", "description": "an empty room whose chair is moved",
                           "duration_s": float(duration_s), "fps": 30.0, "seed": seed, "room": {"size_m": list(ROOM)},
                           "furniture": [chair], "cameras": [dict(KINECT)]}, "chair_moved_empty")


def moved_region(scenario, furniture_name: str) -> tuple[dict, int, int]:
    """The pixels a furniture move changes, per camera (``(H, W)`` bool), and the frames at which
    the move starts and ends. A pixel is in the region when the furniture is what the camera sees
    there before or after the move (its new place and its ghost) and the two views differ (another
    object, or the depth by more than 2 cm); people are left out of both renders."""
    from ..sim.render import render
    from ..sim.simulate import FURNITURE_ID_BASE, Simulation

    names = [f.name for f in scenario.furniture]
    if furniture_name not in names:
        raise ValueError(f"Expected a furniture name among {names}, got {furniture_name!r}")
    item = scenario.furniture[names.index(furniture_name)]
    if not item.moves:
        raise ValueError(f"Expected {furniture_name!r} to move in scenario {scenario.name!r}, it has no moves")
    move = min(item.moves, key=lambda m: m.at_s)
    start = int(math.floor(move.at_s * scenario.fps))
    end = min(int(math.ceil((move.at_s + move.duration_s) * scenario.fps)), scenario.n_frames - 1)
    sim = Simulation(replace(scenario, people=()))
    before, after = sim.primitives(start), sim.primitives(end)
    object_id = FURNITURE_ID_BASE + names.index(furniture_name)
    regions = {}
    for camera in sim.cameras:
        a, b = render(camera, before), render(camera, after)
        shows = (a.object_id == object_id) | (b.object_id == object_id)
        regions[camera.name] = shows & ((a.object_id != b.object_id) | (np.abs(a.depth_m - b.depth_m) > 0.02))
    return regions, start, end


def background_behaviours(sequence_dir, scenario, furniture_name: str = "chair", methods=DEFAULT_METHODS, tuned=None,
                          hmm: HMMMaskParams = HMMMaskParams(), warmup_frames: int = 30) -> list[BehaviourRow]:
    """The two behaviours on ``scenario`` rendered in ``sequence_dir``.

    Release: frames from the end of the move until the moved region's pixels (:func:`moved_region`,
    less the people's and those without a reading) are under 5 % foreground in every later frame.
    Empty room: foreground pixels outside the people's masks, and MOVING cells (HMM methods, when
    the scenario has nobody), per frame from ``warmup_frames`` to the start of the move.
    """
    methods = _check_methods(methods)
    tuned = TUNED if tuned is None else dict(tuned)
    folder = Path(sequence_dir)
    regions, start, end = moved_region(scenario, furniture_name)
    reader = open_recording(folder)
    if len(reader) != scenario.n_frames or set(regions) != {c.name for c in reader.cameras}:
        raise ValueError(f"{folder}: expected the rendering of scenario {scenario.name!r} ({scenario.n_frames} frames, cameras "
                         f"{sorted(regions)}), got {len(reader)} frames and cameras {[c.name for c in reader.cameras]}")
    if not 0 <= warmup_frames < start:
        raise ValueError(f"Expected warmup_frames in 0..{start - 1} (the move starts at frame {start}), got {warmup_frames!r}")
    false_pixels, false_cells, empty_frames = dict.fromkeys(methods, 0), dict.fromkeys(methods, 0), 0
    last_bad, last_frame = dict.fromkeys(methods, end - 1), end
    for frame, out in _run(reader, methods, tuned, hmm):
        people = {c.name: _truth(folder, c, frame.index) for c in reader.cameras}
        empty_frames += warmup_frames <= frame.index < start
        last_frame = max(last_frame, frame.index)
        for method, (masks, _, cells) in out.items():
            if warmup_frames <= frame.index < start:
                false_pixels[method] += sum(int(np.count_nonzero(m & ~people[n] & (frame.depth_m[n] > 0))) for n, m in masks.items())
                false_cells[method] += cells or 0
            elif frame.index >= end:
                region = {n: regions[n] & ~people[n] & (frame.depth_m[n] > 0) for n in masks}
                seen = sum(int(np.count_nonzero(region[n])) for n in masks)
                lit = sum(int(np.count_nonzero(masks[n] & region[n])) for n in masks)
                if seen and lit >= _RELEASE_SHARE * seen:
                    last_bad[method] = frame.index
    rows = []
    for method in methods:
        cells = false_cells[method] / empty_frames if method.startswith("hmm") and not scenario.people else None
        rows.append(BehaviourRow(method, last_bad[method] - end + 1, last_bad[method] < last_frame,
                                 false_pixels[method] / empty_frames, cells))
    return rows


def behaviour_table_markdown(rows, fps: float = 30.0) -> str:
    """Rows of :func:`background_behaviours` as a Markdown table (best in bold)."""
    rows = list(rows)
    if not rows:
        raise ValueError("Expected at least one BehaviourRow, got none")
    release = [r.release_frames if r.released else math.inf for r in rows]
    pixels = [r.false_pixels_per_frame for r in rows]
    cells = [math.nan if r.false_cells_per_frame is None else r.false_cells_per_frame for r in rows]
    marks = (_bold_best(release, min), _bold_best(pixels, min, 1), _bold_best(cells, min, 1))
    lines = ["| method | frames until the moved chair is background | false foreground pixels / frame, empty room "
             "| false moving cells / frame, empty room |", "|---|---|---|---|"]
    for i, row in enumerate(rows):
        text = f"{row.release_frames} ({row.release_frames / fps:.1f} s)" if row.released else f"> {row.release_frames} (never)"
        text = f"**{text}**" if marks[0][i] and row.released else text
        lines.append(f"| {row.method} | {text} | {_fmt(pixels[i], 1, marks[1][i])} | {_fmt(cells[i], 1, marks[2][i])} |")
    return "\n".join(lines) + "\n"
