"""Built-in procedural motions: walking, jogging, turning, sitting, reaching, bending, idling.

Each function returns a :class:`~occlupose.sim.skeleton.Motion` for a
:class:`~occlupose.sim.skeleton.BodyDimensions`, with no motion file. Every pose goes through one
forward kinematics (:func:`~occlupose.sim.kinematics._forward_kinematics`): pelvis position and
heading, then one rotation per segment relative to its parent (trunk, head, upper arms, forearms,
thighs, shanks, feet) and the body's bone lengths, so every bone keeps exactly the body's length.
Angles are designed (trunk lean, arm swing, head) or solved by two-bone inverse kinematics where a
point must be reached (planted feet, a hand on a target); both give rotations that the same
kinematics consumes.

Frames (see :mod:`~occlupose.sim.skeleton`): metres, z up; at frame 0 the pelvis is above the origin,
the person faces +x and their left is +y; the floor is z = 0. A planted foot has its ankle at
``body.ankle_height_m`` and its toe point at :data:`~occlupose.sim.kinematics.TOE_HEIGHT_M` (the
sole radius below the toe).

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

This module holds the sitting motions (:func:`sit_down`, :func:`sit_still`, :func:`stand_up`) and
their seat convention, the standing ones (:func:`reach`, :func:`bend`, :func:`idle`) and the
registry (:data:`PROCEDURAL_MOTIONS`, :func:`make_procedural`); walking, jogging and turning are
in :mod:`~occlupose.sim.gait`, the shared body model and kinematics in :mod:`~occlupose.sim.kinematics`.
"""

from __future__ import annotations

import inspect

import numpy as np

from .gait import jog, turn, walk
from .kinematics import (
    _SIDES, _STAND_EXTENSION, _Geometry, _arm_ik_local, _arm_local, _check_range, _check_rng, _feasible_pelvis_z, _flat_feet,
    _forward_knees, _head_local, _legs_local, _motion, _n_frames, _rest_abduction, _smooth, _trunk_local,
)
from .skeleton import SIM_INDEX, BodyDimensions, Motion

__all__ = [
    "SEAT_TO_HIP_M", "SEAT_FRONT_X_M", "SEAT_ORIGIN_OFFSET_M", "seated_ankle_x_m", "sit_down", "stand_up", "sit_still",
    "reach", "bend", "idle", "PROCEDURAL_MOTIONS", "PLACEMENT_PARAMS", "make_procedural",
]

#: Hip joint centres above the seat surface when seated (buttock and thigh thickness), metres.
SEAT_TO_HIP_M = 0.08
#: The seat's front edge in the sitting motions' frame (x, metres); the seat extends to -x.
SEAT_FRONT_X_M = 0.20
#: Where the furniture's seat point (the seated pelvis) lies in the sitting motions' frame, (x, y) m.
SEAT_ORIGIN_OFFSET_M = (0.0, 0.0)
_SHANK_TILT_SEATED = np.radians(10.0)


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
