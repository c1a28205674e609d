"""The simulator's skeleton: 17 points (the 15 evaluation joints plus toes), bone lengths from height.

Every motion source (files or procedural) yields a :class:`Motion`: per frame the 17 points in
metres, z up. In a motion's own frame, at frame 0 the pelvis (mid-hips) is above the origin and the
person faces +x (their left is +y). The scenario places it in the room by position and yaw.

Definitions shared by all sources (see ``docs/decisions.md``):

* ``hand`` is the wrist; ``foot`` is the ankle; ``toe`` is the ball of the foot / toe joint;
* ``head`` is the centre of the head (about 12 % of the height above the neck);
* ``neck`` is the base of the neck, between the shoulders;
* ``torso`` is the midpoint of the neck and the pelvis (as OpenNI's torso joint), always derived.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..joints import JOINT_NAMES

__all__ = ["SIM_JOINTS", "SIM_INDEX", "PARENT", "BodyDimensions", "Motion", "pelvis_of", "facing_of"]

SIM_JOINTS: tuple[str, ...] = JOINT_NAMES + ("left_toe", "right_toe")
SIM_INDEX: dict[str, int] = {name: i for i, name in enumerate(SIM_JOINTS)}

#: Parent of each point in the kinematic tree used for retargeting; the pelvis (mid-hips, not a
#: point of its own) is the root: hips and neck hang from it. ``torso`` is derived, not a bone.
PARENT: dict[str, str] = {
    "left_hip": "pelvis", "right_hip": "pelvis", "neck": "pelvis", "torso": "pelvis",
    "head": "neck", "left_shoulder": "neck", "right_shoulder": "neck",
    "left_elbow": "left_shoulder", "left_hand": "left_elbow",
    "right_elbow": "right_shoulder", "right_hand": "right_elbow",
    "left_knee": "left_hip", "left_foot": "left_knee", "left_toe": "left_foot",
    "right_knee": "right_hip", "right_foot": "right_knee", "right_toe": "right_foot",
}


@dataclass(frozen=True)
class BodyDimensions:
    """A person's size. Bone lengths follow Drillis & Contini's fractions of the height (Winter,
    *Biomechanics and Motor Control of Human Movement*), ``girth`` scales every radius of the
    rendered body (1 = average build)."""

    height_m: float = 1.75
    girth: float = 1.0

    def __post_init__(self):
        if not 1.0 <= self.height_m <= 2.3:
            raise ValueError(f"Expected height_m between 1.0 and 2.3 metres, got {self.height_m!r}")
        if not 0.6 <= self.girth <= 1.8:
            raise ValueError(f"Expected girth between 0.6 and 1.8, got {self.girth!r}")

    def bone_lengths(self) -> dict[str, float]:
        """Length in metres of the bone from each point's parent to the point (torso excluded)."""
        h = self.height_m
        return {
            "left_hip": 0.055 * h, "right_hip": 0.055 * h, "neck": 0.288 * h, "head": 0.118 * h,
            "left_shoulder": 0.116 * h, "right_shoulder": 0.116 * h,
            "left_elbow": 0.186 * h, "right_elbow": 0.186 * h, "left_hand": 0.146 * h, "right_hand": 0.146 * h,
            "left_knee": 0.245 * h, "right_knee": 0.245 * h, "left_foot": 0.246 * h, "right_foot": 0.246 * h,
            "left_toe": 0.11 * h, "right_toe": 0.11 * h,
        }

    @property
    def ankle_height_m(self) -> float:
        return 0.039 * self.height_m


@dataclass(frozen=True, eq=False)
class Motion:
    """A motion: ``positions_m : (F, 17, 3)`` in :data:`SIM_JOINTS` order, metres, z up, at ``fps``."""

    name: str
    fps: float
    positions_m: np.ndarray

    def __post_init__(self):
        p = np.asarray(self.positions_m, dtype=np.float64)
        if p.ndim != 3 or p.shape[1:] != (len(SIM_JOINTS), 3) or p.shape[0] < 1:
            raise ValueError(f"Expected positions_m with shape (F >= 1, {len(SIM_JOINTS)}, 3), got {p.shape}")
        if not np.isfinite(p).all():
            raise ValueError(f"Expected finite joint positions in motion {self.name!r}")
        if not self.fps > 0:
            raise ValueError(f"Expected fps > 0, got {self.fps!r}")
        object.__setattr__(self, "positions_m", p)

    @property
    def n_frames(self) -> int:
        return self.positions_m.shape[0]

    @property
    def duration_s(self) -> float:
        return self.n_frames / self.fps

    def at_time(self, t_s: np.ndarray) -> np.ndarray:
        """Positions ``(T, 17, 3)`` at times ``t_s`` (seconds from the motion's start), linearly
        interpolated, held at the first and last frame outside the motion."""
        t = np.clip(np.asarray(t_s, dtype=np.float64) * self.fps, 0.0, self.n_frames - 1)
        i0 = np.floor(t).astype(int)
        i1 = np.minimum(i0 + 1, self.n_frames - 1)
        w = (t - i0)[:, None, None]
        return (1 - w) * self.positions_m[i0] + w * self.positions_m[i1]

    def resampled(self, fps: float) -> "Motion":
        times = np.arange(int(np.floor(self.duration_s * fps + 1e-9))) / fps
        return Motion(self.name, fps, self.at_time(times))


def pelvis_of(positions_m: np.ndarray) -> np.ndarray:
    """Mid-hips ``(..., 3)`` of positions ``(..., 17, 3)``."""
    return 0.5 * (positions_m[..., SIM_INDEX["left_hip"], :] + positions_m[..., SIM_INDEX["right_hip"], :])


def facing_of(positions_m: np.ndarray) -> np.ndarray:
    """Horizontal unit facing direction ``(..., 3)``: perpendicular to the hip line, to the front."""
    across = positions_m[..., SIM_INDEX["left_hip"], :] - positions_m[..., SIM_INDEX["right_hip"], :]
    facing = np.cross(across, [0.0, 0.0, 1.0])
    facing[..., 2] = 0.0
    return facing / np.maximum(np.linalg.norm(facing, axis=-1, keepdims=True), 1e-9)
