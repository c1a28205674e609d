"""Fit a recorded motion to a body: keep each bone's direction, take the body's bone lengths.

:func:`retarget` turns the 17 points of a :class:`~occlupose.sim.motion_files.SourceMotion`, in the
source's own proportions and placement, into a :class:`~occlupose.sim.skeleton.Motion` of a
:class:`~occlupose.sim.skeleton.BodyDimensions`: the skeleton is rebuilt from the pelvis along the
:data:`~occlupose.sim.skeleton.PARENT` tree, the pelvis path is scaled by the ratio of leg lengths,
the motion is moved into its own frame (pelvis above the origin at frame 0, facing +x) and lowered
onto the floor.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from .skeleton import PARENT, SIM_INDEX, SIM_JOINTS, BodyDimensions, Motion, facing_of, pelvis_of

__all__ = ["BONES", "TOE_RADIUS_M", "retarget", "bone_lengths_of", "bone_length_report", "leg_length_m", "lowest_foot_point_z"]

#: Bones in build order (parents first): the point at each bone's end; torso is derived.
BONES: tuple[str, ...] = (
    "left_hip", "right_hip", "neck", "head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
    "left_hand", "right_hand", "left_knee", "right_knee", "left_foot", "right_foot", "left_toe", "right_toe",
)
#: Radius of the toe below the toe point, metres (the floor touches the sole, not the joint).
TOE_RADIUS_M = 0.02
#: A source foot more than this above the source's floor is in flight (jump, run): no floor contact.
FLIGHT_M = 0.05
#: A foot point slower than this, for at least PLANT_S seconds, is planted.
PLANT_SPEED_M_S = 0.3
PLANT_S = 0.1
#: Gaussian time constant, seconds, of the per-frame floor offset.
FLOOR_SMOOTHING_S = 0.05
_ANKLE_HEIGHT_FRACTION = BodyDimensions().ankle_height_m / BodyDimensions().height_m
_LEG_FRACTION = (BodyDimensions().bone_lengths()["left_knee"] + BodyDimensions().bone_lengths()["left_foot"]) / BodyDimensions().height_m


def _parent_points(points: np.ndarray, bone: str) -> np.ndarray:
    parent = PARENT[bone]
    return pelvis_of(points) if parent == "pelvis" else points[:, SIM_INDEX[parent]]


def bone_lengths_of(points_m: np.ndarray) -> np.ndarray:
    """Per-frame bone lengths ``(F, 16)`` in :data:`BONES` order of points ``(F, 17, 3)``, metres."""
    return np.stack([np.linalg.norm(points_m[:, SIM_INDEX[b]] - _parent_points(points_m, b), axis=1) for b in BONES], axis=1)


def bone_length_report(motion: Motion) -> dict[str, tuple[float, float, float]]:
    """``{bone: (min, max, std)}`` of each bone's length over the frames, metres."""
    lengths = bone_lengths_of(motion.positions_m)
    return {b: (float(lengths[:, i].min()), float(lengths[:, i].max()), float(lengths[:, i].std())) for i, b in enumerate(BONES)}


def leg_length_m(points_m: np.ndarray) -> float:
    """Median over frames and sides of hip-to-knee plus knee-to-ankle, metres."""
    lengths = bone_lengths_of(points_m)
    legs = [lengths[:, BONES.index(f"{s}_knee")] + lengths[:, BONES.index(f"{s}_foot")] for s in ("left", "right")]
    return float(np.median(np.concatenate(legs)))


def lowest_foot_point_z(points_m: np.ndarray, ankle_height_m: float) -> np.ndarray:
    """Per frame ``(F,)`` the lowest sole point: ankles less ``ankle_height_m``, toes less the toe radius."""
    ankles = points_m[:, [SIM_INDEX["left_foot"], SIM_INDEX["right_foot"]], 2] - ankle_height_m
    toes = points_m[:, [SIM_INDEX["left_toe"], SIM_INDEX["right_toe"]], 2] - TOE_RADIUS_M
    return np.minimum(ankles.min(axis=1), toes.min(axis=1))


def _check_points(points_m: np.ndarray, fps: float, name: str) -> np.ndarray:
    p = np.asarray(points_m, dtype=np.float64)
    if p.ndim != 3 or p.shape[1:] != (len(SIM_JOINTS), 3) or p.shape[0] < 1:
        raise ValueError(f"Expected points_m with shape (F >= 1, {len(SIM_JOINTS)}, 3) for {name!r}, got {p.shape}")
    if not np.isfinite(p).all():
        raise ValueError(f"Expected finite points for {name!r}, got NaN or infinite values")
    if not fps > 0:
        raise ValueError(f"Expected fps > 0 for {name!r}, got {fps!r}")
    return p


