"""The body model and kinematics shared by the procedural motions (:mod:`~occlupose.sim.procedural`,
:mod:`~occlupose.sim.gait`): rotation helpers, a body's bone lengths (:class:`_Geometry`), the one
forward kinematics every pose goes through (:func:`_forward_kinematics`: pelvis position and
heading, then one rotation per segment relative to its parent), two-bone inverse kinematics for
legs and arms, the trunk, head, arm and foot rotations the motions design, the lowering of the
pelvis that keeps planted legs within reach (:func:`_feasible_pelvis_z`), the argument checks, and
:data:`TOE_HEIGHT_M`, the height of a planted toe point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from .skeleton import SIM_INDEX, SIM_JOINTS, BodyDimensions, Motion

__all__ = ["TOE_HEIGHT_M"]

#: Height of a planted toe point above the floor (the sole's radius there), metres.
TOE_HEIGHT_M = 0.02
#: Knee slack of the standing pose: hip-to-ankle distance over the leg length (knees ~6 deg bent).
_STAND_EXTENSION = 0.998
_EX, _EY, _EZ = np.eye(3)


# ----------------------------------------------------------------------------------- rotations
def _rot(axis: int, angle_rad) -> np.ndarray:
    """Rotations ``(..., 3, 3)`` by ``angle_rad (...)`` about axis 0 (x), 1 (y) or 2 (z)."""
    a = np.asarray(angle_rad, dtype=float)
    c, s = np.cos(a), np.sin(a)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    r = np.zeros(a.shape + (3, 3))
    r[..., axis, axis] = 1.0
    r[..., i, i], r[..., j, j], r[..., i, j], r[..., j, i] = c, c, -s, s
    return r


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def _bone_frame(bone_dir: np.ndarray, x_hint: np.ndarray) -> np.ndarray:
    """Rotations ``(F, 3, 3)`` whose -z axis is ``bone_dir (F, 3)`` and x axis is ``x_hint`` made
    orthogonal to it (bones hang along the local -z axis)."""
    z = -_unit(bone_dir)
    x = x_hint - np.sum(x_hint * z, axis=-1, keepdims=True) * z
    bad = np.linalg.norm(x, axis=-1) < 1e-6
    if bad.any():
        alt = np.cross(z[bad], _EY) + 1e-3 * _EX
        x[bad] = alt - np.sum(alt * z[bad], axis=-1, keepdims=True) * z[bad]
    x = _unit(x)
    return np.stack([x, np.cross(z, x), z], axis=-1)


def _smooth(u) -> np.ndarray:
    """Quintic smoothstep of ``u`` clipped to [0, 1]: zero slope and curvature at both ends."""
    u = np.clip(u, 0.0, 1.0)
    return u * u * u * (10.0 - 15.0 * u + 6.0 * u * u)


def _apply(r: np.ndarray, v) -> np.ndarray:
    return np.einsum("...ij,...j->...i", r, np.broadcast_to(v, r.shape[:-1]))


# ----------------------------------------------------------------------------------- body
@dataclass(frozen=True)
class _Geometry:
    """Bone lengths (metres) of a body, as the forward kinematics uses them."""

    hip_half: float
    spine: float
    head: float
    shoulder_half: float
    upper_arm: float
    forearm: float
    thigh: float
    shank: float
    foot: float
    ankle_height: float
    heel_back: float
    stance_half: float
    height: float
    girth: float

    @classmethod
    def of(cls, body: BodyDimensions) -> "_Geometry":
        if not isinstance(body, BodyDimensions):
            raise ValueError(f"Expected body to be a BodyDimensions, got {type(body).__name__}")
        b, h = body.bone_lengths(), body.height_m
        return cls(b["left_hip"], b["neck"], b["head"], b["left_shoulder"], b["left_elbow"], b["left_hand"],
                   b["left_knee"], b["left_foot"], b["left_toe"], body.ankle_height_m, 0.025 * h, 0.045 * h, h, body.girth)

    @property
    def leg(self) -> float:
        return self.thigh + self.shank

    @property
    def arm(self) -> float:
        return self.upper_arm + self.forearm

    @property
    def toe_offset(self) -> np.ndarray:
        """Toe point relative to the ankle, flat foot facing +x: down to :data:`TOE_HEIGHT_M`."""
        drop = self.ankle_height - TOE_HEIGHT_M
        return np.array([np.sqrt(self.foot**2 - drop**2), 0.0, -drop])

    @property
    def heel_offset(self) -> np.ndarray:
        """Heel's floor contact relative to the ankle, flat foot facing +x."""
        return np.array([-self.heel_back, 0.0, -self.ankle_height])

    @property
    def standing_pelvis_z(self) -> float:
        lateral = self.hip_half - self.stance_half
        return self.ankle_height + np.sqrt((_STAND_EXTENSION * self.leg) ** 2 - lateral**2)


_SEGMENTS = ("trunk", "head", "left_upper_arm", "left_forearm", "right_upper_arm", "right_forearm",
             "left_thigh", "left_shank", "left_foot", "right_thigh", "right_shank", "right_foot")
