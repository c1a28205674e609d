"""Built-in procedural motions: walking, jogging, turning, sitting, reaching, bending, idling.

Each function returns a :class:`~occlupose.sim.skeleton.Motion` for a
:class:`~occlupose.sim.skeleton.BodyDimensions`, with no motion file. Every pose goes through one
forward kinematics (:func:`_forward_kinematics`): pelvis position and heading, then one rotation per
segment relative to its parent (trunk, head, upper arms, forearms, thighs, shanks, feet) and the
body's bone lengths, so every bone keeps exactly the body's length. Angles are designed (trunk
lean, arm swing, head) or solved by two-bone inverse kinematics where a point must be reached
(planted feet, a hand on a target); both give rotations that the same kinematics consumes.

Frames (see :mod:`~occlupose.sim.skeleton`): metres, z up; at frame 0 the pelvis is above the origin,
the person faces +x and their left is +y; the floor is z = 0. A planted foot has its ankle at
``body.ankle_height_m`` and its toe point at :data:`TOE_HEIGHT_M` (the sole radius below the toe).

**Seat convention** (:func:`sit_down`, :func:`sit_still`, :func:`stand_up`): the motion frame's
origin is on the floor directly under the *seated* pelvis (mid hip joint centres), x pointing out
of the seat. The seat surface is horizontal at ``z = seat_height_m`` with its front edge at
``x = SEAT_FRONT_X_M`` (+0.20 m) and extends backwards under the pelvis; a backrest belongs at
``x <= -0.15 m`` (the back of the pelvis). Seated, the hip joint centres are
:data:`SEAT_TO_HIP_M` (0.08 m, buttock and thigh) above the seat, the thighs about horizontal, the
shanks tilted 10 deg back from vertical and the feet flat on the floor in front of the seat, at
``seated_ankle_x_m(body, seat_height_m)`` (0.35 m for a 1.75 m person on a 0.45 m seat). Standing
in front of the seat, the pelvis is above those feet, so :func:`sit_down` starts (and
:func:`stand_up` ends) with the pelvis at ``(seated_ankle_x_m, 0)``: the one exception to "pelvis
above the origin at frame 0". :data:`SEAT_ORIGIN_OFFSET_M` is where the furniture's seat point
(the seated pelvis) lies in this frame: ``(0, 0)``.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass, replace

import numpy as np
from scipy import interpolate, ndimage

from .skeleton import SIM_INDEX, SIM_JOINTS, BodyDimensions, Motion

__all__ = [
    "GaitParameters", "WALK", "JOG", "TURN", "SEAT_TO_HIP_M", "SEAT_FRONT_X_M", "SEAT_ORIGIN_OFFSET_M",
    "TOE_HEIGHT_M", "seated_ankle_x_m", "walk", "jog", "turn", "sit_down", "stand_up", "sit_still",
    "reach", "bend", "idle", "PROCEDURAL_MOTIONS", "PLACEMENT_PARAMS", "make_procedural",
]

#: Hip joint centres above the seat surface when seated (buttock and thigh thickness), metres.
SEAT_TO_HIP_M = 0.08
#: The seat's front edge in the sitting motions' frame (x, metres); the seat extends to -x.
SEAT_FRONT_X_M = 0.20
#: Where the furniture's seat point (the seated pelvis) lies in the sitting motions' frame, (x, y) m.
SEAT_ORIGIN_OFFSET_M = (0.0, 0.0)
#: Height of a planted toe point above the floor (the sole's radius there), metres.
TOE_HEIGHT_M = 0.02
#: Knee slack of the standing pose: hip-to-ankle distance over the leg length (knees ~6 deg bent).
_STAND_EXTENSION = 0.998
_SHANK_TILT_SEATED = np.radians(10.0)
_SETTLE_S = 0.35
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


# ----------------------------------------------------------------------------------- gait
@dataclass(frozen=True)
class GaitParameters:
    """A gait. Step length is ``step_length_per_height * height * sqrt(speed / reference_speed)``;
    the cadence follows from the speed. Angles in degrees, lengths in metres unless per height."""

    step_length_per_height: float = 0.38  # 0.665 m at 1.75 m and 1.2 m/s: 1.8 steps/s
    reference_speed_m_s: float = 1.2
    duty_factor: float = 0.61  # stance share of a stride (< 0.5: flight phases)
    pelvis_over_foot: float = 0.3  # share of the stance at which the pelvis passes the ankle
    heel_rocker: float = 0.12  # share of the stance rolling onto the flat foot
    heel_off: float = 0.55  # share of the stance at which the heel lifts
    heel_strike_deg: float = 12.0  # toes up at heel strike
    toe_off_deg: float = 55.0  # heel up at toe off
    landing_velocity_m_s: tuple = (0.4, 0.2)  # ankle's (forward, down) velocity at contact
    swing_knee_deg: tuple = ((0.0, 40.0), (0.3, 62.0), (0.6, 35.0), (0.9, 8.0), (1.0, 5.0))  # (share of swing, deg)
    pelvis_drop_per_height: float = 0.012  # mean pelvis lowering below standing
    bob_m: float = 0.015  # pelvis height oscillation, + = highest at mid-stance
    sway_m: float = 0.02  # pelvis lateral shift towards the stance foot
    pelvis_rotation_deg: float = 4.0
    pelvis_list_deg: float = 3.0
    trunk_lean_deg: float = 3.0
    arm_swing_deg: float = 20.0
    arm_forward_deg: float = 3.0
    elbow_deg: float = 15.0
    elbow_swing_deg: float = 12.0
    acceleration_m_s2: float = 0.7
    turn_rate_rad_s: float = 1.6  # speed on curves <= turn_rate * radius
    max_extension: float = 0.996  # hip-to-ankle distance over leg length


WALK = GaitParameters()
JOG = GaitParameters(
    step_length_per_height=0.55, reference_speed_m_s=2.5, duty_factor=0.38, pelvis_over_foot=0.33, heel_rocker=0.1,
    heel_off=0.45, heel_strike_deg=6.0, toe_off_deg=60.0, landing_velocity_m_s=(1.0, 0.8),
    swing_knee_deg=((0.0, 40.0), (0.35, 100.0), (0.7, 55.0), (0.92, 25.0), (1.0, 20.0)), pelvis_drop_per_height=0.03,
    bob_m=-0.025, sway_m=0.01, pelvis_rotation_deg=6.0, trunk_lean_deg=8.0, arm_swing_deg=30.0, arm_forward_deg=8.0,
    elbow_deg=80.0, elbow_swing_deg=15.0, acceleration_m_s2=1.6, turn_rate_rad_s=2.0, max_extension=0.98)
TURN = replace(WALK, duty_factor=0.65, pelvis_drop_per_height=0.006, bob_m=0.003, sway_m=0.012,
               pelvis_rotation_deg=0.0, pelvis_list_deg=1.5, trunk_lean_deg=2.0, arm_swing_deg=4.0, elbow_swing_deg=4.0)


def _varied(gait: GaitParameters, rng: np.random.Generator) -> GaitParameters:
    """Per-person variation of a gait, drawn from ``rng``."""
    f = rng.uniform(0.85, 1.15, size=5)
    return replace(gait, step_length_per_height=gait.step_length_per_height * (1.0 + 0.3 * (f[0] - 1.0)),
                   arm_swing_deg=gait.arm_swing_deg * f[1], sway_m=gait.sway_m * f[2], elbow_deg=gait.elbow_deg * f[3],
                   trunk_lean_deg=gait.trunk_lean_deg + 6.0 * (f[4] - 1.0))


class _Timeline:
    """The pelvis's base path: position ``(x, y)`` and heading (rad) at any time, held outside
    ``[0, t_stop]``; tabulated on a fine grid."""

    def __init__(self, t_s, xy_m, heading):
        self.t_s, self.xy_m, self.heading = np.asarray(t_s, float), np.asarray(xy_m, float), np.asarray(heading, float)

    @property
    def t_stop(self) -> float:
        return float(self.t_s[-1])

    def at(self, t_s):
        t = np.clip(np.atleast_1d(np.asarray(t_s, dtype=float)), 0.0, self.t_stop)
        xy = np.stack([np.interp(t, self.t_s, self.xy_m[:, 0]), np.interp(t, self.t_s, self.xy_m[:, 1])], axis=-1)
        return xy, np.interp(t, self.t_s, self.heading)


@dataclass(frozen=True)
class _Foothold:
    xy: tuple[float, float]  # ankle above it while the foot is flat
    yaw: float
    t_land: float  # -inf: planted from the start
    t_lift: float  # +inf: planted to the end
    pitch_land: float  # rad, toes up at heel strike
    pitch_lift: float  # rad, heel up at toe off
    stride_ratio: float  # length of the stride to the next foothold over a full stride, <= 1


def _stance_pose(geo, fh: _Foothold, t, rocker_s, heel_off_s):
    """Ankle ``(n, 3)``, yaw and pitch ``(n,)`` of a planted foot: rolling about the heel after heel
    strike, flat, then rolling about the toe before toe off."""
    t = np.asarray(t, dtype=float)
    pitch = np.zeros_like(t)
    u_land = (t - fh.t_land) / rocker_s
    rocking = u_land < 1.0
    pitch[rocking] = -fh.pitch_land * (1.0 - _smooth(u_land[rocking]))
    u_lift = (t - (fh.t_lift - heel_off_s)) / heel_off_s
    rolling = u_lift > 0.0
    pitch[rolling] = fh.pitch_lift * np.clip(u_lift[rolling], 0.0, 1.0) ** 2
    flat = np.array([fh.xy[0], fh.xy[1], geo.ankle_height])
    yaw_r = _rot(2, fh.yaw)
    foot = yaw_r @ _rot(1, pitch)
    ankle = np.tile(flat, (len(t), 1))
    for mask, offset in ((rocking, geo.heel_offset), (rolling, geo.toe_offset)):
        pivot = flat + yaw_r @ offset
        ankle[mask] = pivot - _apply(foot[mask], offset)
    return ankle, np.full_like(t, fh.yaw), pitch


def _hermite(p0, m0, p1, m1, u):
    u = np.asarray(u, dtype=float)[:, None]
    h00, h10, h01, h11 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u, -2 * u**3 + 3 * u**2, u**3 - u**2
    return h00 * p0 + h10 * m0 + h01 * p1 + h11 * m1


def _swing_pose(geo, gait, a: _Foothold, b: _Foothold, t, hip, rocker_s, heel_off_s):
    """Swing from foothold ``a`` (lift) to ``b`` (land), ``hip (n, 3)`` the swing side's hip.

    The ankle's horizontal path, yaw and pitch are cubic Hermites matching both stance poses and
    velocities (the foot levels out by mid-swing); its height follows the gait's knee flexion curve
    in mid-swing, blended into the Hermite at both ends; toe and heel are kept above the floor."""
    eps, duration = 1e-4, b.t_land - a.t_lift

    def state(fh, t0, dt):
        ankle, yaw, pitch = _stance_pose(geo, fh, [t0, t0 + dt], rocker_s, heel_off_s)
        x = np.column_stack([ankle, yaw, pitch])
        return x[0], (x[1] - x[0]) / dt

    x0, v0 = state(a, a.t_lift, -eps)
    x1, v1 = state(b, b.t_land, eps)
    x1[3] = x0[3] + (x1[3] - x0[3] + np.pi) % (2 * np.pi) - np.pi
    forward, down = gait.landing_velocity_m_s
    v1[:3] += a.stride_ratio * np.array([forward * np.cos(x1[3]), forward * np.sin(x1[3]), -down])  # impact
    u = (np.asarray(t, dtype=float) - a.t_lift) / duration
    x = _hermite(x0, v0 * duration, x1, v1 * duration, u)
    level, first = -0.5 * b.pitch_land, u < 0.5
    x[first, 4] = _hermite(x0[4], v0[4] * duration * 0.5, level, 0.0, u[first] / 0.5)[:, 0]
    x[~first, 4] = _hermite(level, 0.0, x1[4], v1[4] * duration * 0.5, (u[~first] - 0.5) / 0.5)[:, 0]
    knots = np.array(gait.swing_knee_deg)
    knee = np.radians(interpolate.PchipInterpolator(knots[:, 0], knots[:, 1])(u) * (0.55 + 0.45 * a.stride_ratio))
    reach = np.sqrt(geo.thigh**2 + geo.shank**2 + 2.0 * geo.thigh * geo.shank * np.cos(knee))
    horizontal2 = np.sum((x[:, :2] - hip[:, :2]) ** 2, axis=1)
    wanted_z = hip[:, 2] - np.sqrt(np.maximum(reach**2 - horizontal2, 0.0))
    blend = _smooth(u / 0.25) * (1.0 - _smooth((u - 0.7) / 0.3))
    x[:, 2] += blend * (wanted_z - x[:, 2])
    rotation = _rot(1, x[:, 4])
    clearance = 4.0 * u * (1.0 - u)
    toe_z = x[:, 2] + _apply(rotation, geo.toe_offset)[:, 2]
    heel_z = x[:, 2] + _apply(rotation, geo.heel_offset)[:, 2]
    x[:, 2] += np.maximum.reduce([np.zeros_like(u), TOE_HEIGHT_M + 0.02 * clearance - toe_z, 0.01 * clearance - heel_z])
    return x[:, :3], x[:, 3], x[:, 4]


def _foot_track(geo, gait, holds: list, t, rocker_s, heel_off_s, hip=None):
    """Ankle ``(F, 3)``, foot rotation ``(F, 3, 3)`` and stance mask ``(F,)`` of one foot over its
    footholds; without ``hip (F, 3)``, swing frames are left NaN."""
    ankle, yaw, pitch = np.full((len(t), 3), np.nan), np.zeros(len(t)), np.zeros(len(t))
    planted = np.zeros(len(t), bool)
    for i, fh in enumerate(holds):
        on = (t >= fh.t_land) & (t <= fh.t_lift)
        planted |= on
        ankle[on], yaw[on], pitch[on] = _stance_pose(geo, fh, t[on], rocker_s, heel_off_s)
        if i + 1 < len(holds) and hip is not None:
            air = (t > fh.t_lift) & (t < holds[i + 1].t_land)
            ankle[air], yaw[air], pitch[air] = _swing_pose(geo, gait, fh, holds[i + 1], t[air], hip[air], rocker_s, heel_off_s)
    return ankle, _foot_world(yaw, pitch), planted


def _plan_steps(geo, gait, timeline: _Timeline, step_s, stride_m, first_side):
    """Footholds per side (+1 left, -1 right): feet side by side at the start, a step every
    ``step_s`` placed under the pelvis path, two closing steps side by side at the end."""
    stance, swing = 2.0 * step_s * gait.duty_factor, 2.0 * step_s * (1.0 - gait.duty_factor)
    xy0, h0 = timeline.at(0.0)
    steps = {s: [(-np.inf, xy0[0], h0[0])] for s in (1.0, -1.0)}
    t1, closing, k = 0.15 + (1.0 - gait.heel_off) * stance + swing, 0, 0
    while closing < 2:
        side = first_side if k % 2 == 0 else -first_side
        t_land = t1 + k * step_s
        t_ref = t_land + gait.pelvis_over_foot * stance
        closing += t_ref >= timeline.t_stop
        xy, h = timeline.at(t_ref)
        steps[side].append((t_land, xy[0], h[0]))
        k += 1
    holds = {}
    for side, seq in steps.items():
        points = [xy + side * geo.stance_half * np.array([-np.sin(h), np.cos(h)]) for _, xy, h in seq]
        ratio = [min(1.0, float(np.linalg.norm(points[i + 1] - points[i])) / stride_m) for i in range(len(seq) - 1)] + [0.0]
        holds[side] = [
            _Foothold((float(p[0]), float(p[1])), float(h), t_land, seq[i + 1][0] - swing if i + 1 < len(seq) else np.inf,
                      np.radians(gait.heel_strike_deg) * (ratio[i - 1] if i else 0.0), np.radians(gait.toe_off_deg) * ratio[i],
                      ratio[i])
            for i, ((t_land, _, h), p) in enumerate(zip(seq, points))]
    return holds, steps[first_side][1][0], max(seq[-1][0] for seq in steps.values())


def _gait_motion(name, geo, gait, timeline, step_s, stride_m, first_side, fps, min_duration_s=0.0) -> Motion:
    """Walk, jog or step in place along ``timeline``: footholds, feet, pelvis, legs by IK, arms."""
    stance = 2.0 * step_s * gait.duty_factor
    rocker_s, heel_off_s = gait.heel_rocker * stance, (1.0 - gait.heel_off) * stance
    holds, t_first, t_last = _plan_steps(geo, gait, timeline, step_s, stride_m, first_side)
    t = np.arange(int(np.ceil(max(t_last + _SETTLE_S, min_duration_s) * fps - 1e-9)) + 1) / fps
    # gait phase: 0 when the pelvis passes the left ankle, pi the right; envelope: 0 standing, 1 in gait
    theta = np.pi * (t - t_first - (0.0 if first_side > 0 else step_s) - gait.pelvis_over_foot * stance) / step_s
    env = np.minimum(_smooth(t / (t_first + 0.5 * step_s)),
                     1.0 - _smooth((t - (t_last - 1.5 * step_s)) / (1.5 * step_s + 0.5 * _SETTLE_S)))
    swing_phase = np.cos(theta + 2.0 * np.pi * gait.pelvis_over_foot * gait.duty_factor)  # -1: left leg forward
    xy, heading = timeline.at(t)
    xy = xy + (env * gait.sway_m * np.cos(theta))[:, None] * np.column_stack([-np.sin(heading), np.cos(heading)])
    yaw = heading - env * np.radians(gait.pelvis_rotation_deg) * swing_phase
    roll = env * np.radians(gait.pelvis_list_deg) * np.cos(theta)
    z = geo.standing_pelvis_z - env * (gait.pelvis_drop_per_height * geo.height - gait.bob_m * np.cos(2 * theta))
    extension = env * gait.max_extension + (1.0 - env) * (_STAND_EXTENSION + 5e-4)
    root = _rot(2, yaw) @ _rot(0, roll)
    ankles = {side: _foot_track(geo, gait, holds[s], t, rocker_s, heel_off_s)[0] for side, s in _SIDES}
    for _ in range(2):  # planted feet first, then the swinging ones too
        z = _feasible_pelvis_z(geo, xy, yaw, roll, z, ankles, extension, fps)
        pelvis = np.column_stack([xy, z])
        feet = {side: _foot_track(geo, gait, holds[s], t, rocker_s, heel_off_s, pelvis + _apply(root, [0.0, s * geo.hip_half, 0.0]))
                for side, s in _SIDES}
        ankles = {side: f[0] for side, f in feet.items()}
    trunk, head, arms = _gait_upper_body(geo, gait, env, swing_phase, np.degrees(yaw - heading))
    knees = {side: _forward_knees(heading) + _forward_knees(np.arctan2(f[1][:, 1, 0], f[1][:, 0, 0])) for side, f in feet.items()}
    legs = lambda root: _legs_local(geo, pelvis, root, ankles, {k: f[1] for k, f in feet.items()}, knees)
    return _motion(name, geo, fps, pelvis, yaw, roll, trunk, head, arms, legs)


def _gait_upper_body(geo, gait, env, swing_phase, pelvis_rotation_deg):
    """Trunk, head and arm rotations of a gait: forward lean, thorax counter-rotating the pelvis,
    head facing the heading, arms swinging opposite to the legs with the elbows bending forward."""
    twist = -1.5 * pelvis_rotation_deg
    lean = env * gait.trunk_lean_deg
    arms = {}
    for side, s in _SIDES:
        forward = -s * swing_phase  # +1: this arm forward, the other side's leg forward
        flex = env * (gait.arm_forward_deg + gait.arm_swing_deg * forward)
        elbow = 12.0 + env * (gait.elbow_deg - 12.0 + gait.elbow_swing_deg * (0.5 + 0.5 * forward))
        arms[f"{side}_upper_arm"], arms[f"{side}_forearm"] = _arm_local(flex, _rest_abduction(geo), elbow, s)
    return _trunk_local(lean, twist), _head_local(-twist - pelvis_rotation_deg, -lean), arms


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


def _check_path(path_m) -> np.ndarray:
    try:
        points = np.asarray(path_m, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"Expected path_m to be a list of (x, y) waypoints in metres, got {path_m!r}") from None
    if points.ndim != 2 or points.shape[1] != 2 or len(points) < 2:
        raise ValueError(f"Expected path_m with shape (n >= 2, 2) (x, y waypoints), got shape {points.shape}")
    if not np.isfinite(points).all():
        raise ValueError("Expected finite waypoints in path_m, got NaN or infinity")
    if np.abs(points[0]).max() > 1e-9:
        raise ValueError(f"Expected path_m to start at (0, 0), the motion frame's origin, got {tuple(points[0].tolist())}")
    lengths = np.linalg.norm(np.diff(points, axis=0), axis=1)
    if lengths.min() < 0.05:
        i = int(np.argmin(lengths))
        raise ValueError(f"Expected consecutive waypoints at least 0.05 m apart, "
                         f"got {lengths[i]:.3f} m between waypoints {i} and {i + 1}")
    return points


def _path_timeline(points, speed, gait: GaitParameters, ds=0.01, max_radius=0.5, align_s=1.0) -> _Timeline:
    """Pelvis base path along waypoints: corners rounded (radius <= ``max_radius``), speed limited by
    the gait's acceleration and turn rate, starting and ending at rest, facing +x at the start
    (turning on the spot first when the path leaves more than 45 deg away from +x)."""
    seg = np.diff(points, axis=0)
    lengths = np.linalg.norm(seg, axis=1)
    directions = seg / lengths[:, None]
    a, b = directions[:-1], directions[1:]
    turns = np.arctan2(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0], np.sum(a * b, axis=1))
    if len(turns) and np.abs(turns).max() > np.radians(175.0):
        i = int(np.argmax(np.abs(turns)))
        raise ValueError(f"Expected turns of at most 175 deg at waypoints, got {np.degrees(abs(turns[i])):.1f} deg "
                         f"at waypoint {i + 1}; add a waypoint to the side")
    tangent = np.zeros(len(points))  # fillet tangent length at each waypoint
    radius = np.full(len(points), np.inf)
    for i, turn in enumerate(turns, start=1):
        if abs(turn) > 1e-9:
            tan_half = np.tan(abs(turn) / 2.0)
            tangent[i] = min(max_radius * tan_half, 0.5 * min(lengths[i - 1], lengths[i]))
            radius[i] = tangent[i] / tan_half
    heading0 = np.arctan2(directions[0, 1], directions[0, 0])
    headings = heading0 + np.concatenate([[0.0], np.cumsum(turns)])
    pieces = []  # (length, start point, start heading, signed curvature)
    for i in range(len(seg)):
        start = points[i] + directions[i] * tangent[i]
        pieces.append((lengths[i] - tangent[i] - tangent[i + 1], start, headings[i], 0.0))
        if i + 1 < len(seg) and tangent[i + 1] > 0:
            arc_start = points[i + 1] - directions[i] * tangent[i + 1]
            pieces.append((radius[i + 1] * abs(turns[i]), arc_start, headings[i], np.sign(turns[i]) / radius[i + 1]))
    total = sum(p[0] for p in pieces)
    s = np.linspace(0.0, total, max(int(np.ceil(total / ds)), 2) + 1)
    xy, heading, curvature = np.zeros((len(s), 2)), np.zeros(len(s)), np.zeros(len(s))
    offset = 0.0
    for k, (length, start, h0, kappa) in enumerate(pieces):
        on = (s >= offset) & ((s <= offset + length) if k + 1 < len(pieces) else np.ones(len(s), bool))
        sigma = s[on] - offset
        heading[on], curvature[on] = h0 + kappa * sigma, abs(kappa)
        if kappa == 0.0:
            xy[on] = start + sigma[:, None] * np.array([np.cos(h0), np.sin(h0)])
        else:
            r = 1.0 / kappa  # signed
            centre = start + r * np.array([-np.sin(h0), np.cos(h0)])
            xy[on] = centre + r * np.column_stack([np.sin(heading[on]), -np.cos(heading[on])])
        offset += length
    v = np.minimum(speed, gait.turn_rate_rad_s / np.maximum(curvature, 1e-9))
    v[0] = v[-1] = 0.0
    step = np.diff(s)
    for i in range(1, len(s)):
        v[i] = min(v[i], np.sqrt(v[i - 1] ** 2 + 2.0 * gait.acceleration_m_s2 * step[i - 1]))
    for i in range(len(s) - 2, -1, -1):
        v[i] = min(v[i], np.sqrt(v[i + 1] ** 2 + 2.0 * gait.acceleration_m_s2 * step[i]))
    t = np.concatenate([[0.0], np.cumsum(2.0 * step / (v[1:] + v[:-1]))])
    if abs(heading0) <= np.radians(45.0):  # turn towards the path while walking off
        return _Timeline(t, xy, heading - heading0 * (1.0 - _smooth(t / min(align_s, t[-1]))))
    turning = np.linspace(0.0, abs(heading0) / 1.2, 50)  # first turn on the spot at 1.2 rad/s on average
    return _Timeline(np.concatenate([turning, turning[-1] + 1e-3 + t]), np.concatenate([np.zeros((50, 2)), xy]),
                     np.concatenate([heading0 * _smooth(turning / turning[-1]), heading]))


def _walk_like(name, body, path_m, speed_m_s, fps, rng, gait, speed_range) -> Motion:
    geo = _Geometry.of(body)
    _check_rng(rng)
    speed = _check_range("speed_m_s", speed_m_s, *speed_range, " m/s")
    fps = _check_range("fps", fps, 1.0, 1000.0)
    timeline = _path_timeline(_check_path(path_m), speed, gait)
    gait = _varied(gait, rng)
    step_m = gait.step_length_per_height * geo.height * np.sqrt(speed / gait.reference_speed_m_s)
    return _gait_motion(name, geo, gait, timeline, step_m / speed, 2.0 * step_m, 1.0, fps)


def walk(body: BodyDimensions, path_m, speed_m_s: float = 1.2, fps: float = 30.0, *, rng: np.random.Generator) -> Motion:
    """Walk along waypoints, starting and ending standing.

    path_m : list of (x, y) waypoints in the motion frame, metres, starting at (0, 0). The pelvis
    follows the polyline with corners rounded (radius up to 0.5 m), slowing down in tight turns;
    the person faces along the path (at frame 0 they face +x: they turn towards a first segment
    within 45 deg of +x while walking off, and on the spot first when it leaves further sideways).
    speed_m_s : cruise speed (0.3 to 2.0 m/s); steps of ``0.38 * height * sqrt(speed / 1.2)``
    (0.67 m, 1.8 steps/s at 1.75 m and 1.2 m/s), accelerating at 0.7 m/s^2 from and to rest.
    The motion lasts as long as the path takes, plus about 0.5 s to close the feet.
    """
    return _walk_like("walk", body, path_m, speed_m_s, fps, rng, WALK, (0.3, 2.0))


def jog(body: BodyDimensions, path_m, speed_m_s: float = 2.5, fps: float = 30.0, *, rng: np.random.Generator) -> Motion:
    """Jog along waypoints (as :func:`walk`): speed 1.8 to 4.0 m/s, steps of
    ``0.55 * height * sqrt(speed / 2.5)`` (0.96 m, 2.6 steps/s at 1.75 m), a stance of 38 % of the
    stride (short flight phases), more knee and elbow flexion and a forward lean."""
    return _walk_like("jog", body, path_m, speed_m_s, fps, rng, JOG, (1.8, 4.0))


def turn(body: BodyDimensions, angle_deg: float, duration_s: float | None = None, fps: float = 30.0, *,
         rng: np.random.Generator) -> Motion:
    """Turn on the spot by ``angle_deg`` (positive = to the left, counter-clockwise; at most 360),
    stepping at 2 steps/s, the pelvis staying above the origin. The motion lasts exactly
    ``duration_s`` (default ``1.6 + |angle| / 70`` s: 2.9 s for 90 deg); the turn itself may not be
    faster than 90 deg/s on average."""
    geo = _Geometry.of(body)
    _check_rng(rng)
    angle = np.radians(_check_range("angle_deg", angle_deg, -360.0, 360.0, " deg"))
    fps = _check_range("fps", fps, 1.0, 1000.0)
    step_s, gait = 0.5, _varied(TURN, rng)
    closing = 2.0 * step_s - gait.pelvis_over_foot * 2.0 * step_s * gait.duty_factor + _SETTLE_S + 0.05
    minimum = 0.25 + closing + abs(np.degrees(angle)) / 90.0
    if duration_s is None:
        duration_s = 1.6 + abs(np.degrees(angle)) / 70.0
    duration = _check_range("duration_s", duration_s, minimum, 60.0, f" s (to turn by {np.degrees(angle):.0f} deg)")
    t_turn = duration - closing
    t = np.linspace(0.0, t_turn, 200)
    timeline = _Timeline(t, np.zeros((len(t), 2)), angle * _smooth(t / t_turn))
    motion = _gait_motion("turn", geo, gait, timeline, step_s, 1.0, 1.0 if angle >= 0 else -1.0, fps, duration)
    return Motion("turn", fps, motion.positions_m[: _n_frames(duration, fps)])


# ----------------------------------------------------------------------------------- sitting
_SEATED_ARMS = (20.0, 42.0, -14.0)  # shoulder flexion, elbow flexion, abduction less the standing one (deg)
_SEATED_LEAN_DEG = -4.0


def _seated_legs(geo: _Geometry, seat_height_m) -> tuple[float, float]:
    """Seated hip height and ankle x (metres): thighs from the hips to knees above shanks tilted
    10 deg back, the feet flat on the floor."""
    seat = _check_range("seat_height_m", seat_height_m, 0.2, 0.75, " m")
    hip_z = seat + SEAT_TO_HIP_M
    knee_z = geo.ankle_height + geo.shank * np.cos(_SHANK_TILT_SEATED)
    low, high = max(0.2, knee_z - SEAT_TO_HIP_M - 0.6 * geo.thigh), min(0.75, knee_z - SEAT_TO_HIP_M + 0.6 * geo.thigh)
    if not low <= seat <= high:
        raise ValueError(f"Expected seat_height_m between {low:.2f} and {high:.2f} m for a {geo.height:.2f} m person "
                         f"(thighs within 37 deg of horizontal), got {seat}")
    knee_x = np.sqrt(geo.thigh**2 - (knee_z - hip_z) ** 2)
    return hip_z, float(knee_x - geo.shank * np.sin(_SHANK_TILT_SEATED))


def seated_ankle_x_m(body: BodyDimensions, seat_height_m: float) -> float:
    """Where the feet stand when seated (ankle x in the sitting motions' frame, metres); standing
    in front of the seat, the pelvis is above them (the start of :func:`sit_down`)."""
    return _seated_legs(_Geometry.of(body), seat_height_m)[1]


def _sitting_motion(name, geo, fps, pelvis, lean, head_yaw, head_pitch, flex, elbow, seated, ankle_x) -> Motion:
    """Motion with planted feet at ``ankle_x``: pelvis ``(F, 3)``, trunk and arm angles ``(F,)`` deg,
    ``seated (F,)`` from 0 (standing arms) to 1 (hands on the thighs)."""
    n = len(pelvis)
    ankles, feet = _flat_feet(geo, n, ankle_x)
    arms = {}
    abduction = _rest_abduction(geo) + _SEATED_ARMS[2] * seated
    for side, s in _SIDES:
        arms[f"{side}_upper_arm"], arms[f"{side}_forearm"] = _arm_local(flex[side], abduction, elbow[side], s)
    zero = np.zeros(n)
    knees = _forward_knees(zero)
    legs = lambda root: _legs_local(geo, pelvis, root, ankles, feet, knees)
    return _motion(name, geo, fps, pelvis, zero, zero, _trunk_local(lean), _head_local(head_yaw, head_pitch), arms, legs)


def sit_down(body: BodyDimensions, seat_height_m: float = 0.45, duration_s: float = 2.0, fps: float = 30.0, *,
             rng: np.random.Generator) -> Motion:
    """Sit down on a seat behind the person (see the module's seat convention).

    Starts standing in front of the seat, the pelvis above the feet at
    ``(seated_ankle_x_m(body, seat_height_m), 0)``, facing +x; the feet stay planted while the
    hips move back and down onto the seat (hip joint centres ``seat_height_m + 0.08`` m above the
    floor, above the origin), the trunk leaning forward about 30 deg mid-way, hands coming to rest on
    the thighs. ``duration_s`` between 1 and 10 s."""
    geo = _Geometry.of(body)
    _check_rng(rng)
    hip_z, ankle_x = _seated_legs(geo, seat_height_m)
    duration = _check_range("duration_s", duration_s, 1.0, 10.0, " s")
    fps = _check_range("fps", fps, 1.0, 1000.0)
    peak_lean, delay = 30.0 + rng.uniform(-4.0, 4.0), rng.uniform(0.0, 0.05)
    u = np.arange(_n_frames(duration, fps)) / fps / duration
    z = geo.standing_pelvis_z + (hip_z - geo.standing_pelvis_z) * _smooth((u - 0.1 - delay) / (0.85 - delay))
    x = ankle_x * (1.0 - _smooth((u - 0.05) / 0.8))
    pelvis = np.column_stack([x, np.zeros_like(u), z])
    ankles, _ = _flat_feet(geo, len(u), ankle_x)
    pelvis[:, 2] = _feasible_pelvis_z(geo, pelvis[:, :2], 0.0 * u, 0.0 * u, z, ankles, np.full(len(u), _STAND_EXTENSION + 5e-4), fps)
    bump = np.sin(np.pi * u) ** 2
    lean = _SEATED_LEAN_DEG * _smooth(u) + peak_lean * bump
    flex = _SEATED_ARMS[0] * _smooth(u) + 25.0 * bump
    elbow = 12.0 + (_SEATED_ARMS[1] - 12.0) * _smooth(u)
    arms = {side: flex for side, _ in _SIDES}, {side: elbow for side, _ in _SIDES}
    return _sitting_motion("sit_down", geo, fps, pelvis, lean, 0.0 * u, -0.6 * lean, *arms, _smooth(u), ankle_x)


def stand_up(body: BodyDimensions, seat_height_m: float = 0.45, duration_s: float = 2.0, fps: float = 30.0, *,
             rng: np.random.Generator) -> Motion:
    """Stand up from a seat: :func:`sit_down` played backwards. Starts seated (pelvis above the
    origin), ends standing with the pelvis above the feet at ``(seated_ankle_x_m, 0)``."""
    motion = sit_down(body, seat_height_m, duration_s, fps, rng=rng)
    return Motion("stand_up", motion.fps, motion.positions_m[::-1].copy())


def _wander(rng, t, amplitude, low_hz, high_hz, n=2):
    """A small smooth random signal ``(F,)``: ``n`` sinusoids, zero at t = 0."""
    out = np.zeros_like(t)
    for f, phase, a in zip(rng.uniform(low_hz, high_hz, n), rng.uniform(0, 2 * np.pi, n), amplitude * rng.uniform(0.5, 1.0, n)):
        out += a * (np.sin(2 * np.pi * f * t + phase) - np.sin(phase))
    return out


def sit_still(body: BodyDimensions, seat_height_m: float = 0.45, duration_s: float = 5.0, fps: float = 30.0, *,
              rng: np.random.Generator) -> Motion:
    """Sit nearly still (see the module's seat convention): breathing (trunk +/-0.6 deg at
    0.2-0.3 Hz), slow head motion (yaw up to ~8 deg, pitch ~3 deg), hands on the thighs."""
    geo = _Geometry.of(body)
    _check_rng(rng)
    hip_z, ankle_x = _seated_legs(geo, seat_height_m)
    duration = _check_range("duration_s", duration_s, 0.1, 3600.0, " s")
    fps = _check_range("fps", fps, 1.0, 1000.0)
    t = np.arange(_n_frames(duration, fps)) / fps
    lean = _SEATED_LEAN_DEG + _wander(rng, t, 0.6, 0.2, 0.3, 1)
    head_yaw, head_pitch = _wander(rng, t, 5.0, 0.03, 0.15), _wander(rng, t, 2.0, 0.05, 0.2)
    flex = {side: _SEATED_ARMS[0] + _wander(rng, t, 1.5, 0.05, 0.2) for side, _ in _SIDES}
    elbow = {side: _SEATED_ARMS[1] + _wander(rng, t, 2.0, 0.05, 0.2) for side, _ in _SIDES}
    pelvis = np.column_stack([np.zeros_like(t), np.zeros_like(t), np.full_like(t, hip_z)])
    return _sitting_motion("sit_still", geo, fps, pelvis, lean, head_yaw, head_pitch - 0.6 * lean, flex, elbow, np.ones_like(t), ankle_x)


# ----------------------------------------------------------------------------------- standing
def _standing_pelvis_z(geo, dx):
    """Pelvis height with the feet flat at x = 0 and the pelvis moved by ``dx`` along x."""
    lateral = geo.hip_half - geo.stance_half
    return geo.ankle_height + np.sqrt((_STAND_EXTENSION * geo.leg) ** 2 - lateral**2 - np.asarray(dx) ** 2)


def _reach_posture(geo, targets: dict):
    """Trunk lean, twist (deg), pelvis shift back and drop (m) bringing each shoulder within 0.92
    arm lengths of its target at least cost (least bending, then least knee bending); the closest
    posture when none does."""
    lean = np.radians(np.arange(-10.0, 101.0, 1.0))[:, None]
    d_min = np.sqrt(geo.thigh**2 + geo.shank**2 + 2 * geo.thigh * geo.shank * np.cos(np.radians(125.0)))
    drop = np.linspace(0.0, geo.standing_pelvis_z - geo.ankle_height - d_min, 60)[None, :]
    centre = np.mean(list(targets.values()), axis=0)
    twist = np.clip(0.5 * np.arctan2(centre[1], centre[0]), -np.radians(35.0), np.radians(35.0))
    dx = -0.09 * geo.height * np.sin(np.maximum(lean, 0.0))
    drop = np.maximum(drop, geo.standing_pelvis_z - _standing_pelvis_z(geo, dx))
    pelvis_z = geo.standing_pelvis_z - drop
    neck = [dx + geo.spine * np.cos(twist) * np.sin(lean), geo.spine * np.sin(twist) * np.sin(lean), pelvis_z + geo.spine * np.cos(lean)]
    worst = np.zeros(np.broadcast(lean, drop).shape)
    cramped = np.zeros_like(worst)
    for side, target in targets.items():
        s = 1.0 if side == "left" else -1.0
        shoulder = [neck[0] - s * geo.shoulder_half * np.sin(twist), neck[1] + s * geo.shoulder_half * np.cos(twist), neck[2]]
        dist = np.sqrt(sum((target[i] - shoulder[i]) ** 2 for i in range(3)))
        worst = np.maximum(worst, dist)
        cramped += np.maximum(0.35 * geo.arm - dist, 0.0) ** 2
    scale = geo.height / 1.75
    cost = (np.degrees(lean) / 45.0) ** 2 + (drop / (0.2 * scale)) ** 2 + cramped / 0.01
    reachable = worst <= 0.92 * geo.arm
    cost = np.where(reachable, cost, np.inf) if reachable.any() else worst + 0.01 * geo.arm * cost
    i, j = np.unravel_index(np.argmin(cost), cost.shape)
    return float(np.degrees(lean[i, 0])), float(np.degrees(twist)), float(np.broadcast_to(dx, cost.shape)[i, j]), float(drop[i, j])


def _reach_motion(name, geo, targets: dict, duration, fps, rng) -> Motion:
    """Standing; reach each hand in ``targets`` ({side: (3,)}) over 40 % of the time, hold 20 %,
    return; the trunk bends, twists and the knees bend as :func:`_reach_posture` finds, the posture
    leading the hand on the way out and following it on the way back."""
    lean_deg, twist_deg, dx, drop = _reach_posture(geo, targets)
    t = np.arange(_n_frames(duration, fps)) / fps
    out_s, back_s = (0.4 + rng.uniform(-0.03, 0.03)) * duration, 0.6 * duration
    hand = _smooth(t / out_s) * (1.0 - _smooth((t - back_s) / (0.4 * duration)))
    go = _smooth(t / (0.8 * out_s)) * (1.0 - _smooth((t - back_s - 0.08 * duration) / (0.32 * duration)))
    n, zero = len(t), np.zeros(len(t))
    lean, twist = go * lean_deg, go * twist_deg
    pelvis = np.column_stack([go * dx, zero, zero])
    pelvis[:, 2] = np.minimum(geo.standing_pelvis_z - go * drop, _standing_pelvis_z(geo, pelvis[:, 0]))
    ankles, feet = _flat_feet(geo, n)
    trunk = _trunk_local(lean, twist)  # also the trunk's world rotation: the root is the identity
    arms = {}
    for side, s in _SIDES:  # arms hang roughly vertically as the trunk bends
        arms[f"{side}_upper_arm"], arms[f"{side}_forearm"] = _arm_local(0.9 * np.maximum(lean, 0.0), _rest_abduction(geo), 12.0 + zero, s)
    legs = lambda root: _legs_local(geo, pelvis, root, ankles, feet, _forward_knees(zero))
    head = _head_local(0.3 * twist, -0.5 * lean)
    rest = _motion(name, geo, fps, pelvis, zero, zero, trunk, head, arms, legs).positions_m
    for side, target in targets.items():
        shoulder = rest[:, SIM_INDEX[f"{side}_shoulder"]]
        goal = (1.0 - hand)[:, None] * rest[:, SIM_INDEX[f"{side}_hand"]] + hand[:, None] * np.asarray(target)
        goal = shoulder + _soft_reach(goal - shoulder, geo.arm)
        arms[f"{side}_upper_arm"], arms[f"{side}_forearm"] = _arm_ik_local(geo, shoulder, trunk, goal, 1.0 if side == "left" else -1.0)
    return _motion(name, geo, fps, pelvis, zero, zero, trunk, head, arms, legs)


def _soft_reach(v: np.ndarray, arm: float) -> np.ndarray:
    """Shoulder-to-goal vectors ``(F, 3)`` with lengths beyond 0.95 arm lengths softly limited to
    0.985: the elbow never snaps straight."""
    d = np.linalg.norm(v, axis=1, keepdims=True)
    knee, room = 0.95 * arm, 0.035 * arm
    limited = np.where(d > knee, knee + room * np.tanh((d - knee) / room), d)
    return v * limited / np.maximum(d, 1e-12)


def _check_point(name, value) -> np.ndarray:
    try:
        p = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"Expected {name} to be (x, y, z) in metres, got {value!r}") from None
    if p.shape != (3,) or not np.isfinite(p).all():
        raise ValueError(f"Expected {name} to be 3 finite numbers (x, y, z) in metres, got {value!r}")
    return p


def reach(body: BodyDimensions, target_m, hand: str = "right", duration_s: float = 3.0, fps: float = 30.0, *,
          rng: np.random.Generator) -> Motion:
    """Standing with the feet planted, reach the wrist (``hand``: ``"left"``, ``"right"`` or
    ``"both"``, the wrists then 6 cm either side) to ``target_m`` (x, y, z in the motion frame, metres: z 0 to 2.5, within 1.5 m
    horizontally), hold, return. The trunk leans forward and twists towards the target and the
    knees bend for low or distant targets (picking something from behind furniture); a target out
    of reach is approached as closely as the posture allows. Reach 40 % of ``duration_s``, hold
    20 %, return 40 %."""
    geo = _Geometry.of(body)
    _check_rng(rng)
    target = _check_point("target_m", target_m)
    if not 0.0 <= target[2] <= 2.5 or np.hypot(*target[:2]) > 1.5:
        raise ValueError(f"Expected target_m with z between 0 and 2.5 m and within 1.5 m horizontally, got {tuple(target.tolist())}")
    sides = {"left": ("left",), "right": ("right",), "both": ("left", "right")}
    if hand not in sides:
        raise ValueError(f"Expected hand to be one of {sorted(sides)}, got {hand!r}")
    duration = _check_range("duration_s", duration_s, 1.0, 30.0, " s")
    fps = _check_range("fps", fps, 1.0, 1000.0)
    offset = {"left": 0.06 if hand == "both" else 0.0, "right": -0.06 if hand == "both" else 0.0}  # both: 12 cm apart
    return _reach_motion("reach", geo, {side: target + [0.0, offset[side], 0.0] for side in sides[hand]}, duration, fps, rng)


def bend(body: BodyDimensions, distance_m: float = 0.35, height_m: float = 0.1, duration_s: float = 3.0, fps: float = 30.0, *,
         rng: np.random.Generator) -> Motion:
    """Bend forward and pick something up with both hands from ``height_m`` (wrist height, 0 to
    0.6 m) at ``distance_m`` (0.1 to 0.8 m) in front of the feet, then stand back up (as
    :func:`reach`: down 40 % of ``duration_s``, hold 20 %, up 40 %)."""
    geo = _Geometry.of(body)
    _check_rng(rng)
    x = _check_range("distance_m", distance_m, 0.1, 0.8, " m")
    z = _check_range("height_m", height_m, 0.0, 0.6, " m")
    duration = _check_range("duration_s", duration_s, 1.0, 30.0, " s")
    fps = _check_range("fps", fps, 1.0, 1000.0)
    return _reach_motion("bend", geo, {"left": np.array([x, 0.08, z]), "right": np.array([x, -0.08, z])}, duration, fps, rng)


def idle(body: BodyDimensions, duration_s: float = 5.0, fps: float = 30.0, *, rng: np.random.Generator) -> Motion:
    """Stand with natural sway: pelvis sway of 1-2 cm (lateral, 0.2-0.3 Hz; smaller front-back),
    small trunk, arm and head motion (head yaw up to ~8 deg)."""
    geo = _Geometry.of(body)
    _check_rng(rng)
    duration = _check_range("duration_s", duration_s, 0.1, 3600.0, " s")
    fps = _check_range("fps", fps, 1.0, 1000.0)
    t = np.arange(_n_frames(duration, fps)) / fps
    n = len(t)
    x, y = _wander(rng, t, 0.004, 0.1, 0.25), _wander(rng, t, 0.007, 0.2, 0.3)
    yaw = np.radians(_wander(rng, t, 1.0, 0.05, 0.2))
    pelvis = np.column_stack([x, y, np.zeros(n)])
    ankles, feet = _flat_feet(geo, n)
    pelvis[:, 2] = _feasible_pelvis_z(geo, pelvis[:, :2], yaw, 0.0 * t, np.full(n, geo.standing_pelvis_z), ankles,
                                      np.full(n, _STAND_EXTENSION + 5e-4), fps)
    arms = {}
    for side, s in _SIDES:
        flex, elbow = _wander(rng, t, 2.0, 0.05, 0.3), 12.0 + _wander(rng, t, 3.0, 0.05, 0.3)
        arms[f"{side}_upper_arm"], arms[f"{side}_forearm"] = _arm_local(flex, _rest_abduction(geo), elbow, s)
    trunk = _trunk_local(1.0 + _wander(rng, t, 0.6, 0.2, 0.3, 1), -np.degrees(yaw) * 0.5)
    head = _head_local(_wander(rng, t, 5.0, 0.03, 0.15), _wander(rng, t, 2.0, 0.05, 0.2))
    legs = lambda root: _legs_local(geo, pelvis, root, ankles, feet, _forward_knees(yaw))
    return _motion("idle", geo, fps, pelvis, yaw, 0.0 * t, trunk, head, arms, legs)


# ----------------------------------------------------------------------------------- registry
PROCEDURAL_MOTIONS = {"walk": walk, "jog": jog, "turn": turn, "sit_down": sit_down, "stand_up": stand_up,
                      "sit_still": sit_still, "reach": reach, "bend": bend, "idle": idle}
#: Keys a scenario may put among a segment's params for its placement (not the motion): accepted
#: and ignored by :func:`make_procedural`.
PLACEMENT_PARAMS = ("seat_offset_m",)
_KINDS = {"path_m": "path", "target_m": "point", "hand": "text", "angle_deg": "number", "speed_m_s": "number",
          "duration_s": "number", "seat_height_m": "number", "distance_m": "number", "height_m": "number", "seat_offset_m": "number"}


def _check_kind(motion: str, key: str, value, kind: str, optional: bool) -> None:
    def fail(expected):
        raise ValueError(f"Expected parameter {key!r} of motion {motion!r} to be {expected}, got {type(value).__name__} {value!r}")

    if value is None and optional:
        return
    is_number = lambda v: isinstance(v, (int, float)) and not isinstance(v, bool)
    if kind == "number" and not is_number(value):
        fail("a number")
    if kind == "text" and not isinstance(value, str):
        fail("a string")
    if kind in ("path", "point"):
        size = 3 if kind == "point" else 2
        rows = [value] if kind == "point" else value
        row_ok = lambda r: isinstance(r, (list, tuple)) and len(r) == size and all(map(is_number, r))
        if not isinstance(value, (list, tuple)) or not all(map(row_ok, rows)):
            fail("a list of [x, y] waypoints (numbers)" if kind == "path" else "[x, y, z] (3 numbers)")


def make_procedural(name: str, body: BodyDimensions, params: dict, fps: float, rng: np.random.Generator) -> Motion:
    """The procedural motion ``name`` (a key of :data:`PROCEDURAL_MOTIONS`) of ``body`` with
    ``params`` as written in a scenario file (e.g. ``{"path_m": [[0, 0], [3, 0]], "speed_m_s": 1.0}``).

    Raises ``ValueError`` for an unknown motion, an unknown or missing parameter, a parameter of
    the wrong type (each message names the expected and the received) or an invalid value."""
    if name not in PROCEDURAL_MOTIONS:
        raise ValueError(f"Unknown procedural motion {name!r}; expected one of {sorted(PROCEDURAL_MOTIONS)}")
    if not isinstance(params, dict):
        raise ValueError(f"Expected params of motion {name!r} to be a dict, got {type(params).__name__}")
    function = PROCEDURAL_MOTIONS[name]
    signature = {p.name: p for p in list(inspect.signature(function).parameters.values())[1:] if p.name not in ("fps", "rng")}
    for key, value in params.items():
        if key not in signature and key not in PLACEMENT_PARAMS:
            raise ValueError(f"Unknown parameter {key!r} for procedural motion {name!r}; expected some of {sorted(signature)}")
        _check_kind(name, key, value, _KINDS[key], key in signature and signature[key].default is None)
    missing = [key for key, p in signature.items() if p.default is inspect.Parameter.empty and key not in params]
    if missing:
        raise ValueError(f"Missing parameter {missing[0]!r} for procedural motion {name!r} (required: {missing})")
    return function(body, fps=fps, rng=rng, **{k: v for k, v in params.items() if k in signature})
