"""Acclaim ASF/AMC motion files (HDM05, CMU) as :class:`~occlupose.sim.motion_files.SourceMotion`:
the ASF skeleton (units, root, bone data, hierarchy) and AMC motion parsers, the bones' forward
kinematics in the file's axes (:func:`read_asf_amc_joints`: bone end points, metres, Y up), and
:func:`read_asf_amc`, which maps them onto the 17 points and turns Y up into z up (the rules are in
the docstring of :mod:`~occlupose.sim.motion_files`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .motion_files import JointTracks, SourceMotion, _axis_rotation, _sim_map

__all__ = ["read_asf_amc", "read_asf_amc_joints"]

#: A proper rotation taking a Y-up right-handed frame to Z up: (x, y, z) -> (x, -z, y).
Y_UP_TO_Z_UP = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])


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