_SIDES = (("left", 1.0), ("right", -1.0))


def _forward_kinematics(geo: _Geometry, pelvis_m: np.ndarray, root: np.ndarray, local: dict) -> np.ndarray:
    """Points ``(F, 17, 3)`` from the pelvis ``(F, 3)``, its rotation ``root (F, 3, 3)`` (heading
    and list) and each segment's rotation relative to its parent in ``local`` (keys
    :data:`_SEGMENTS`, ``(F, 3, 3)``). Bones lie along the segments' local -z axes (the spine and
    the neck-to-head along +z), hips and shoulders along the local y axes."""
    out = np.empty((len(pelvis_m), len(SIM_JOINTS), 3))
    put = lambda name, value: out.__setitem__((slice(None), SIM_INDEX[name]), value)
    trunk = root @ local["trunk"]
    neck = pelvis_m + _apply(trunk, [0.0, 0.0, geo.spine])
    put("neck", neck)
    put("torso", 0.5 * (neck + pelvis_m))
    put("head", neck + _apply(trunk @ local["head"], [0.0, 0.0, geo.head]))
    for side, s in _SIDES:
        shoulder = neck + _apply(trunk, [0.0, s * geo.shoulder_half, 0.0])
        upper = trunk @ local[f"{side}_upper_arm"]
        elbow = shoulder + _apply(upper, [0.0, 0.0, -geo.upper_arm])
        put(f"{side}_shoulder", shoulder)
        put(f"{side}_elbow", elbow)
        put(f"{side}_hand", elbow + _apply(upper @ local[f"{side}_forearm"], [0.0, 0.0, -geo.forearm]))
        hip = pelvis_m + _apply(root, [0.0, s * geo.hip_half, 0.0])
        thigh = root @ local[f"{side}_thigh"]
        knee = hip + _apply(thigh, [0.0, 0.0, -geo.thigh])
        shank = thigh @ local[f"{side}_shank"]
        ankle = knee + _apply(shank, [0.0, 0.0, -geo.shank])
        put(f"{side}_hip", hip)
        put(f"{side}_knee", knee)
        put(f"{side}_foot", ankle)
        put(f"{side}_toe", ankle + _apply(shank @ local[f"{side}_foot"], geo.toe_offset))
    return out


def _two_bone(base: np.ndarray, goal: np.ndarray, l1: float, l2: float, bend_hint: np.ndarray):
    """Middle and end points ``(F, 3)`` of a two-bone chain from ``base`` towards ``goal``, the middle
    joint displaced towards ``bend_hint``; a goal out of reach is approached along the line."""
    v = goal - base
    d = np.linalg.norm(v, axis=-1)
    u = v / np.maximum(d, 1e-12)[:, None]
    d = np.clip(d, abs(l1 - l2) + 1e-6, (l1 + l2) * (1.0 - 1e-9))
    cos_a = np.clip((l1 * l1 + d * d - l2 * l2) / (2.0 * l1 * d), -1.0, 1.0)
    n = bend_hint - np.sum(bend_hint * u, axis=-1, keepdims=True) * u
    bad = np.linalg.norm(n, axis=-1) < 1e-6
    n[bad] = np.cross(u[bad], _EY) + 1e-3 * _EZ
    n = _unit(n - np.sum(n * u, axis=-1, keepdims=True) * u)
    middle = base + l1 * (cos_a[:, None] * u + np.sqrt(1.0 - cos_a**2)[:, None] * n)
    return middle, base + d[:, None] * u


def _transpose(r: np.ndarray) -> np.ndarray:
    return np.swapaxes(r, -1, -2)


def _legs_local(geo, pelvis_m, root, ankles: dict, feet: dict, knee_forward: np.ndarray) -> dict:
    """Thigh, shank and foot rotations putting each ankle on ``ankles[side] (F, 3)`` with the foot's
    world rotation ``feet[side] (F, 3, 3)``; knees bend towards ``knee_forward (F, 3)`` (or a dict
    of them per side)."""
    out = {}
    for side, s in _SIDES:
        hip = pelvis_m + _apply(root, [0.0, s * geo.hip_half, 0.0])
        forward = knee_forward[side] if isinstance(knee_forward, dict) else knee_forward
        knee, ankle = _two_bone(hip, ankles[side], geo.thigh, geo.shank, forward)
        thigh = _bone_frame(knee - hip, forward)
        shank = _bone_frame(ankle - knee, forward)
        out[f"{side}_thigh"] = _transpose(root) @ thigh
        out[f"{side}_shank"] = _transpose(thigh) @ shank
        out[f"{side}_foot"] = _transpose(shank) @ feet[side]
    return out


def _arm_local(flex_deg, abduction_deg, elbow_deg, s: float):
    """Upper arm and forearm rotations from shoulder flexion (forward), abduction (outward) and
    elbow flexion, degrees ``(F,)``; ``s`` = +1 left, -1 right."""
    upper = _rot(1, -np.radians(flex_deg)) @ _rot(0, s * np.radians(abduction_deg))
    return upper, _rot(1, -np.radians(elbow_deg))


