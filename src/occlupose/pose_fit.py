"""The inverse of the body's forward kinematics (:mod:`occlupose.body`): a 25-DOF pose from the 15
joint positions, for retargeting motion capture onto the body and for tests. A rigid fit of the
torso, each limb's angles from its joints, then an optional bounded least-squares refinement.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import least_squares

from .body import DOF_LIMITS, N_DOF, BodyShape, clip_to_limits, forward_kinematics
from .joints import JOINT_NAMES

__all__ = ["pose_from_joints"]


def _rot(axis: int, angle: float) -> np.ndarray:
    r = np.eye(3)
    c, s = math.cos(angle), math.sin(angle)
    i, j = (axis + 1) % 3, (axis + 2) % 3
    r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
    return r


def _unit(v: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(v)
    return v / norm if norm > 1e-12 else np.array([0.0, 0.0, -1.0])


def _violation(values, dofs) -> float:
    lo, hi = DOF_LIMITS[list(dofs), 0], DOF_LIMITS[list(dofs), 1]
    return float(np.sum(np.maximum(lo - values, 0) + np.maximum(values - hi, 0)))


def _fit_torso(joints: np.ndarray, shape: BodyShape) -> tuple[np.ndarray, np.ndarray]:
    """Rigid (Kabsch) fit of the torso's 6 joints; returns the pelvis (3,) and ``R_torso (3, 3)``."""
    idx = [JOINT_NAMES.index(n) for n in ("left_hip", "right_hip", "neck", "torso", "left_shoulder", "right_shoulder")]
    length, ws, wh = shape.torso.length_m, shape.shoulder_half_width_m, shape.hip_half_width_m
    local = np.array([(0, wh, 0), (0, -wh, 0), (0, 0, length), (0, 0, length / 2), (0, ws, length), (0, -ws, length)])
    seen = joints[idx]
    lc, sc = local.mean(axis=0), seen.mean(axis=0)
    u, _, vt = np.linalg.svd((seen - sc).T @ (local - lc))
    r = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    return sc - r @ lc, r


def _limb_angles(r_parent, root, upper_m: float, middle, end, side: float, leg: bool, dofs) -> np.ndarray:
    """(flexion, abduction, rotation, bend) of one limb from the observed ``middle`` (elbow, knee)
    and ``end`` (wrist, ankle) joints; of the two Euler branches, the one nearer the limits."""
    d = r_parent.T @ _unit(middle - root)
    a0 = side * math.asin(np.clip(d[1], -1.0, 1.0))
    f0 = math.atan2(d[0], -d[2])
    best = None
    for f, a in ((f0, a0), ((f0 + 2 * math.pi) % (2 * math.pi) - math.pi, math.pi - a0)):
        r = r_parent @ _rot(1, -f) @ _rot(0, side * a)
        c = r.T @ _unit(end - (root - upper_m * r[:, 2]))
        bend = math.acos(np.clip(-c[2], -1.0, 1.0))
        cx, cy = (-c[0], c[1]) if leg else (c[0], -c[1])
        twist = side * math.atan2(cy, cx) if math.hypot(cx, cy) > 1e-9 else 0.0
        angles = np.array([f, a, twist, bend])
        cost = _violation(angles, dofs)
        if best is None or cost < best[0] - 1e-12:
            best = (cost, angles)
    return best[1]


def _head_angles(r_torso, neck, head) -> np.ndarray:
    """(yaw, pitch, roll): only the head axis is seen, so pick the smallest angles within limits."""
    d = r_torso.T @ _unit(head - neck)
    yaw = np.concatenate([np.linspace(DOF_LIMITS[6, 0], DOF_LIMITS[6, 1], 141), [0.0]])
    dx, dy = np.cos(yaw) * d[0] + np.sin(yaw) * d[1], -np.sin(yaw) * d[0] + np.cos(yaw) * d[1]
    roll, pitch = -np.arcsin(np.clip(dy, -1, 1)), np.arctan2(dx, d[2])
    angles = np.stack([yaw, pitch, roll], axis=1)
    lo, hi = DOF_LIMITS[6:9, 0], DOF_LIMITS[6:9, 1]
    cost = 1e3 * np.sum(np.maximum(lo - angles, 0) + np.maximum(angles - hi, 0), axis=1) + np.sum(angles**2, axis=1)
    return angles[np.argmin(cost)]


