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
  CMU 131: m). The iClone files start with a prepended T-pose frame, which is dropped.
* ASF/AMC (HDM05, CMU): lengths in ``1/length`` inches of the ASF ``:units`` (``length 0.45``), angles
  in degrees unless ``angle rad``; a bone's rotation is ``C @ M @ C^-1`` in its parent's, ``C`` and
  ``M`` built from their axes applied in the listed order (``XYZ``: ``Rz @ Ry @ Rx``). Y up.
* UTKinect: Kinect SDK v1 skeleton space, which is right-handed with x to the sensor's left; read
  as such (no mirroring) the left/right labels are right. The tilt is estimated from the body axis.
  Rows with an untracked (0, 0, 0) joint are dropped, frame-id gaps resampled onto 30 fps, single
  frame glitches repaired (:func:`repair_glitches`) and the result lightly smoothed.

Point definitions: hand = wrist, foot = ankle, toe = ball of the foot, hips = hip-joint centres,
neck = midpoint of the shoulder joints (the Kinect's ShoulderCenter), head = head centre at eye level
(midpoint of the skull-base joint and the head's end, or a point on the head's own axis where the
rig has no head end), torso = midpoint of neck and pelvis.
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Mapping, NamedTuple

import numpy as np
from scipy import ndimage

from .skeleton import SIM_INDEX, SIM_JOINTS

__all__ = ["SourceMotion", "Segment", "read_bvh", "read_asf_amc", "read_utkinect", "repair_glitches", "segment_sit_stand"]

log = logging.getLogger(__name__)

Expression = tuple[tuple[str, float], ...]
UNITS_M = {"m": 1.0, "cm": 0.01, "inch": 0.0254, "mm": 0.001}
#: Head centre above the ankles, as a fraction of the height (Drillis & Contini, as BodyDimensions).
HEAD_ABOVE_ANKLE = 0.936 - 0.039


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


# ----------------------------------------------------------------------------------------------- BVH


@dataclass(frozen=True)
class _Family:
    """How a rig's joint names give the 17 points; ``head_tip = (joint, k)`` adds ``<joint>_centre`` at
    ``k`` times that joint's OFFSET, carried by its own rotation (the head's axis, at eye level)."""

    name: str
    marker: str
    sim_map: dict[str, Expression]
    head_tip: tuple[str, float] | None = None
    drop_first_frame: bool = False


_BVH_FAMILIES = (
    _Family("bandai-namco", "UpperLeg_L", _sim_map(
        {"shoulder": "UpperArm_{s}", "elbow": "LowerArm_{s}", "hand": "Hand_{s}", "hip": "UpperLeg_{s}",
         "knee": "LowerLeg_{s}", "foot": "Foot_{s}", "toe": "Toes_{s}"}, ("L", "R"), (("Head_centre", 1.0),)),
        head_tip=("Head", 1.5)),
    _Family("iclone-cmu", "CC_Base_L_Thigh", _sim_map(
        {"shoulder": "CC_Base_{s}_Upperarm", "elbow": "CC_Base_{s}_Forearm", "hand": "CC_Base_{s}_Hand",
         "hip": "CC_Base_{s}_Thigh", "knee": "CC_Base_{s}_Calf", "foot": "CC_Base_{s}_Foot", "toe": "CC_Base_{s}_ToeBase"},
        ("L", "R"), (("CC_Base_Head_centre", 1.0),)), head_tip=("CC_Base_Head", 2.0), drop_first_frame=True),
    _Family("cmu-cgspeed", "LeftHip", _sim_map(
        {"shoulder": "{s}Shoulder", "elbow": "{s}Elbow", "hand": "{s}Wrist", "hip": "{s}Hip", "knee": "{s}Knee",
         "foot": "{s}Ankle", "toe": "{s}Toe"}, ("Left", "Right"), (("Head", 0.5), ("Head_End", 0.5)))),
)


@dataclass(frozen=True, eq=False)
class _BvhRig:
    names: tuple[str, ...]
    parents: tuple[int, ...]  # -1 for a root
    offsets: np.ndarray  # (J, 3) file units
    channels: tuple[tuple[str, ...], ...]  # per joint; empty for end sites


def _parse_hierarchy(lines: list[str], path: Path) -> _BvhRig:
    tokens = [(t, n + 1) for n, line in enumerate(lines) for t in line.split()]
    names, parents, offsets, channels, stack = [], [], [], [], []
    i = 0

    def take(expected: str | None = None) -> str:
        nonlocal i
        if i >= len(tokens):
            raise ValueError(f"{path}: expected {expected or 'more tokens'} in HIERARCHY, got the end of it")
        tok, line = tokens[i]
        if expected is not None and tok != expected:
            raise ValueError(f"{path}, line {line}: expected {expected!r}, got {tok!r}")
        i += 1
        return tok

    def number() -> float:
        tok, line = tokens[i] if i < len(tokens) else ("end of HIERARCHY", "?")
        try:
            return float(take())
        except ValueError:
            raise ValueError(f"{path}, line {line}: expected a number in OFFSET, got {tok!r}") from None

    take("HIERARCHY")
    while i < len(tokens):
        tok, line = tokens[i]
        if tok in ("ROOT", "JOINT") or tok == "End":
            take()
            if tok == "End":
                take("Site")
                if not stack:
                    raise ValueError(f"{path}, line {line}: expected End Site inside a joint, got it at top level")
                name = names[stack[-1]] + "_End"
            else:
                name = take()
                if (tok == "ROOT") != (not stack):
                    raise ValueError(f"{path}, line {line}: expected {'JOINT' if stack else 'ROOT'}, got {tok}")
            take("{")
            take("OFFSET")
            parents.append(stack[-1] if stack else -1)
            names.append(name)
            offsets.append([number(), number(), number()])
            chans: tuple[str, ...] = ()
            if tok != "End":
                take("CHANNELS")
                n_tok, n_line = tokens[i]
                n = int(take()) if n_tok.isdigit() else -1
                chans = tuple(take() for _ in range(max(n, 0)))
                if n not in (0, 3, 6) or any(c[1:] not in ("position", "rotation") or c[0] not in "XYZ" for c in chans):
                    raise ValueError(f"{path}, line {n_line}: expected CHANNELS 3 or 6 of [XYZ]position/[XYZ]rotation for {name}, got {n_tok} {chans}")
            channels.append(chans)
            stack.append(len(names) - 1)
        elif tok == "}":
            take()
            if not stack:
                raise ValueError(f"{path}, line {line}: expected a joint before '}}', got an unmatched brace")
            stack.pop()
        else:
            raise ValueError(f"{path}, line {line}: expected ROOT, JOINT, End Site or '}}', got {tok!r}")
    if stack or not names:
        raise ValueError(f"{path}: expected a closed HIERARCHY with at least one ROOT, got {len(stack)} unclosed joints")
    return _BvhRig(tuple(names), tuple(parents), np.array(offsets), tuple(channels))


def _parse_bvh(path: Path) -> tuple[_BvhRig, np.ndarray, float]:
    text = Path(path).read_text(encoding="utf-8", errors="replace")
    head, sep, motion = text.partition("\nMOTION")
    if not sep:
        raise ValueError(f"{path}: expected a MOTION section, got none")
    rig = _parse_hierarchy(head.splitlines(), path)
    m = re.match(r"\s*Frames:\s*(\d+)\s*Frame Time:\s*(\S+)", motion)
    if m is None:
        raise ValueError(f"{path}: expected 'Frames: N' and 'Frame Time: T' after MOTION, got {motion[:40]!r}")
    n_frames, frame_time = int(m.group(1)), float(m.group(2))
    values = np.array(motion[m.end():].split(), dtype=np.float64)
    n_channels = sum(len(c) for c in rig.channels)
    if n_frames < 1 or values.size != n_frames * n_channels or not frame_time > 0:
        raise ValueError(f"{path}: expected {n_frames} frames x {n_channels} channels and Frame Time > 0, got {values.size} values, Frame Time {frame_time}")
    return rig, values.reshape(n_frames, n_channels), frame_time


def _bvh_forward_kinematics(rig: _BvhRig, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World positions ``(F, J, 3)`` and rotations ``(F, J, 3, 3)`` of every joint and end site."""
    n_frames, n = frames.shape[0], len(rig.names)
    pos, rot = np.zeros((n_frames, n, 3)), np.zeros((n_frames, n, 3, 3))
    col = 0
    for j, (parent, chans) in enumerate(zip(rig.parents, rig.channels)):
        t = np.broadcast_to(rig.offsets[j], (n_frames, 3)).copy()
        r = np.broadcast_to(np.eye(3), (n_frames, 3, 3))
        for c in chans:
            if c.endswith("position"):
                t[:, "XYZ".index(c[0])] = frames[:, col]
            else:
                r = r @ _axis_rotation(c[0], np.deg2rad(frames[:, col]))
            col += 1
        if parent < 0:
            pos[:, j], rot[:, j] = t, r
        else:
            pos[:, j] = pos[:, parent] + np.einsum("fij,fj->fi", rot[:, parent], t)
            rot[:, j] = rot[:, parent] @ r
    return pos, rot


def read_bvh(path: str | Path) -> SourceMotion:
    """Read a BVH file of a known rig (Bandai-Namco, CMU on the iClone rig, CMU cgspeed) into metres, z up."""
    path = Path(path)
    rig, frames, frame_time = _parse_bvh(path)
    family = next((f for f in _BVH_FAMILIES if f.marker in rig.names), None)
    if family is None:
        raise ValueError(f"{path}: expected a rig with one of the joints {[f.marker for f in _BVH_FAMILIES]}, got {rig.names[:8]}...")
    if family.drop_first_frame and frames.shape[0] > 1:
        frames = frames[1:]
    pos, rot = _bvh_forward_kinematics(rig, frames)
    names = list(rig.names)
    if family.head_tip is not None:
        joint, k = family.head_tip
        j = names.index(joint)
        tip = pos[:, j] + k * np.einsum("fij,j->fi", rot[:, j], rig.offsets[j])
        pos, names = np.concatenate([pos, tip[:, None]], axis=1), names + [joint + "_centre"]
    source = SourceMotion(path.stem, 1.0 / frame_time, tuple(names), pos, family.sim_map)
    return _to_metres_z_up(source, path)


def _standing_height(points: np.ndarray, up: int = 2) -> float:
    """Height estimate from 17 points ``(F, 17, 3)``: 95th percentile of head over lowest ankle."""
    ankles = np.minimum(points[:, SIM_INDEX["left_foot"], up], points[:, SIM_INDEX["right_foot"], up])
    return float(np.percentile(points[:, SIM_INDEX["head"], up] - ankles, 95)) / HEAD_ABOVE_ANKLE


def _to_metres_z_up(source: SourceMotion, path: Path) -> SourceMotion:
    """Turn the file's up axis onto +z and scale by the unit that gives a plausible standing height."""
    points = source.to_sim_points()
    body_axis = (points[:, SIM_INDEX["head"]] - 0.5 * (points[:, SIM_INDEX["left_foot"]] + points[:, SIM_INDEX["right_foot"]])).mean(axis=0)
    up = np.zeros(3)
    axis = int(np.argmax(np.abs(body_axis)))
    up[axis] = np.sign(body_axis[axis])
    height = _standing_height(points, axis) * up[axis]
    if not height > 0:
        raise ValueError(f"{path}: expected the head above the ankles, got a standing height of {height} file units")
    scale = min(UNITS_M.values(), key=lambda s: abs(np.log(height * s / 1.7)))
    positions = scale * source.positions_m @ _rotation_to_z(up).T
    return SourceMotion(source.name, source.fps, source.joint_names, positions, source.sim_map)