def _into_motion_frame(p: np.ndarray) -> np.ndarray:
    """Rotate about z so frame 0 faces +x and shift so the frame-0 pelvis is above the origin."""
    facing = facing_of(p[0])
    yaw = np.arctan2(facing[1], facing[0])
    c, s = np.cos(-yaw), np.sin(-yaw)
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    origin = pelvis_of(p[0]) * np.array([1.0, 1.0, 0.0])
    return (p - origin) @ rz.T


def _bone_directions(p: np.ndarray, name: str) -> np.ndarray:
    """Unit directions ``(F, 16, 3)`` of the bones of points ``(F, 17, 3)``."""
    vectors = np.stack([p[:, SIM_INDEX[b]] - _parent_points(p, b) for b in BONES], axis=1)
    norms = np.linalg.norm(vectors, axis=2, keepdims=True)
    if (norms < 1e-9).any():
        frame, bone = np.argwhere(norms[..., 0] < 1e-9)[0]
        raise ValueError(f"Expected bones of non-zero length in {name!r}, got {BONES[bone]} of length 0 at frame {frame}")
    return vectors / norms


def _source_contact(source: np.ndarray, fps: float) -> np.ndarray:
    """Frames ``(F,)`` where the source stands on something: a sole point within :data:`FLIGHT_M` of
    the source's floor (its 5th percentile), or an ankle or toe held still (under
    :data:`PLANT_SPEED_M_S`) for :data:`PLANT_S` or more (a step onto a box, in uneven terrain)."""
    low = lowest_foot_point_z(source, _ANKLE_HEIGHT_FRACTION * leg_length_m(source) / _LEG_FRACTION)
    contact = low <= np.percentile(low, 5) + FLIGHT_M
    if len(source) < 2:
        return contact
    feet = source[:, [SIM_INDEX[j] for j in ("left_foot", "right_foot", "left_toe", "right_toe")]]
    speed = np.linalg.norm(np.gradient(feet, axis=0), axis=2) * fps
    still = ndimage.binary_opening(speed < PLANT_SPEED_M_S, structure=np.ones((max(int(round(PLANT_S * fps)), 1), 1)))
    return contact | still.any(axis=1)


def _floor_offset(target: np.ndarray, source: np.ndarray, body: BodyDimensions, fps: float, floor_snap: bool) -> np.ndarray:
    """Per-frame vertical shift ``(F,)`` that puts the target's lowest sole point on z = 0.

    Only frames where the source has a foot on its own floor count; the shift is interpolated
    across flights and then smoothed by a Gaussian of :data:`FLOOR_SMOOTHING_S`.
    """
    needed = -lowest_foot_point_z(target, body.ankle_height_m)
    if not floor_snap:
        return np.full(len(target), needed[0])
    contact = _source_contact(source, fps)
    frames = np.arange(len(target))
    shift = np.interp(frames, frames[contact], needed[contact])
    return ndimage.gaussian_filter1d(shift, FLOOR_SMOOTHING_S * fps, mode="nearest") if len(shift) > 1 else shift


def retarget(points_m: np.ndarray, fps: float, body: BodyDimensions, name: str, floor_snap: bool = True) -> Motion:
    """The motion of ``points_m`` on ``body``.

    Parameters
    ----------
    points_m : (F, 17, 3) float
        :data:`SIM_JOINTS` in the source's placement and proportions, metres, z up.
    fps : float
        Frames per second of ``points_m``.
    body : BodyDimensions
        The target's size; its bone lengths replace the source's, bone directions are kept.
    name : str
        Name of the motion.
    floor_snap : bool
        Lower each frame so that the lowest sole point touches z = 0 (ankle less the body's ankle
        height, toe less :data:`TOE_RADIUS_M`), smoothed over time and held (interpolated) through
        the source's flights: frames where no source foot is near its floor or planted (jumps).
        ``False`` keeps the first frame's offset for the whole motion (seated motions whose
        tracked feet are unreliable).

    Returns
    -------
    Motion
        Bone lengths exactly ``body.bone_lengths()``, torso at the midpoint of neck and pelvis,
        frame 0 with the pelvis above the origin and facing +x, the pelvis path scaled
        horizontally and vertically by the ratio of the leg lengths (target / source).
    """
    source = _into_motion_frame(_check_points(points_m, fps, name))
    directions = _bone_directions(source, name)
    lengths = body.bone_lengths()
    pelvis = pelvis_of(source) * (lengths["left_knee"] + lengths["left_foot"]) / leg_length_m(source)
    out = np.zeros_like(source)
    built = {"pelvis": pelvis}
    for i, bone in enumerate(BONES):
        built[bone] = built[PARENT[bone]] + lengths[bone] * directions[:, i]
        out[:, SIM_INDEX[bone]] = built[bone]
    out[:, SIM_INDEX["torso"]] = 0.5 * (built["neck"] + pelvis)
    out[:, :, 2] += _floor_offset(out, source, body, fps, floor_snap)[:, None]
    return Motion(name, fps, out)