def _torso_angles(rt: np.ndarray) -> np.ndarray:
    """(yaw, pitch, roll) of ``R_torso``; of the two Euler branches, the one nearer the limits."""
    pitch = math.asin(np.clip(-rt[2, 0], -1.0, 1.0))
    yaw, roll = math.atan2(rt[1, 0], rt[0, 0]), math.atan2(rt[2, 1], rt[2, 2])
    wrap = lambda a: (a + math.pi) % (2 * math.pi) - math.pi
    candidates = [np.array([yaw, pitch, roll]), np.array([wrap(yaw + math.pi), math.pi - pitch, wrap(roll + math.pi)])]
    return min(candidates, key=lambda c: _violation(c[1:], (4, 5)))


def _analytic_pose(joints: np.ndarray, shape: BodyShape) -> np.ndarray:
    pelvis, rt = _fit_torso(joints, shape)
    pose = np.zeros(N_DOF)
    pose[:3] = pelvis
    pose[3:6] = _torso_angles(rt)
    neck = pelvis + shape.torso.length_m * rt[:, 2]
    pose[6:9] = _head_angles(rt, neck, joints[0])
    for side_index in range(4):
        side, leg = (1.0 if side_index % 2 == 0 else -1.0), side_index >= 2
        j = 3 + 3 * side_index
        width = shape.hip_half_width_m if leg else shape.shoulder_half_width_m
        root = (pelvis if leg else neck) + side * width * rt[:, 1]
        dofs = range(9 + 4 * side_index, 13 + 4 * side_index)
        upper = (shape.thigh if leg else shape.upper_arm).length_m
        pose[list(dofs)] = _limb_angles(rt, root, upper, joints[j + 1], joints[j + 2], side, leg, dofs)
    return clip_to_limits(pose)


def pose_from_joints(joints: np.ndarray, shape: BodyShape = BodyShape(), refine: bool = True) -> np.ndarray:
    """An approximate inverse of :func:`forward_kinematics`: ``joints (15, 3)`` -> ``pose (25,)``.

    The torso (root and rotation) is a rigid least-squares fit of hips, neck, torso and shoulders;
    each limb's angles follow from its joint directions, the head's from its axis (its twist is not
    observable and is kept small). With ``refine`` a bounded least-squares fit of all 25 DOFs to the
    15 joints follows. Unobservable angles (head yaw beyond what the axis needs, limb rotation of a
    straight limb) stay near 0. The result is within :data:`DOF_LIMITS`.
    """
    seen = np.asarray(joints, dtype=np.float64)
    if seen.shape != (len(JOINT_NAMES), 3) or not np.isfinite(seen).all():
        raise ValueError(f"Expected finite joints with shape ({len(JOINT_NAMES)}, 3), got shape {seen.shape}")
    pose = _analytic_pose(seen, shape)
    if not refine:
        return pose
    lower, upper = DOF_LIMITS[:, 0].copy(), DOF_LIMITS[:, 1].copy()
    lower[3], upper[3] = pose[3] - math.pi, pose[3] + math.pi
    x0 = np.clip(pose, lower, upper)
    steps = 1e-6 * np.eye(N_DOF)

    def residual(x):
        return (forward_kinematics(x[None], shape).joints[0] - seen).ravel()

    def jacobian(x):
        j = forward_kinematics(np.vstack([x, x + steps]), shape).joints.reshape(N_DOF + 1, -1)
        return ((j[1:] - j[0]) / 1e-6).T

    fit = least_squares(residual, x0, jac=jacobian, bounds=(lower, upper), xtol=1e-10, ftol=1e-10)
    best = fit.x if fit.cost <= 0.5 * np.sum(residual(x0) ** 2) else x0
    return clip_to_limits(best)
