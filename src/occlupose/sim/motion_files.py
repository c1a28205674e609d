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
  the elbow or flipping) are repaired (:func:`repair_glitches`, :func:`repair_bones`) and the result
  lightly smoothed. :func:`segment_sit_stand` finds the sit in a take.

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

__all__ = [
    "SourceMotion", "JointTracks", "Segment", "read_bvh", "read_bvh_joints", "read_asf_amc", "read_asf_amc_joints",
    "read_utkinect", "repair_glitches", "repair_bones", "segment_sit_stand",
]

log = logging.getLogger(__name__)

Expression = tuple[tuple[str, float], ...]
#: A proper rotation taking a Y-up right-handed frame to Z up: (x, y, z) -> (x, -z, y).
Y_UP_TO_Z_UP = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])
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


# ----------------------------------------------------------------------------------------------- BVH


@dataclass(frozen=True)
class _Family:
    """How a rig's joint names give the 17 points; ``head_tip = (joint, k)`` adds ``<joint>_centre`` at
    ``k`` times that joint's OFFSET, carried by its own rotation (the head's axis, at eye level)."""

    name: str
    marker: str
    sim_map: dict[str, Expression]
    head_tip: tuple[str, float] | None = None
    t_pose_first: bool = False


_BVH_FAMILIES = (
    _Family("bandai-namco", "UpperLeg_L", _sim_map(
        {"shoulder": "UpperArm_{s}", "elbow": "LowerArm_{s}", "hand": "Hand_{s}", "hip": "UpperLeg_{s}",
         "knee": "LowerLeg_{s}", "foot": "Foot_{s}", "toe": "Toes_{s}"}, ("L", "R"), (("Head_centre", 1.0),)),
        head_tip=("Head", 1.5)),
    _Family("iclone-cmu", "CC_Base_L_Thigh", _sim_map(
        {"shoulder": "CC_Base_{s}_Upperarm", "elbow": "CC_Base_{s}_Forearm", "hand": "CC_Base_{s}_Hand",
         "hip": "CC_Base_{s}_Thigh", "knee": "CC_Base_{s}_Calf", "foot": "CC_Base_{s}_Foot", "toe": "CC_Base_{s}_ToeBase"},
        ("L", "R"), (("CC_Base_Head_centre", 1.0),)), head_tip=("CC_Base_Head", 2.0), t_pose_first=True),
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


def read_bvh_joints(path: str | Path) -> JointTracks:
    """World positions of every joint and end site (``<joint>_End``) of a BVH file, in its unit and axes.

    A joint's position channels replace its OFFSET; rotation channels, in degrees, apply in the
    listed order (``Zrotation Xrotation Yrotation``: ``R = Rz @ Rx @ Ry``); a child is at
    ``parent + R_parent @ offset``. The frame rate is rounded to a whole number when within 0.1 %.
    """
    path = Path(path)
    rig, frames, frame_time = _parse_bvh(path)
    positions, rotations = _bvh_forward_kinematics(rig, frames)
    fps = 1.0 / frame_time
    if abs(fps - round(fps)) < 1e-3 * fps:  # a Frame Time printed to 6 decimals (0.033333)
        fps = float(round(fps))
    return JointTracks(path.stem, fps, rig.names, positions, rotations)


def read_bvh(path: str | Path) -> SourceMotion:
    """Read a BVH file of a known rig (Bandai-Namco, CMU on the iClone rig, CMU cgspeed) into metres, z up."""
    path = Path(path)
    rig, _, _ = _parse_bvh(path)
    family = next((f for f in _BVH_FAMILIES if f.marker in rig.names), None)
    if family is None:
        raise ValueError(f"{path}: expected a rig with one of the joints {[f.marker for f in _BVH_FAMILIES]}, got {rig.names[:8]}...")
    tracks = read_bvh_joints(path)
    start = int(family.t_pose_first and _starts_with_t_pose(tracks.positions))
    pos, rot, names = tracks.positions[start:], tracks.rotations[start:], list(tracks.joint_names)
    if family.head_tip is not None:
        joint, k = family.head_tip
        j = names.index(joint)
        tip = pos[:, j] + k * np.einsum("fij,j->fi", rot[:, j], rig.offsets[j])
        pos, names = np.concatenate([pos, tip[:, None]], axis=1), names + [joint + "_centre"]
    source = SourceMotion(path.stem, tracks.fps, tuple(names), pos, family.sim_map)
    return _to_metres_z_up(source, path)


def _starts_with_t_pose(positions: np.ndarray) -> bool:
    """Whether frame 0 ``(F, J, 3)`` is a prepended pose: its step into frame 1 is more than ten
    times the clip's median frame-to-frame step (iClone 007_04: 54 times; the others: about 1)."""
    if len(positions) < 3:
        return False
    steps = np.linalg.norm(np.diff(positions, axis=0), axis=2).max(axis=1)
    return bool(steps[0] > 10.0 * np.median(steps[1:]))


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


# ----------------------------------------------------------------------------------------------- ASF/AMC


@dataclass(frozen=True)
class _AsfBone:
    name: str
    parent: str
    direction: np.ndarray  # (3,) unit, in the global rest frame
    length_m: float
    order: str  # axis order, e.g. 'XYZ'
    c: np.ndarray  # (3, 3) the bone's axis frame
    dof: tuple[str, ...]  # of 'rx', 'ry', 'rz'


def _euler(order: str, angles_rad: np.ndarray) -> np.ndarray:
    """``(..., 3, 3)`` rotation of ``angles_rad (..., len(order))`` about the axes of ``order``,
    the first listed applied first (ASF: ``XYZ`` is ``Rz @ Ry @ Rx``)."""
    r = np.broadcast_to(np.eye(3), angles_rad.shape[:-1] + (3, 3))
    for k, axis in enumerate(order.upper()):
        r = _axis_rotation(axis, angles_rad[..., k]) @ r
    return r


_ASF_MAP = _sim_map(
    {"shoulder": "{s}clavicle", "elbow": "{s}humerus", "hand": "{s}radius", "hip": "{s}hipjoint", "knee": "{s}femur",
     "foot": "{s}tibia", "toe": "{s}foot"}, ("l", "r"), (("upperneck", 0.5), ("head", 0.5)))


def _asf_sections(path: Path) -> dict[str, list[list[str]]]:
    sections: dict[str, list[list[str]]] = {}
    current = None
    for line in path.read_text(encoding="latin-1").splitlines():
        words = line.split()
        if not words or words[0].startswith("#"):
            continue
        if words[0].startswith(":"):
            current = words[0][1:].lower()
            sections[current] = [words[1:]] if len(words) > 1 else []
        elif current is not None:
            sections[current].append(words)
    for needed in ("units", "root", "bonedata", "hierarchy"):
        if needed not in sections:
            raise ValueError(f"{path}: expected a :{needed} section, got sections {sorted(sections)}")
    return sections


def _read_asf(path: Path) -> tuple[list[_AsfBone], dict, float, bool]:
    """Bones in parent-first order, the root's channels, axis, position and orientation, metres
    per length unit, and whether angles are in degrees."""
    sec = _asf_sections(path)
    units = {w[0]: w[1] for w in sec["units"] if len(w) >= 2}
    metres_per_unit = 0.0254 / float(units.get("length", 1.0))
    degrees = units.get("angle", "deg").lower().startswith("deg")
    root = {w[0]: w[1:] for w in sec["root"] if w}
    try:
        root_info = {"channels": [c.upper() for c in root.get("order", ["TX", "TY", "TZ", "RX", "RY", "RZ"])],
                     "axis": (root.get("axis") or ["XYZ"])[0].upper(),
                     "position": np.array(root.get("position", [0, 0, 0])[:3], float),
                     "orientation": np.array(root.get("orientation", [0, 0, 0])[:3], float)}
    except ValueError:
        raise ValueError(f"{path}: expected numbers in :root position and orientation, got {root}") from None
    parent = {child: w[0] for w in sec["hierarchy"] if w and w[0] not in ("begin", "end") for child in w[1:]}
    raw, block = {}, None
    for w in sec["bonedata"]:
        if w[0] == "begin":
            block = {}
        elif w[0] == "end" and block is not None:
            raw[block["name"][0]] = block
            block = None
        elif block is not None and w[0] != "limits" and not w[0].startswith("("):
            block[w[0]] = w[1:]
    bones, done = [], {"root"}
    while len(done) < len(raw) + 1:
        ready = [n for n in raw if n not in done and parent.get(n) in done]
        if not ready:
            raise ValueError(f"{path}: expected every bone linked to root in :hierarchy, got unlinked {sorted(set(raw) - done)}")
        for name in ready:
            b = raw[name]
            try:
                direction = np.array(b["direction"][:3], float)
                axis = np.deg2rad(np.array(b["axis"][:3], float)) if degrees else np.array(b["axis"][:3], float)
                order = b["axis"][3] if len(b["axis"]) > 3 else "XYZ"
                length = float(b["length"][0]) * metres_per_unit
            except (KeyError, ValueError, IndexError):
                raise ValueError(f"{path}: expected direction, length and axis in bone {name!r}, got {b}") from None
            dof = tuple(d.lower() for d in b.get("dof", ()))
            if any(d not in ("rx", "ry", "rz") for d in dof):
                raise ValueError(f"{path}: expected dof among rx ry rz in bone {name!r}, got {dof}")
            bones.append(_AsfBone(name, parent[name], direction / np.linalg.norm(direction), length, order.upper(), _euler(order, axis), dof))
            done.add(name)
    return bones, root_info, metres_per_unit, degrees


def _read_amc(path: Path, n_values: dict[str, int]) -> dict[str, np.ndarray]:
    """Per bone ``(F, n)`` values of an AMC file, frames in file order."""
    values: dict[str, list[list[float]]] = {name: [] for name in n_values}
    n_frames = 0
    for number, line in enumerate(path.read_text(encoding="latin-1").splitlines(), 1):
        words = line.split()
        if not words or words[0][0] in "#:":
            continue
        if len(words) == 1 and words[0].isdigit():
            n_frames += 1
            continue
        name = words[0]
        if name not in values or len(words) - 1 != n_values[name] or len(values[name]) != n_frames - 1:
            raise ValueError(f"{path}, line {number}: expected one line per frame of a known bone with {n_values.get(name, '?')} values, got {line.strip()[:60]!r}")
        values[name].append([float(v) for v in words[1:]])
    if n_frames < 1 or any(len(v) != n_frames for v in values.values()):
        raise ValueError(f"{path}: expected every bone in each of {n_frames} frames, got counts {sorted({len(v) for v in values.values()})}")
    return {name: np.array(v).reshape(n_frames, n_values[name]) for name, v in values.items()}


def read_asf_amc_joints(asf_path: str | Path, amc_path: str | Path, fps: float = 120.0) -> JointTracks:
    """End points of the bones of an Acclaim skeleton and motion, metres, the file's axes (Y up).

    Joint names are ``root`` and the bone names; a bone's point is its end (``lfemur`` = left
    knee): ``end = parent end + length * R @ direction`` with ``R = R_parent @ C @ M @ C^-1``,
    ``C`` from the bone's ``axis`` and ``M`` from its AMC angles, both in the axis line's order.
    """
    asf_path, amc_path = Path(asf_path), Path(amc_path)
    bones, root, metres_per_unit, degrees = _read_asf(asf_path)
    amc = _read_amc(amc_path, {"root": 6, **{b.name: len(b.dof) for b in bones if b.dof}})
    to_rad = np.deg2rad if degrees else np.asarray
    values = {c: amc["root"][:, k] for k, c in enumerate(root["channels"])}
    if set(values) != {"TX", "TY", "TZ", "RX", "RY", "RZ"}:
        raise ValueError(f"{asf_path}: expected the root order to list TX TY TZ RX RY RZ, got {root['channels']}")
    pos = {"root": root["position"] * metres_per_unit + np.stack([values[f"T{a}"] for a in "XYZ"], axis=1) * metres_per_unit}
    c_root = _euler(root["axis"], to_rad(root["orientation"]))
    angles = to_rad(np.stack([values[f"R{a}"] for a in root["axis"]], axis=1))
    rot = {"root": c_root @ _euler(root["axis"], angles) @ c_root.T}
    n_frames = len(pos["root"])
    for bone in bones:
        a = np.zeros((n_frames, 3))
        for k, d in enumerate(bone.dof):
            a[:, bone.order.index(d[1].upper())] = to_rad(amc[bone.name][:, k])
        rot[bone.name] = rot[bone.parent] @ bone.c @ _euler(bone.order, a) @ bone.c.T
        pos[bone.name] = pos[bone.parent] + bone.length_m * np.einsum("fij,j->fi", rot[bone.name], bone.direction)
    names = ("root",) + tuple(b.name for b in bones)
    return JointTracks(amc_path.stem, fps, names, np.stack([pos[n] for n in names], axis=1), np.stack([rot[n] for n in names], axis=1))


def read_asf_amc(asf_path: str | Path, amc_path: str | Path, fps: float = 120.0) -> SourceMotion:
    """Read an Acclaim skeleton and motion (HDM05, CMU) into bone end points, metres, z up (from Y up)."""
    tracks = read_asf_amc_joints(asf_path, amc_path, fps)
    positions = tracks.positions @ Y_UP_TO_Z_UP.T
    return SourceMotion(tracks.name, fps, tracks.joint_names, positions, _ASF_MAP)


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
