"""Motion-capture files as :class:`SourceMotion`: BVH, ASF/AMC and UTKinect-Action3D skeleton text.

Every reader returns joint positions in metres, z up, right-handed, in the source's own placement
and proportions, with a map from the simulator's 17 points (:data:`~occlupose.sim.skeleton.SIM_JOINTS`)
to the source's joints; :func:`occlupose.sim.retarget.retarget` then fits them to a body.

Rules found per dataset (see ``../shared/data/motion``):

* BVH: a joint with position channels takes them as its translation in the parent's frame, in place
  of its OFFSET (Bandai-Namco's 6-channel joints repeat their OFFSETs there). Rotations are applied in
  the listed order (``Zrotation Xrotation Yrotation`` is ``Rz @ Rx @ Ry``), in degrees. The up axis is
  the file axis nearest the mean ankles-to-head direction (Y for Bandai-Namco and CMU 131, Z for the
  iClone rig) and is turned onto +z by a proper rotation. The unit is the one of metre, centimetre,
  inch or millimetre that brings the standing height nearest 1.7 m (Bandai-Namco and iClone: cm;
  CMU 131: m). Some iClone files start with a prepended T-pose frame (007_04 of those here), which
  is dropped when frame 0 jumps to frame 1.
* ASF/AMC (HDM05, CMU): lengths in ``1/length`` inches of the ASF ``:units`` (``length 0.45``), angles
  in degrees unless ``angle rad``; a bone's rotation is ``C @ M @ C^-1`` in its parent's, ``C`` and
  ``M`` built from their axes applied in the listed order (``XYZ``: ``Rz @ Ry @ Rx``). Y up.
* UTKinect: Kinect SDK v1 skeleton space, which is right-handed with x to the sensor's left; read
  as such (no mirroring) the left/right labels are right. The tilt is estimated from the body axis.
  Rows with an untracked (0, 0, 0) joint are dropped, frame-id gaps resampled onto 30 fps; tracker
  glitches (single-frame spikes of 0.5-0.9 m, limbs re-locked a metre away, forearms collapsing onto
  the elbow or flipping) are repaired (:func:`~occlupose.sim.motion_utkinect.repair_glitches`,
  :func:`~occlupose.sim.motion_utkinect.repair_bones`) and the result lightly smoothed.
  :func:`~occlupose.sim.motion_utkinect.segment_sit_stand` finds the sit in a take.

Point definitions: hand = wrist, foot = ankle, toe = ball of the foot, hips = hip-joint centres,
neck = midpoint of the shoulder joints (the Kinect's ShoulderCenter), head = head centre at eye level
(midpoint of the skull-base joint and the head's end, or a point on the head's own axis where the
rig has no head end), torso = midpoint of neck and pelvis.

This module holds what the readers share: :class:`SourceMotion`, :class:`JointTracks`, the map
builder of the 17 points and the rotation helpers. The readers are in
:mod:`~occlupose.sim.motion_bvh` (:func:`~occlupose.sim.motion_bvh.read_bvh`),
:mod:`~occlupose.sim.motion_asf_amc` (:func:`~occlupose.sim.motion_asf_amc.read_asf_amc`) and
:mod:`~occlupose.sim.motion_utkinect` (:func:`~occlupose.sim.motion_utkinect.read_utkinect`, with
the repairs and :func:`~occlupose.sim.motion_utkinect.segment_sit_stand`).
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType
from typing import Mapping

import numpy as np

from .skeleton import SIM_INDEX, SIM_JOINTS

__all__ = ["SourceMotion", "JointTracks"]

Expression = tuple[tuple[str, float], ...]


@dataclass(frozen=True, eq=False)
class SourceMotion:
    """Joint positions of one recording, ``positions_m : (F, J, 3)``, metres, z up, right-handed.

    ``sim_map`` gives each of the 17 :data:`SIM_JOINTS` as a weighted sum of source joints (weights
    sum to 1); :meth:`to_sim_points` evaluates it.
    """

    name: str
    fps: float
    joint_names: tuple[str, ...]
    positions_m: np.ndarray
    sim_map: Mapping[str, Expression]

    def __post_init__(self):
        p = np.asarray(self.positions_m, dtype=np.float64)
        if p.ndim != 3 or p.shape[1:] != (len(self.joint_names), 3) or p.shape[0] < 1:
            raise ValueError(f"Expected positions_m with shape (F >= 1, {len(self.joint_names)}, 3) in {self.name!r}, got {p.shape}")
        if not np.isfinite(p).all():
            raise ValueError(f"Expected finite joint positions in {self.name!r}")
        if not self.fps > 0:
            raise ValueError(f"Expected fps > 0 in {self.name!r}, got {self.fps!r}")
        if set(self.sim_map) != set(SIM_JOINTS):
            raise ValueError(f"Expected sim_map keys {SIM_JOINTS}, got {tuple(self.sim_map)}")
        for sim, expr in self.sim_map.items():
            missing = [j for j, _ in expr if j not in self.joint_names]
            if missing or abs(sum(w for _, w in expr) - 1.0) > 1e-9:
                raise ValueError(f"Expected {sim!r} as source joints with weights summing to 1, got {expr!r} (unknown: {missing})")
        object.__setattr__(self, "positions_m", p)
        object.__setattr__(self, "sim_map", MappingProxyType(dict(self.sim_map)))

    @property
    def n_frames(self) -> int:
        return self.positions_m.shape[0]

    def sim_weights(self) -> np.ndarray:
        """``(17, J)`` weights of the source joints for each simulator point."""
        index = {n: i for i, n in enumerate(self.joint_names)}
        w = np.zeros((len(SIM_JOINTS), len(self.joint_names)))
        for sim, expr in self.sim_map.items():
            for joint, weight in expr:
                w[SIM_INDEX[sim], index[joint]] += weight
        return w

    def to_sim_points(self) -> np.ndarray:
        """The 17 simulator points ``(F, 17, 3)``, metres, in the source's placement and proportions."""
        return np.einsum("sj,fjc->fsc", self.sim_weights(), self.positions_m)

    def cut(self, start_frame: int, end_frame: int) -> "SourceMotion":
        """Frames ``start_frame`` (included) to ``end_frame`` (excluded)."""
        if not 0 <= start_frame < end_frame <= self.n_frames:
            raise ValueError(f"Expected 0 <= start_frame < end_frame <= {self.n_frames} for {self.name!r}, got {start_frame}, {end_frame}")
        name = f"{self.name}[{start_frame}:{end_frame}]"
        return SourceMotion(name, self.fps, self.joint_names, self.positions_m[start_frame:end_frame], self.sim_map)


