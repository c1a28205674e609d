"""BVH motion files as :class:`~occlupose.sim.motion_files.SourceMotion`: the HIERARCHY and MOTION
parser, the forward kinematics of a rig (:func:`read_bvh_joints`, in the file's unit and axes), and
:func:`read_bvh` for the known rig families (Bandai-Namco, CMU on the iClone rig, CMU cgspeed): the
17 points' map of each, the head centre added on the head's axis, a prepended T-pose frame dropped,
the up axis turned onto +z and the unit chosen that gives a plausible standing height (the rules
are in the docstring of :mod:`~occlupose.sim.motion_files`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .motion_files import Expression, JointTracks, SourceMotion, _axis_rotation, _rotation_to_z, _sim_map
from .skeleton import SIM_INDEX

__all__ = ["read_bvh", "read_bvh_joints"]

UNITS_M = {"m": 1.0, "cm": 0.01, "inch": 0.0254, "mm": 0.001}
#: Head centre above the ankles, as a fraction of the height (Drillis & Contini, as BodyDimensions).
HEAD_ABOVE_ANKLE = 0.936 - 0.039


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