def _arm_ik_local(geo, shoulder, trunk_world, goal, s: float):
    """Upper arm and forearm rotations (relative to the trunk) putting the wrist on ``goal (F, 3)``."""
    hint = _apply(trunk_world, [-1.0, 0.35 * s, -0.4])  # elbow back, out and down
    elbow, hand = _two_bone(shoulder, goal, geo.upper_arm, geo.forearm, hint)
    upper = _bone_frame(elbow - shoulder, -hint)
    fore = _bone_frame(hand - elbow, -hint)
    return _transpose(trunk_world) @ upper, _transpose(upper) @ fore


def _motion(name, geo, fps, pelvis_m, heading, roll, trunk, head, arms, legs_from) -> Motion:
    """Assemble a motion: root from heading/roll (rad ``(F,)``), then legs by IK via ``legs_from``."""
    root = _rot(2, heading) @ _rot(0, roll)
    local = {"trunk": trunk, "head": head, **arms}
    local.update(legs_from(root))
    return Motion(name, float(fps), _forward_kinematics(geo, pelvis_m, root, local))


def _trunk_local(lean_deg, twist_deg=0.0):
    """Trunk rotation relative to the pelvis: twist (to the left) after a forward lean, degrees."""
    return _rot(2, np.radians(twist_deg)) @ _rot(1, np.radians(lean_deg))


def _head_local(yaw_deg, pitch_deg):
    """Head rotation relative to the trunk: yaw (to the left) after a nod forward, degrees."""
    return _rot(2, np.radians(yaw_deg)) @ _rot(1, np.radians(pitch_deg))


def _foot_world(yaw, pitch) -> np.ndarray:
    """Foot rotation: heading ``yaw``, then ``pitch`` (rad, positive = toes down, heel up)."""
    return _rot(2, yaw) @ _rot(1, pitch)


def _flat_feet(geo, n, x=0.0):
    """Both feet planted flat, side by side at ``x``, facing +x: ankles ``(n, 3)`` and rotations."""
    ankles = {side: np.tile([x, s * geo.stance_half, geo.ankle_height], (n, 1)) for side, s in _SIDES}
    return ankles, {side: np.broadcast_to(np.eye(3), (n, 3, 3)) for side, _ in _SIDES}


def _forward_knees(heading) -> np.ndarray:
    heading = np.asarray(heading, dtype=float)
    return np.stack([np.cos(heading), np.sin(heading), np.zeros_like(heading)], axis=-1)


def _rest_abduction(geo) -> float:
    return 6.0 + 8.0 * (geo.girth - 1.0)


def _feasible_pelvis_z(geo, xy, yaw, roll, z, ankles, max_extension, fps):
    """Lower the pelvis heights ``z (F,)`` wherever a planted leg (``ankles[side] (F, 3)``, NaN in
    swing) would extend beyond ``max_extension (F,)`` of its length: by a smooth envelope of the
    shortfall (max-filtered over 0.12 s, then Gaussian-smoothed), then clipped at 0.9995."""
    def highest(extension):
        limit = np.full(len(z), np.inf)
        for side, s in _SIDES:
            hip_xy = xy + s * geo.hip_half * np.column_stack([-np.sin(yaw) * np.cos(roll), np.cos(yaw) * np.cos(roll)])
            hip_dz = s * geo.hip_half * np.sin(roll)
            horizontal2 = np.nan_to_num(np.sum((ankles[side][:, :2] - hip_xy) ** 2, axis=1))
            reach = np.sqrt(np.maximum((extension * geo.leg) ** 2 - horizontal2, 0.0))
            limit = np.minimum(limit, np.where(np.isnan(ankles[side][:, 2]), np.inf, ankles[side][:, 2] - hip_dz + reach))
        return limit

    shortfall = np.maximum(z - highest(max_extension), 0.0)
    radius = max(int(round(0.12 * fps)), 1)
    sigma = radius / 3.0
    shortfall = ndimage.maximum_filter1d(shortfall, 2 * radius + 1, mode="nearest")
    shortfall = ndimage.gaussian_filter1d(shortfall, sigma, mode="nearest", truncate=3.0)
    return np.minimum(z - shortfall, highest(0.9995))


# ----------------------------------------------------------------------------------- validation
def _check_rng(rng) -> np.random.Generator:
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"Expected rng to be a numpy.random.Generator, got {type(rng).__name__}")
    return rng


def _check_range(name: str, value, low: float, high: float, unit: str = "") -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) or not low <= value <= high:
        shown = value.item() if isinstance(value, np.generic) else value
        raise ValueError(f"Expected {name} between {low} and {high}{unit}, got {shown!r}")
    return float(value)


def _n_frames(duration_s: float, fps: float) -> int:
    return int(round(duration_s * fps)) + 1
