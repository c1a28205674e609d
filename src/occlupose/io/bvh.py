"""BVH export of one tracked person: the 25-DOF body (:mod:`occlupose.body`) as a BVH skeleton.

**Hierarchy** (every BVH joint sits at the occlupose joint of its name; the root at the pelvis, the
middle of the hips)::

    pelvis (6 channels: position, then the torso's yaw, pitch, roll)
      torso (0)                        the mid-spine joint
        neck (3: the head's yaw, pitch, roll)
          head (0)                     the head centre
        left_shoulder (3) -> left_elbow (3) -> left_hand (0)
        right_shoulder (3) -> right_elbow (3) -> right_hand (0)
      left_hip (3) -> left_knee (3) -> left_foot (0)
      right_hip (3) -> right_knee (3) -> right_foot (0)

Elbows and knees have one DOF but three channels, the other two always 0: Blender's importer reads
a joint with fewer than three rotation channels wrongly. Joints without a DOF have ``CHANNELS 0``
(Blender and bvhio read that). The head, hands and feet end in an End Site (0.5, 0.3, 0.5 of their
own bone's length, up the head, along the forearm, and forward from the ankle).

**Frame and units.** Y up, metres: world ``(x, y, z)`` (z up) is written ``(X, Y, Z) = (x, z, -y)``,
a fixed rotation ``C``, and every rotation is conjugated, ``C R C^T``. So ``Rz(a)`` becomes a
rotation about Y by ``a``, ``Ry(a)`` one about Z by ``-a``, ``Rx(a)`` one about X by ``a``; the torso's
``Rz(yaw) Ry(pitch) Rx(roll)`` is written ``Yrotation Zrotation Xrotation`` = ``(yaw, -pitch, roll)``,
a shoulder's or hip's ``Ry(-flexion) Rx(s abduction) Rz(-s rotation)`` is ``Zrotation Xrotation
Yrotation`` = ``(flexion, s abduction, -s rotation)`` (``s = +1`` left, ``-1`` right), an elbow's
``Ry(-flexion)`` is ``Zrotation = flexion``, a knee's ``Ry(flexion)`` is ``Zrotation = -flexion``;
degrees, intrinsic in the listed order, as BVH readers (Blender's, bvhio) apply them. The person
faces +X at zero yaw; left is -Z. Positions are in metres (BVH cannot say so in the file): Blender's
importer at scale 1.0 gives the true size; tools expecting centimetres need a scale of 100. Blender's
default import axes (forward -Z, up Y) turn the file back into occlupose's world frame (z up).

**Rest pose and offsets.** At zero angles (the rest pose) the arms and legs hang down (-Y) and the
head points up (+Y). Each OFFSET is the median over the frames where the person is present of the
joint's position in its parent's frame (the tracker's bodies are rigid, so it is the same in every
frame: e.g. the elbow's is ``(0, -upper arm length, 0)``). The root's OFFSET is 0; its position
channels carry the pelvis.

**Frames.** One per frame number of the poses file (see :mod:`occlupose.io.export`); where the
person is absent, the last pose is held (before the first appearance: the first pose); a paused
person's pose is written as the file has it (the tracker holds it). Torso yaw
is unwrapped over time so it does not jump by 360 degrees. Frame Time = 1 / fps.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..joints import JOINT_INDEX

__all__ = ["BVH_JOINTS", "BVH_PARENTS", "write_bvh", "bvh_channels"]

_XYZ_POS = ("Xposition", "Yposition", "Zposition")
_YZX = ("Yrotation", "Zrotation", "Xrotation")
_ZXY = ("Zrotation", "Xrotation", "Yrotation")
_ZERO = (-1, 0.0)  # a channel that is always 0
#: (name, parent, rotation channels, (DOF index, sign) per channel), in file (depth-first) order.
_NODES = (
    ("pelvis", None, _YZX, ((3, 1.0), (4, -1.0), (5, 1.0))),
    ("torso", "pelvis", (), ()),
    ("neck", "torso", _YZX, ((6, 1.0), (7, -1.0), (8, 1.0))),
    ("head", "neck", (), ()),
    ("left_shoulder", "torso", _ZXY, ((9, 1.0), (10, 1.0), (11, -1.0))),
    ("left_elbow", "left_shoulder", _ZXY, ((12, 1.0), _ZERO, _ZERO)),
    ("left_hand", "left_elbow", (), ()),
    ("right_shoulder", "torso", _ZXY, ((13, 1.0), (14, -1.0), (15, 1.0))),
    ("right_elbow", "right_shoulder", _ZXY, ((16, 1.0), _ZERO, _ZERO)),
    ("right_hand", "right_elbow", (), ()),
    ("left_hip", "pelvis", _ZXY, ((17, 1.0), (18, 1.0), (19, -1.0))),
    ("left_knee", "left_hip", _ZXY, ((20, -1.0), _ZERO, _ZERO)),
    ("left_foot", "left_knee", (), ()),
    ("right_hip", "pelvis", _ZXY, ((21, 1.0), (22, -1.0), (23, 1.0))),
    ("right_knee", "right_hip", _ZXY, ((24, -1.0), _ZERO, _ZERO)),
    ("right_foot", "right_knee", (), ()),
)
#: The BVH joints in file order, and each one's parent (None for the root).
BVH_JOINTS: tuple[str, ...] = tuple(node[0] for node in _NODES)
BVH_PARENTS: dict[str, str | None] = {node[0]: node[1] for node in _NODES}
#: End Site of each leaf: (fraction of its own bone's length, unit direction in its own frame).
_END_SITES = {"head": (0.5, (0, 1, 0)), "left_hand": (0.3, (0, -1, 0)), "right_hand": (0.3, (0, -1, 0)),
              "left_foot": (0.5, (1, 0, 0)), "right_foot": (0.5, (1, 0, 0))}
#: World (z up) to BVH (Y up): (x, y, z) -> (x, z, -y).
C_BVH_WORLD = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
_AXIS = {"X": 0, "Y": 1, "Z": 2}


def _held(values: np.ndarray, present: np.ndarray) -> np.ndarray:
    """``values (F, ...)`` with every absent frame holding the last present one (the first before it)."""
    index = np.where(present, np.arange(len(present)), -1)
    index = np.maximum.accumulate(index)
    index[index < 0] = int(np.argmax(present))
    return values[index]


def bvh_channels(pose: np.ndarray) -> dict[str, np.ndarray]:
    """``pose (F, 25)`` -> each joint's rotation channel values ``(F, n)`` in degrees, in its channel
    order (see the module docstring); torso yaw unwrapped over the frames."""
    pose = np.array(pose, dtype=np.float64)
    pose[:, 3] = np.unwrap(pose[:, 3])
    out = {}
    for name, _, _, spec in _NODES:
        columns = [sign * pose[:, dof] if dof >= 0 else np.zeros(len(pose)) for dof, sign in spec]
        out[name] = np.degrees(np.stack(columns, axis=1)) if columns else np.zeros((len(pose), 0))
    return out


def _rotations(degrees: np.ndarray, channels) -> np.ndarray:
    """``(F, 3, 3)``: the product of the channels' rotations in their order (intrinsic), BVH frame."""
    r = np.broadcast_to(np.eye(3), (len(degrees), 3, 3)).copy()
    for k, channel in enumerate(channels):
        a = np.radians(degrees[:, k])
        c, s = np.cos(a), np.sin(a)
        i, j = (_AXIS[channel[0]] + 1) % 3, (_AXIS[channel[0]] + 2) % 3
        step = np.broadcast_to(np.eye(3), r.shape).copy()
        step[:, i, i], step[:, i, j], step[:, j, i], step[:, j, j] = c, -s, s, c
        r = r @ step
    return r