@dataclass(frozen=True, eq=False)
class JointTracks:
    """Forward kinematics of a file in its own axes: ``positions : (F, J, 3)`` (BVH: the file's
    unit; ASF/AMC: metres) and ``rotations : (F, J, 3, 3)``, each joint's frame in the world (an
    end site has its joint's)."""

    name: str
    fps: float
    joint_names: tuple[str, ...]
    positions: np.ndarray
    rotations: np.ndarray


def _sim_map(parts: dict[str, str], sides: tuple[str, str], head: Expression, neck: Expression | None = None) -> dict[str, Expression]:
    """Map of the 17 points from per-side name templates (``{s}`` = side token); the neck defaults to
    the midpoint of the shoulders and the torso is the midpoint of neck and pelvis."""
    out: dict[str, Expression] = {"head": head}
    for side, token in zip(("left", "right"), sides):
        for part, template in parts.items():
            out[f"{side}_{part}"] = ((template.format(s=token), 1.0),)
    out["neck"] = neck or ((out["left_shoulder"][0][0], 0.5), (out["right_shoulder"][0][0], 0.5))
    torso: dict[str, float] = {}
    for expr, w in ((out["neck"], 0.5), (out["left_hip"], 0.25), (out["right_hip"], 0.25)):
        for joint, v in expr:
            torso[joint] = torso.get(joint, 0.0) + w * v
    out["torso"] = tuple(torso.items())
    return out


# ----------------------------------------------------------------------------------------------- rotations


def _axis_rotation(axis: str, angle_rad: np.ndarray) -> np.ndarray:
    """Rotations ``(..., 3, 3)`` about ``axis`` ('X', 'Y' or 'Z') by ``angle_rad (...)``."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    r = np.zeros(np.shape(angle_rad) + (3, 3))
    i, j = {"X": (1, 2), "Y": (2, 0), "Z": (0, 1)}[axis]
    k = 3 - i - j
    r[..., k, k] = 1.0
    r[..., i, i], r[..., i, j], r[..., j, i], r[..., j, j] = c, -s, s, c
    return r


def _rotation_to_z(up: np.ndarray) -> np.ndarray:
    """The proper rotation ``(3, 3)`` of least angle that takes the unit vector ``up`` to +z."""
    up = up / np.linalg.norm(up)
    axis = np.cross(up, [0.0, 0.0, 1.0])
    s, c = np.linalg.norm(axis), up[2]
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k = axis / s
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * kx + (1 - c) * kx @ kx
