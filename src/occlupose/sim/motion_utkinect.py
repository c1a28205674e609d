"""UTKinect-Action3D skeleton text as :class:`~occlupose.sim.motion_files.SourceMotion`
(:func:`read_utkinect`): the Kinect SDK v1 joints and limbs (:data:`KINECT_JOINTS`,
:data:`KINECT_LIMBS`), the axes change to z up, the repair of tracker glitches (spikes and jumps:
:func:`repair_glitches`; collapsing, stretching or flipping limbs: :func:`repair_bones`), and
:func:`segment_sit_stand`, which finds the sit-down, the seated hold and the stand-up of a take
from the hip-centre height (the rules are in the docstring of :mod:`~occlupose.sim.motion_files`).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import NamedTuple

import numpy as np
from scipy import ndimage

from .motion_files import SourceMotion, _rotation_to_z, _sim_map
from .skeleton import SIM_INDEX

__all__ = ["read_utkinect", "repair_glitches", "repair_bones", "Segment", "segment_sit_stand"]

log = logging.getLogger(__name__)


# ----------------------------------------------------------------------------------------------- UTKinect

KINECT_JOINTS: tuple[str, ...] = (
    "HipCenter", "Spine", "ShoulderCenter", "Head", "ShoulderL", "ElbowL", "WristL", "HandL", "ShoulderR", "ElbowR",
    "WristR", "HandR", "HipL", "KneeL", "AnkleL", "FootL", "HipR", "KneeR", "AnkleR", "FootR")
_KINECT_MAP = _sim_map(
    {"shoulder": "Shoulder{s}", "elbow": "Elbow{s}", "hand": "Wrist{s}", "hip": "Hip{s}", "knee": "Knee{s}",
     "foot": "Ankle{s}", "toe": "Foot{s}"}, ("L", "R"), (("Head", 1.0),), (("ShoulderCenter", 1.0),))
#: Limb bones (parent, child) whose short collapses are repaired, proximal first.
KINECT_LIMBS: tuple[tuple[str, str], ...] = (
    ("HipCenter", "ShoulderCenter"), ("ShoulderCenter", "Head"), ("ShoulderCenter", "ShoulderL"), ("ShoulderCenter", "ShoulderR"),
    ("ShoulderL", "ElbowL"), ("ElbowL", "WristL"), ("ShoulderR", "ElbowR"), ("ElbowR", "WristR"),
    ("HipL", "KneeL"), ("KneeL", "AnkleL"), ("AnkleL", "FootL"), ("HipR", "KneeR"), ("KneeR", "AnkleR"), ("AnkleR", "FootR"))
#: Kinect SDK v1 skeleton space (x to the sensor's left, y up, z away, right-handed) to x away, y left, z up.
WORLD_FROM_KINECT = np.array([[0.0, 0, 1], [1, 0, 0], [0, 1, 0]])


def repair_glitches(positions_m: np.ndarray, spike_m: float = 0.12, max_step_m: float = 0.25, window: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """Remove tracker glitches: short excursions, then jumps no body part can make in one frame.

    1. Spikes: a joint farther than ``spike_m`` from its running median over ``window`` frames (an
       excursion of up to ``window // 2`` frames that comes back) is interpolated from the frames
       around it.
    2. Jumps: where a joint still moves more than ``max_step_m`` from one frame to the next (the
       tracker re-locking a limb elsewhere, for good or for a few frames), the frames around the jump
       are replaced by a straight line just long enough to keep every step within ``max_step_m``.

    Parameters
    ----------
    positions_m : (F, J, 3) float
        Joint positions, metres, at a regular frame rate.

    Returns
    -------
    repaired : (F, J, 3) float64
        A repaired copy.
    glitched : (F, J) bool
        Which samples were replaced.
    """
    p = np.array(positions_m, dtype=np.float64)
    if p.ndim != 3 or p.shape[2] != 3 or p.shape[0] < 2:
        raise ValueError(f"Expected positions_m with shape (F >= 2, J, 3), got {p.shape}")
    if window < 3 or window % 2 == 0:
        raise ValueError(f"Expected an odd window >= 3 frames, got {window}")
    median = ndimage.median_filter(p, size=(window, 1, 1), mode="nearest")
    glitched = np.linalg.norm(p - median, axis=2) > spike_m
    frames = np.arange(p.shape[0])
    for j in np.flatnonzero(glitched.any(axis=0)):
        good = ~glitched[:, j]
        if good.any():
            for c in range(3):
                p[~good, j, c] = np.interp(frames[~good], frames[good], p[good, j, c])
    _ramp_jumps(p, glitched, max_step_m)
    return p, glitched


def _ramp_jumps(p: np.ndarray, glitched: np.ndarray, max_step_m: float) -> None:
    """Replace, in place, the frames around each jump of ``p (F, J, 3)`` by straight lines; the
    joints that jump together (more than half the limit) share the window, so limbs stay whole."""
    last = p.shape[0] - 1
    for _ in range(p.shape[0] * p.shape[1]):
        steps = np.linalg.norm(np.diff(p, axis=0), axis=2)
        a, j = np.unravel_index(int(np.argmax(steps)), steps.shape)
        if steps[a, j] <= max_step_m:
            return
        joints = np.flatnonzero(steps[a] > 0.5 * max_step_m)
        b = a + 1
        while (np.linalg.norm(p[b, joints] - p[a, joints], axis=1) > max_step_m * (b - a)).any() and (a > 0 or b < last):
            a, b = max(a - 1, 0), min(b + 1, last)
        w = (np.arange(a, b + 1) - a)[:, None, None] / (b - a)
        p[a:b + 1, joints] = (1 - w) * p[a, joints] + w * p[b, joints]
        glitched[a + 1:b, joints] = True
        if a == 0 and b == last:
            return


def repair_bones(positions_m: np.ndarray, names: tuple[str, ...], limbs: tuple[tuple[str, str], ...],
                 ratio_range: tuple[float, float] = (0.6, 1.5), max_frames: int = 45,
                 max_turn_deg: float = 30.0) -> tuple[np.ndarray, np.ndarray]:
    """Mend limbs that collapse, stretch or flip for a few frames (a wrist falling onto its elbow).

    1. Where a limb's length leaves ``ratio_range`` times its median for at most ``max_frames``
       frames, its vector (child less parent) is interpolated from the frames around, its length
       kept to the interpolated length. Longer departures (a seated tracker's guess) stay.
    2. Where the limb still turns more than ``max_turn_deg`` from one frame to the next, the frames
       around are replaced by a uniform rotation just long enough to stay within the limit.

    The child and the limbs below it move with the limb, proximal limbs first.

    Returns
    -------
    repaired : (F, J, 3) float64
        A repaired copy of ``positions_m``.
    mended : (F, J) bool
        The samples moved.
    """
    p = np.array(positions_m, dtype=np.float64)
    index = {n: i for i, n in enumerate(names)}
    mended = np.zeros(p.shape[:2], dtype=bool)
    frames = np.arange(p.shape[0])
    for parent, child in limbs:
        vector = p[:, index[child]] - p[:, index[parent]]
        length = np.linalg.norm(vector, axis=1)
        ratio = length / np.median(length)
        labels, _ = ndimage.label((ratio < ratio_range[0]) | (ratio > ratio_range[1]))
        sizes = np.bincount(labels.ravel())
        short = (labels > 0) & (sizes[labels] <= max_frames)
        fixed = vector.copy()
        if short.any() and not short.all():
            lerp = np.stack([np.interp(frames, frames[~short], vector[~short, c]) for c in range(3)], axis=1)
            length = np.where(short, np.interp(frames, frames[~short], length[~short]), length)
            fixed[short] = (lerp * (length / np.maximum(np.linalg.norm(lerp, axis=1), 1e-9))[:, None])[short]
        turned = _ramp_turns(fixed / np.maximum(length, 1e-9)[:, None], np.deg2rad(max_turn_deg))
        fixed = turned * length[:, None]
        moved = np.linalg.norm(fixed - vector, axis=1) > 1e-12
        for joint in [child] + [c for _, c in limbs if _descends(c, child, limbs)]:
            p[moved, index[joint]] += (fixed - vector)[moved]
            mended[moved, index[joint]] = True
    return p, mended


def _ramp_turns(unit: np.ndarray, max_turn_rad: float) -> np.ndarray:
    """Directions ``(F, 3)`` with each turn beyond ``max_turn_rad`` spread by slerp over the frames around."""
    u, last = unit.copy(), len(unit) - 1
    angle = lambda a, b: float(np.arccos(np.clip(np.dot(u[a], u[b]), -1.0, 1.0)))
    for _ in range(len(u)):
        turns = np.arccos(np.clip(np.sum(u[1:] * u[:-1], axis=1), -1.0, 1.0))
        a = int(np.argmax(turns)) if len(turns) else 0
        if not len(turns) or turns[a] <= max_turn_rad:
            break
        b = a + 1
        while angle(a, b) > max_turn_rad * (b - a) and (a > 0 or b < last):
            a, b = max(a - 1, 0), min(b + 1, last)
        theta = angle(a, b)
        w = (np.arange(a, b + 1) - a)[:, None] / (b - a)
        if np.sin(theta) < 1e-6:
            ramp = (1 - w) * u[a] + w * u[b] + 1e-3 * np.sin(np.pi * w) * np.cross(u[a], [0.0, 0.0, 1.0] if abs(u[a, 2]) < 0.9 else [1.0, 0.0, 0.0])
        else:
            ramp = (np.sin((1 - w) * theta) * u[a] + np.sin(w * theta) * u[b]) / np.sin(theta)
        u[a:b + 1] = ramp / np.linalg.norm(ramp, axis=1, keepdims=True)
        if a == 0 and b == last:
            break
    return u


def _descends(joint: str, ancestor: str, limbs: tuple[tuple[str, str], ...]) -> bool:
    parent = {c: a for a, c in limbs}
    while joint in parent:
        joint = parent[joint]
        if joint == ancestor:
            return True
    return False


def _read_kinect_rows(path: Path) -> np.ndarray:
    try:
        values = np.array(path.read_text(encoding="ascii").split(), dtype=np.float64)
    except ValueError as error:
        raise ValueError(f"{path}: expected whitespace-separated numbers, got {error}") from None
    n = 1 + 3 * len(KINECT_JOINTS)
    if values.size == 0 or values.size % n:
        raise ValueError(f"{path}: expected rows of {n} numbers (frame id and 20 joints x y z), got {values.size} numbers")
    return values.reshape(-1, n)


def read_utkinect(path: str | Path, repair: bool = True, smooth_sigma_frames: float = 1.0) -> SourceMotion:
    """Read a UTKinect-Action3D ``joints_sSS_eEE.txt`` at 30 fps, metres, z up (tilt removed).

    Rows with an untracked joint (exactly 0, 0, 0) are dropped and the frame ids resampled onto a
    regular grid (linear interpolation over gaps); the vertical is the median ankles-to-head
    direction. With ``repair`` (the default; ``False`` gives the tracker's raw output), spikes
    and jumps are removed (:func:`repair_glitches`), collapsed or flipping limbs mended
    (:func:`repair_bones` on :data:`KINECT_LIMBS`), jumps removed again, and the joints smoothed
    by a Gaussian of ``smooth_sigma_frames``. Frame 0 is the file's first frame id.
    """
    path = Path(path)
    rows = _read_kinect_rows(path)
    ids, xyz = rows[:, 0], rows[:, 1:].reshape(len(rows), len(KINECT_JOINTS), 3)
    tracked = ~(xyz == 0).all(axis=2).any(axis=1)
    ids, keep = np.unique(ids[tracked], return_index=True)
    xyz = xyz[tracked][keep]
    if len(ids) < 2:
        raise ValueError(f"{path}: expected at least 2 frames with every joint tracked, got {len(ids)}")
    grid = np.arange(ids[0], ids[-1] + 1)
    gaps = int(len(grid) - len(ids))
    if gaps or not tracked.all():
        log.info("%s: %d rows with untracked joints dropped, %d missing frames interpolated", path.name, int((~tracked).sum()), gaps)
    flat = xyz.reshape(len(ids), -1)
    resampled = np.stack([np.interp(grid, ids, flat[:, k]) for k in range(flat.shape[1])], axis=1)
    world = resampled.reshape(len(grid), len(KINECT_JOINTS), 3) @ WORLD_FROM_KINECT.T
    source = SourceMotion(path.stem, 30.0, KINECT_JOINTS, world, _KINECT_MAP)
    points = source.to_sim_points()
    body_axis = points[:, SIM_INDEX["head"]] - 0.5 * (points[:, SIM_INDEX["left_foot"]] + points[:, SIM_INDEX["right_foot"]])
    body_axis /= np.maximum(np.linalg.norm(body_axis, axis=1, keepdims=True), 1e-9)
    world = world @ _rotation_to_z(np.median(body_axis, axis=0)).T
    if repair:
        world, glitched = repair_glitches(world)
        world, mended = repair_bones(world, KINECT_JOINTS, KINECT_LIMBS)
        world, jumps = repair_glitches(world, spike_m=np.inf)
        glitched |= mended | jumps
        log.info("%s: %d joint samples repaired in %d frames", path.name, int(glitched.sum()), int(glitched.any(axis=1).sum()))
        world = ndimage.gaussian_filter1d(world, smooth_sigma_frames, axis=0, mode="nearest")
    return SourceMotion(path.stem, 30.0, KINECT_JOINTS, world, _KINECT_MAP)


# ----------------------------------------------------------------------------------------------- sit / stand


class Segment(NamedTuple):
    """Frames ``start_frame`` (included) to ``end_frame`` (excluded) of a motion doing ``kind``."""

    kind: str
    start_frame: int
    end_frame: int


def segment_sit_stand(motion: SourceMotion, min_drop_m: float = 0.2, max_trunk_tilt_deg: float = 20.0) -> list[Segment]:
    """Find the sit-down, the seated hold and the stand-up of a take from the hip-centre height.

    Drops are runs of frames with the pelvis more than ``min_drop_m`` below its median height over
    the take. The sit is the longest drop of at least 1 s with the trunk (pelvis to neck) within
    ``max_trunk_tilt_deg`` of vertical and the pelvis kept 0.15 m above the ankles (UTKinect takes
    also hold a pick-up, trunk bent, and tracker collapses to the floor). Boundaries are where the
    height crosses 10 % of the way between the standing and the seated level.

    Returns
    -------
    list of Segment
        ``sit_down``, ``seated``, ``stand_up`` in order, or an empty list where no sit is found.
    """
    p = motion.to_sim_points()
    pelvis = 0.5 * (p[:, SIM_INDEX["left_hip"]] + p[:, SIM_INDEX["right_hip"]])
    ankles = np.minimum(p[:, SIM_INDEX["left_foot"], 2], p[:, SIM_INDEX["right_foot"], 2])
    height = ndimage.gaussian_filter1d(pelvis[:, 2] - np.percentile(ankles, 5), 3.0, mode="nearest")
    trunk = p[:, SIM_INDEX["neck"]] - pelvis
    tilt = np.degrees(np.arccos(np.clip(trunk[:, 2] / np.linalg.norm(trunk, axis=1), -1, 1)))
    standing = float(np.median(height))
    low = np.flatnonzero(height < standing - min_drop_m)
    runs = np.split(low, np.flatnonzero(np.diff(low) > int(0.2 * motion.fps)) + 1) if low.size else []
    sits = [r for r in runs if len(r) >= motion.fps and np.median(tilt[r]) <= max_trunk_tilt_deg and height[r].min() >= 0.15]
    if not sits:
        return []
    run = max(sits, key=len)
    seated = float(np.median(height[run]))
    up_level, down_level = standing - 0.1 * (standing - seated), seated + 0.1 * (standing - seated)
    first, last = int(run[0]), int(run[-1])
    before = np.flatnonzero(height[:first] >= up_level)
    after = np.flatnonzero(height[last:] >= up_level)
    inside = np.flatnonzero(height[first:last + 1] <= down_level) + first
    start = int(before[-1]) if before.size else 0
    end = last + int(after[0]) + 1 if after.size else motion.n_frames
    sat, rose = (int(inside[0]), int(inside[-1]) + 1) if inside.size else (first, last + 1)
    return [Segment("sit_down", start, sat), Segment("seated", sat, rose), Segment("stand_up", rose, end)]
