"""Recorded motion for scenarios: read a file, cut a clip, retarget it to a body, resample it.

Dispatch by extension: ``.bvh`` (Bandai-Namco, CMU), ``.amc`` (HDM05 / CMU ASF-AMC; the skeleton is
the ``.asf`` of the same actor in the same folder, e.g. ``HDM_bd.asf`` for ``HDM_bd_*.amc``) and
``.txt`` (UTKinect-Action3D skeletons). A UTKinect take can be cut to one ``part`` found from the
hip height: ``sit_down``, ``seated``, ``stand_up`` or ``sit`` (all three).
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

from .motion_asf_amc import read_asf_amc
from .motion_bvh import read_bvh
from .motion_files import SourceMotion
from .motion_utkinect import read_utkinect, segment_sit_stand
from .retarget import retarget
from .skeleton import BodyDimensions, Motion

__all__ = ["load_motion_file", "read_source", "PARTS"]

PARTS = ("sit_down", "seated", "stand_up", "sit")


def _asf_for(amc: Path) -> Path:
    stem = amc.stem.split("_")
    candidates = [amc.with_name("_".join(stem[:k]) + ".asf") for k in range(len(stem) - 1, 0, -1)]
    for candidate in candidates:
        if candidate.exists():
            return candidate
    raise FileNotFoundError(f"{amc}: no ASF skeleton found beside it (looked for {', '.join(c.name for c in candidates)})")


@lru_cache(maxsize=64)
def read_source(path: str) -> SourceMotion:
    """Read a motion file (cached: suites reuse clips)."""
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: motion file not found")
    suffix = p.suffix.lower()
    if suffix == ".bvh":
        return read_bvh(p)
    if suffix == ".amc":
        return read_asf_amc(_asf_for(p), p)
    if suffix == ".txt":
        return read_utkinect(p)
    raise ValueError(f"{p}: expected a .bvh, .amc or UTKinect .txt motion file, got {suffix or 'no extension'}")


def _cut(source: SourceMotion, clip_s, part: str | None) -> SourceMotion:
    if part is not None:
        if part not in PARTS:
            raise ValueError(f"Expected part one of {', '.join(PARTS)}, got {part!r}")
        segments = {s.kind: s for s in segment_sit_stand(source)}
        if not segments:
            raise ValueError(f"{source.name}: no sit-down found to cut the part {part!r} from")
        if part == "sit":
            source = source.cut(segments["sit_down"].start_frame, segments["stand_up"].end_frame)
        else:
            source = source.cut(segments[part].start_frame, segments[part].end_frame)
    if clip_s is not None:
        start = int(round(clip_s[0] * source.fps))
        end = min(int(round(clip_s[1] * source.fps)), source.n_frames)
        if not 0 <= start < end:
            raise ValueError(f"{source.name}: clip {list(clip_s)} s is outside the motion (0..{source.n_frames / source.fps:.2f} s)")
        source = source.cut(start, end)
    return source


def load_motion_file(path, body: BodyDimensions, fps: float, clip_s=None, part: str | None = None) -> Motion:
    """The motion of a file on ``body`` at ``fps``: cut, retargeted, feet on the floor (seated parts
    keep the first frame's floor offset instead of snapping every frame)."""
    source = _cut(read_source(str(path)), clip_s, part)
    seated = part in PARTS
    motion = retarget(source.to_sim_points(), source.fps, body, source.name, floor_snap=not seated)
    return motion.resampled(fps) if not np.isclose(motion.fps, fps) else motion