def _positions(joints_m: np.ndarray) -> dict[str, np.ndarray]:
    """Each BVH joint's position ``(F, 3)`` in the BVH frame, from ``joints_m (F, 15, 3)`` (world)."""
    bvh = joints_m @ C_BVH_WORLD.T
    out = {name: bvh[:, JOINT_INDEX[name]] for name in BVH_JOINTS if name in JOINT_INDEX}
    out["pelvis"] = 0.5 * (out["left_hip"] + out["right_hip"])
    return out


def _offsets(positions: dict, angles: dict) -> dict[str, np.ndarray]:
    """Each joint's median position in its parent's frame (BVH frame, metres); the root's is 0."""
    world_r, offsets = {}, {"pelvis": np.zeros(3)}
    for name, parent, channels, _ in _NODES:
        local = _rotations(angles[name], channels)
        world_r[name] = local if parent is None else world_r[parent] @ local
        if parent is not None:
            step = positions[name] - positions[parent]
            offsets[name] = np.median(np.einsum("fji,fj->fi", world_r[parent], step), axis=0)
    return offsets


def _hierarchy(offsets: dict) -> list[str]:
    children = {name: [n for n, p in BVH_PARENTS.items() if p == name] for name in BVH_JOINTS}
    lines = ["HIERARCHY"]

    def node(name: str, depth: int) -> None:
        pad, spec = "  " * depth, _NODES[BVH_JOINTS.index(name)]
        channels = (_XYZ_POS if spec[1] is None else ()) + spec[2]
        lines.extend([f"{pad}{'ROOT' if spec[1] is None else 'JOINT'} {name}", pad + "{",
                      f"{pad}  OFFSET {_numbers(offsets[name])}", f"{pad}  CHANNELS {len(channels)} {' '.join(channels)}".rstrip()])
        for child in children[name]:
            node(child, depth + 1)
        if name in _END_SITES:
            fraction, direction = _END_SITES[name]
            end = fraction * np.linalg.norm(offsets[name]) * np.array(direction, dtype=np.float64)
            lines.extend([f"{pad}  End Site", pad + "  {", f"{pad}    OFFSET {_numbers(end)}", pad + "  }"])
        lines.append(pad + "}")

    node("pelvis", 0)
    return lines


def _numbers(values) -> str:
    return " ".join(f"{v:.6f}" for v in np.asarray(values, dtype=np.float64).ravel().round(6) + 0.0)  # no "-0.000000"


def write_bvh(track, out, fps: float) -> Path:
    """Write one person (an :class:`~occlupose.io.export.PersonTrack`) as BVH at ``fps`` (Hz) to ``out``.

    See the module docstring for the hierarchy, the Y-up frame (metres, degrees) and held frames."""
    joints = _held(track.joints_m, track.present)
    angles = bvh_channels(_held(track.pose, track.present))
    positions = _positions(joints)
    seen = {name: value[track.present] for name, value in positions.items()}
    offsets = _offsets(seen, {name: value[track.present] for name, value in angles.items()})
    motion = np.concatenate([positions["pelvis"]] + [angles[name] for name in BVH_JOINTS], axis=1)
    lines = _hierarchy(offsets) + ["MOTION", f"Frames: {len(motion)}", f"Frame Time: {1.0 / fps:.8f}"]
    lines.extend(_numbers(row) for row in motion)
    out = Path(out)
    out.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return out
