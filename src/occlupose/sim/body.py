"""The rendered body: 23 capsules and ellipsoids hung on the 17 simulator points.

Deliberately NOT the tracker's 10-cylinder model (paper III-C): a head ellipsoid, a neck, chest,
abdomen and pelvis volumes, shoulder caps, tapered limbs (two capsules per thigh and upper arm),
hand and foot ellipsoids, all scaled by the person's height and girth, so the tracker meets the
model mismatch it meets with real people. Radii are for a 1.75 m person of average build
(anthropometric tables, rounded); ``girth`` scales every radius across the body's long axes.
"""

from __future__ import annotations

import numpy as np

from .skeleton import SIM_INDEX, BodyDimensions, facing_of, pelvis_of

__all__ = ["body_primitives", "PART_NAMES", "joint_radii"]

_REF_HEIGHT = 1.75

#: capsule parts: (name, from point, to point, radius at 1.75 m, fraction of the bone covered)
_CAPSULES = [
    ("neck", "neck", "head", 0.055, 0.45),
    ("left_shoulder_cap", "neck", "left_shoulder", 0.06, 1.0),
    ("right_shoulder_cap", "neck", "right_shoulder", 0.06, 1.0),
    ("left_upper_arm", "left_shoulder", "left_elbow", 0.048, 0.55),
    ("left_upper_arm_low", "left_shoulder", "left_elbow", 0.040, 1.0),
    ("right_upper_arm", "right_shoulder", "right_elbow", 0.048, 0.55),
    ("right_upper_arm_low", "right_shoulder", "right_elbow", 0.040, 1.0),
    ("left_forearm", "left_elbow", "left_hand", 0.036, 1.0),
    ("right_forearm", "right_elbow", "right_hand", 0.036, 1.0),
    ("left_thigh", "left_hip", "left_knee", 0.080, 0.5),
    ("left_thigh_low", "left_hip", "left_knee", 0.060, 1.0),
    ("right_thigh", "right_hip", "right_knee", 0.080, 0.5),
    ("right_thigh_low", "right_hip", "right_knee", 0.060, 1.0),
    ("left_shin", "left_knee", "left_foot", 0.048, 1.0),
    ("right_shin", "right_knee", "right_foot", 0.048, 1.0),
]
_ELLIPSOIDS = ["head", "chest", "abdomen", "pelvis", "left_hand", "right_hand", "left_foot", "right_foot"]
PART_NAMES: tuple[str, ...] = tuple(c[0] for c in _CAPSULES) + tuple(_ELLIPSOIDS)


def _unit(v):
    n = np.linalg.norm(v)
    return v / n if n > 1e-9 else np.array([0.0, 0.0, 1.0])


def _frame(z_axis, x_hint):
    """Rotation whose third column is ``z_axis`` and first is ``x_hint`` made orthogonal."""
    z = _unit(z_axis)
    x = x_hint - np.dot(x_hint, z) * z
    x = _unit(x) if np.linalg.norm(x) > 1e-6 else _unit(np.cross(z, [0.0, 1.0, 0.0]) + 1e-3)
    return np.column_stack([x, np.cross(z, x), z])


def _ellipsoid(centre, rotation, radii):
    return np.concatenate([centre, rotation.ravel(), radii])


def body_primitives(points: np.ndarray, body: BodyDimensions):
    """Primitives of one person at one instant.

    points : (17, 3) world metres in :data:`~occlupose.sim.skeleton.SIM_JOINTS` order.
    Returns ``capsules (15, 7)``, ``ellipsoids (8, 15)`` (see :mod:`occlupose.sim.render`).
    """
    s = body.height_m / _REF_HEIGHT
    g = s * body.girth
    p = lambda name: points[SIM_INDEX[name]]
    capsules = []
    for _, a, b, radius, fraction in _CAPSULES:
        start, end = p(a), p(b)
        capsules.append([*start, *(start + fraction * (end - start)), radius * g])
    pelvis, neck = pelvis_of(points), p("neck")
    facing = facing_of(points)
    up = _unit(neck - pelvis)
    trunk = _frame(up, facing)  # x forward, y left, z up the spine
    spine = neck - pelvis
    head_axis = _unit(p("head") - neck)
    ellipsoids = [
        _ellipsoid(p("head") + 0.01 * s * head_axis, _frame(head_axis, facing), np.array([0.095, 0.08, 0.115]) * [g, g, s]),
        _ellipsoid(pelvis + 0.70 * spine - 0.01 * s * facing, trunk, np.array([0.105, 0.165, 0.17]) * [g, g, s]),
        _ellipsoid(pelvis + 0.38 * spine, trunk, np.array([0.10, 0.145, 0.15]) * [g, g, s]),
        _ellipsoid(pelvis + 0.04 * spine, trunk, np.array([0.10, 0.165, 0.11]) * [g, g, s]),
    ]
    for side in ("left", "right"):
        wrist, elbow = p(f"{side}_hand"), p(f"{side}_elbow")
        along = _unit(wrist - elbow)
        ellipsoids.append(_ellipsoid(wrist + 0.075 * s * along, _frame(along, facing), np.array([0.022, 0.045, 0.085]) * [g, g, s]))
    for side in ("left", "right"):
        ankle, toe = p(f"{side}_foot"), p(f"{side}_toe")
        along = _unit(toe - ankle)
        centre = ankle + 0.55 * (toe - ankle) - np.array([0.0, 0.0, 0.015 * s])
        rot = _frame(along, np.array([0.0, 0.0, 1.0]))
        ellipsoids.append(_ellipsoid(centre, rot, np.array([0.04, 0.045, 0.115]) * [s, g, s]))
    return np.array(capsules), np.array(ellipsoids)


def joint_radii(body: BodyDimensions) -> np.ndarray:
    """``(17,)`` approximate body radius around each simulator point, for the visibility test."""
    s, g = body.height_m / _REF_HEIGHT, body.girth * body.height_m / _REF_HEIGHT
    radius = {
        "head": 0.09 * g, "neck": 0.055 * g, "torso": 0.10 * g, "left_shoulder": 0.055 * g, "right_shoulder": 0.055 * g,
        "left_elbow": 0.04 * g, "right_elbow": 0.04 * g, "left_hand": 0.025 * g, "right_hand": 0.025 * g,
        "left_hip": 0.08 * g, "right_hip": 0.08 * g, "left_knee": 0.055 * g, "right_knee": 0.055 * g,
        "left_foot": 0.045 * s, "right_foot": 0.045 * s, "left_toe": 0.03 * s, "right_toe": 0.03 * s,
    }
    return np.array([radius[name] for name in SIM_INDEX])
