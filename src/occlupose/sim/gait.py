"""Procedural gaits: walking and jogging along waypoints and turning on the spot (:func:`walk`,
:func:`jog`, :func:`turn`), with their parameters (:class:`GaitParameters`, :data:`WALK`,
:data:`JOG`, :data:`TURN`): the pelvis's base path along the rounded polyline at a speed limited
by acceleration and turn rate, the footholds placed under it, the stance (heel and toe rockers)
and swing of each foot, the pelvis's bob, sway, rotation and list, legs by inverse kinematics and
the arms swinging opposite to the legs. The seat convention and the other motions are in
:mod:`~occlupose.sim.procedural`; the kinematics in :mod:`~occlupose.sim.kinematics`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy import interpolate

from .kinematics import (
    _SIDES, _STAND_EXTENSION, TOE_HEIGHT_M, _Geometry, _apply, _arm_local, _check_range, _check_rng, _feasible_pelvis_z,
    _foot_world, _forward_knees, _head_local, _legs_local, _motion, _n_frames, _rest_abduction, _rot, _smooth, _trunk_local,
)
from .skeleton import BodyDimensions, Motion

__all__ = ["GaitParameters", "WALK", "JOG", "TURN", "walk", "jog", "turn"]

_SETTLE_S = 0.35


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
