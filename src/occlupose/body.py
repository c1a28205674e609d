"""Stage 3's body model (paper III-C, Fig. 6): 10 truncated cones on a 25-DOF kinematic tree.

**Frames.** World: metres, z up. The torso frame has x forward, y to the person's left, z up the
spine; at zero angles every part frame equals the torso frame, the head points along +z and every
limb hangs along -z. ``R_torso = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (intrinsic z-y'-x'', i.e. yaw
about world z first): positive pitch leans forward, positive roll leans to the person's right.

**Joints** (the 15 of :data:`occlupose.joints.JOINT_NAMES`, defined as in
:mod:`occlupose.sim.skeleton` so the evaluation is fair): the root is the pelvis (mid hip joint
centres); ``neck = pelvis + torso_length * z_torso`` (base of the neck); ``torso`` the midpoint of
neck and pelvis; shoulders ``neck +- shoulder_half_width * y_torso``; hips ``pelvis +-
hip_half_width * y_torso``; ``hand`` = wrist, ``foot`` = ankle; ``head`` is the head centre, the
middle of the head cone, which starts ``neck_length_m`` above the neck along the head axis.
**Part axes** (what the renderer draws, with a spherical cap at each end, see
:mod:`occlupose.hypotheses`): the caps round the joints, but a cap at a free end would make the part
longer than the body. So the head's axis is inset by its radii at both ends (the rendered head
spans ``head.length_m`` from chin to crown), and the torso's axis ends its top radius below the
neck (its top cap reaches the neck, the top of the shoulders, not 16 cm above it into the neck and
chin). Joints are unchanged by the insets.

**Limb angles** (side ``s = +1`` left, ``-1`` right, so both sides share limits):
``R_upper = R_torso @ Ry(-flexion) @ Rx(s * abduction) @ Rz(-s * rotation)`` for shoulders and
hips (flexion swings the limb forward, abduction away from the body, positive rotation is internal
rotation about the limb's axis); the elbow adds ``Ry(-flexion)`` (forearm forward/up with the arm
hanging), the knee ``Ry(+flexion)`` (shin backward). The head is ``R_torso @ Rz(yaw) @ Ry(pitch)
@ Rx(roll)`` (positive pitch nods forward).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ._jit import njit_strict_parallel, njit_strict_serial, prange
from .joints import JOINT_NAMES

__all__ = ["N_DOF", "DOF_NAMES", "DOF_INDEX", "DOF_LIMITS", "PERIODIC_DOFS", "N_PARTS", "PART_NAMES", "PART_PARENT",
           "PART_DOFS", "PARTITION_DOFS", "PARTITION_PARTS", "DEFAULT_SPHERES_PER_PART", "SHOULDER_BREADTH_FRACTION",
           "WIDTH_SCALE_RANGE", "ROOT_Z", "ROOT_XYZ", "YAW", "PITCH", "TORSO_PART", "LIMB_DOFS", "HEAD_PART", "LEG_PARTS", "LEGS", "Cone", "BodyShape", "BodyPose",
           "clip_to_limits", "neutral_pose", "forward_kinematics", "part_spheres"]

_D = math.pi / 180.0
#: The state layout, one name per DOF (angles in radians, translation in world metres).
DOF_NAMES: tuple[str, ...] = (
    "root_x", "root_y", "root_z", "torso_yaw", "torso_pitch", "torso_roll",
    "head_yaw", "head_pitch", "head_roll",
    "left_shoulder_flexion", "left_shoulder_abduction", "left_shoulder_rotation", "left_elbow_flexion",
    "right_shoulder_flexion", "right_shoulder_abduction", "right_shoulder_rotation", "right_elbow_flexion",
    "left_hip_flexion", "left_hip_abduction", "left_hip_rotation", "left_knee_flexion",
    "right_hip_flexion", "right_hip_abduction", "right_hip_rotation", "right_knee_flexion",
)
N_DOF = len(DOF_NAMES)
DOF_INDEX: dict[str, int] = {name: i for i, name in enumerate(DOF_NAMES)}
_ARM = [(-60, 180), (-30, 180), (-90, 90), (0, 150)]  # shoulder flexion, abduction, rotation; elbow
_LEG = [(-30, 140), (-30, 70), (-45, 45), (0, 150)]  # hip flexion, abduction, rotation; knee
#: ``(25, 2)`` lower and upper limit per DOF (radians; root translation +-100 m). Torso yaw is
#: periodic: :func:`clip_to_limits` wraps it into ``[-pi, pi)`` instead of clipping.
DOF_LIMITS = np.array([(-100.0, 100.0)] * 3 + [(-math.pi, math.pi)]
                      + [(lo * _D, hi * _D) for lo, hi in [(-30, 120), (-45, 45), (-70, 70), (-50, 60), (-40, 40)]
                         + _ARM + _ARM + _LEG + _LEG])
DOF_LIMITS.flags.writeable = False
PERIODIC_DOFS: tuple[int, ...] = (3,)

#: The 10 parts in kinematic order, with their parent part (-1 for the root).
PART_NAMES: tuple[str, ...] = ("torso", "head", "left_upper_arm", "left_forearm", "right_upper_arm", "right_forearm",
                               "left_thigh", "left_shin", "right_thigh", "right_shin")
N_PARTS = len(PART_NAMES)
PART_PARENT: tuple[int, ...] = (-1, 0, 0, 2, 0, 4, 0, 6, 0, 8)
#: The DOFs of the joint that moves each part relative to its parent (the root's include translation).
PART_DOFS: tuple[tuple[int, ...], ...] = ((0, 1, 2, 3, 4, 5), (6, 7, 8), (9, 10, 11), (12,), (13, 14, 15), (16,),
                                          (17, 18, 19), (20,), (21, 22, 23), (24,))
#: Partitions for partitioned sampling, in kinematic order: name -> DOF indices / part indices.
PARTITION_PARTS: dict[str, tuple[int, ...]] = {"torso": (0,), "head": (1,), "left_arm": (2, 3), "right_arm": (4, 5),
                                               "left_leg": (6, 7), "right_leg": (8, 9)}
PARTITION_DOFS: dict[str, tuple[int, ...]] = {name: tuple(d for p in parts for d in PART_DOFS[p])
                                              for name, parts in PARTITION_PARTS.items()}
#: Named DOFs and parts (instead of numbers in the code): the root's height and position, the torso's yaw and pitch,
#: the limbs' angles (head, shoulders, elbows, hips, knees: relative to the parent part), the head,
#: the thighs and shins, and each leg as (thigh, shin).
ROOT_Z, YAW, PITCH = DOF_INDEX["root_z"], DOF_INDEX["torso_yaw"], DOF_INDEX["torso_pitch"]
ROOT_XYZ: tuple[int, int, int] = (DOF_INDEX["root_x"], DOF_INDEX["root_y"], ROOT_Z)
TORSO_PART = PART_NAMES.index("torso")
LIMB_DOFS = np.arange(DOF_INDEX["torso_roll"] + 1, N_DOF)
HEAD_PART = PART_NAMES.index("head")
LEG_PARTS: tuple[int, ...] = tuple(PART_NAMES.index(name) for name in ("left_thigh", "left_shin", "right_thigh", "right_shin"))
LEGS: tuple[tuple[int, int], ...] = tuple((PART_NAMES.index(f"{side}_thigh"), PART_NAMES.index(f"{side}_shin"))
                                          for side in ("left", "right"))
#: Spheres per part of the visibility test (paper III-D's ``n``; the paper does not give it).
DEFAULT_SPHERES_PER_PART = 5

_REF_HEIGHT = 1.75
#: Drillis & Contini fractions of the height, as in ``BodyDimensions.bone_lengths()``.
_FRACTIONS = dict(torso=0.288, head_centre=0.118, head=0.130, upper_arm=0.186, forearm=0.146, thigh=0.245,
                  shin=0.246, shoulder=0.116, hip=0.055, ankle=0.039)
#: Shoulder breadth (Drillis & Contini) as a fraction of the height: the reference for ``width_m``.
SHOULDER_BREADTH_FRACTION = 0.259
#: ``width_m / (SHOULDER_BREADTH_FRACTION * height_m)`` is clipped into this range.
WIDTH_SCALE_RANGE = (0.7, 1.5)
#: Radii (proximal, distal) in metres for a 1.75 m person of average build.
_RADII = dict(torso=(0.13, 0.14), head=(0.075, 0.09), upper_arm=(0.05, 0.04), forearm=(0.04, 0.03),
              thigh=(0.085, 0.055), shin=(0.055, 0.04))


@dataclass(frozen=True)
class Cone:
    """A truncated cone along a part's axis: ``length_m`` and the radius at each end (metres).
    Proximal is the end nearer the root: the pelvis for the torso, the chin for the head (its
    paper "bottom"), the shoulder, elbow, hip or knee for the limbs (their "top")."""

    length_m: float
    proximal_radius_m: float
    distal_radius_m: float

    def __post_init__(self):
        for name in ("length_m", "proximal_radius_m", "distal_radius_m"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"Expected a positive finite {name} in metres, got {value!r}")


def _cones(height_m: float, scale: float) -> dict[str, Cone]:
    f, s = _FRACTIONS, height_m / _REF_HEIGHT * scale
    return {k: Cone(f[k] * height_m, r0 * s, r1 * s) for k, (r0, r1) in _RADII.items()}


_DEFAULT = _cones(_REF_HEIGHT, 1.0)


@dataclass(frozen=True)
class BodyShape:
    """Part geometry (paper III-C: each part a cylinder given by its top and bottom radius and its
    length). Left and right limbs share a cone. Defaults: a 1.75 m person of average build, lengths
    from Drillis & Contini's fractions of the height (see :meth:`from_dimensions`)."""

    torso: Cone = _DEFAULT["torso"]
    head: Cone = _DEFAULT["head"]
    upper_arm: Cone = _DEFAULT["upper_arm"]
    forearm: Cone = _DEFAULT["forearm"]
    thigh: Cone = _DEFAULT["thigh"]
    shin: Cone = _DEFAULT["shin"]
    #: neck joint to the base of the head cone, along the head axis
    neck_length_m: float = (_FRACTIONS["head_centre"] - _FRACTIONS["head"] / 2) * _REF_HEIGHT
    #: lateral offset of each shoulder from the torso axis, at the neck
    shoulder_half_width_m: float = _FRACTIONS["shoulder"] * _REF_HEIGHT
    #: lateral offset of each hip joint centre from the torso axis, at the pelvis
    hip_half_width_m: float = _FRACTIONS["hip"] * _REF_HEIGHT
    #: ankle above the floor when standing
    ankle_height_m: float = _FRACTIONS["ankle"] * _REF_HEIGHT

    def __post_init__(self):
        for name in ("torso", "head", "upper_arm", "forearm", "thigh", "shin"):
            if not isinstance(getattr(self, name), Cone):
                raise ValueError(f"Expected a Cone for {name}, got {getattr(self, name)!r}")
        for name in ("neck_length_m", "shoulder_half_width_m", "hip_half_width_m", "ankle_height_m"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"Expected a non-negative finite {name} in metres, got {value!r}")

    @classmethod
    def from_dimensions(cls, height_m: float, width_m: float | None = None) -> "BodyShape":
        """The body of a person ``height_m`` tall (1.0 to 2.3 m). Lengths are Drillis & Contini
        fractions of the height; radii scale with the height and, when ``width_m`` (shoulder breadth,
        e.g. a label's width) is given, with ``width_m / (0.259 height_m)`` clipped into
        :data:`WIDTH_SCALE_RANGE`, which also scales the shoulder and hip offsets."""
        if not (np.isfinite(height_m) and 1.0 <= height_m <= 2.3):
            raise ValueError(f"Expected height_m between 1.0 and 2.3 metres, got {height_m!r}")
        scale = 1.0
        if width_m is not None:
            if not (np.isfinite(width_m) and width_m > 0):
                raise ValueError(f"Expected a positive finite width_m in metres or None, got {width_m!r}")
            scale = float(np.clip(width_m / (SHOULDER_BREADTH_FRACTION * height_m), *WIDTH_SCALE_RANGE))
        f = _FRACTIONS
        return cls(**_cones(height_m, scale), neck_length_m=(f["head_centre"] - f["head"] / 2) * height_m,
                   shoulder_half_width_m=f["shoulder"] * height_m * scale, hip_half_width_m=f["hip"] * height_m * scale,
                   ankle_height_m=f["ankle"] * height_m)

    def part_cones(self) -> tuple[Cone, ...]:
        """The cone of each part, in :data:`PART_NAMES` order."""
        c = self
        return (c.torso, c.head, c.upper_arm, c.forearm, c.upper_arm, c.forearm, c.thigh, c.shin, c.thigh, c.shin)

    def radii(self) -> np.ndarray:
        """``(10, 2)`` radius at the proximal and distal end of each part's axis, metres."""
        return np.array([(c.proximal_radius_m, c.distal_radius_m) for c in self.part_cones()])

    def lengths(self) -> np.ndarray:
        """``(10,)`` axis length of each part, metres (the head's inset by its radii, see the module docstring)."""
        lengths = np.array([c.length_m for c in self.part_cones()])
        start, end = self._head_axis()
        lengths[1] = end - start
        lengths[0] -= self.torso.distal_radius_m
        return lengths

    def _head_axis(self) -> tuple[float, float]:
        """(start, end) of the head's axis, metres from the neck along the head direction."""
        base, h = self.neck_length_m, self.head.length_m
        start, end = base + self.head.proximal_radius_m, base + h - self.head.distal_radius_m
        return (start, end) if end >= start else (base + h / 2, base + h / 2)

    @property
    def standing_height_m(self) -> float:
        """Floor to the top of the head standing upright: ``height_m`` of :meth:`from_dimensions`."""
        return (self.ankle_height_m + self.shin.length_m + self.thigh.length_m + self.torso.length_m + self.neck_length_m
                + self.head.length_m)

    def scaled(self, factor: float) -> "BodyShape":
        """The same build ``factor`` times as big: every length, radius and offset times ``factor``."""
        if not (np.isfinite(factor) and factor > 0):
            raise ValueError(f"Expected a positive finite factor, got {factor!r}")
        cones = {name: Cone(c.length_m * factor, c.proximal_radius_m * factor, c.distal_radius_m * factor)
                 for name in ("torso", "head", "upper_arm", "forearm", "thigh", "shin") for c in [getattr(self, name)]}
        return replace(self, **cones, **{name: getattr(self, name) * factor for name in
                                         ("neck_length_m", "shoulder_half_width_m", "hip_half_width_m", "ankle_height_m")})

    @property
    def standing_pelvis_height_m(self) -> float:
        """Root height of :func:`neutral_pose` with the ankles ``ankle_height_m`` above the floor."""
        return self.ankle_height_m + self.thigh.length_m + self.shin.length_m

    def _geometry(self) -> np.ndarray:
        """The kernel's geometry vector (see :func:`_fk_kernel`)."""
        return np.array([self.torso.length_m, self.neck_length_m, self.head.length_m, self.upper_arm.length_m,
                         self.forearm.length_m, self.thigh.length_m, self.shin.length_m, self.shoulder_half_width_m,
                         self.hip_half_width_m, *self._head_axis(), self.torso.distal_radius_m])


@dataclass(frozen=True, eq=False)
class BodyPose:
    """Forward kinematics of N poses: ``segments (N, 10, 2, 3)`` each part's axis from its proximal
    to its distal end and ``joints (N, 15, 3)`` in :data:`~occlupose.joints.JOINT_NAMES` order,
    world metres."""

    segments: np.ndarray
    joints: np.ndarray


def _check_poses(poses, what: str = "poses") -> np.ndarray:
    array = np.asarray(poses, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != N_DOF:
        hint = f" (one pose: pass {what}[None])" if array.shape == (N_DOF,) else ""
        raise ValueError(f"Expected {what} with shape (N, {N_DOF}), got {array.shape}{hint}")
    if not np.isfinite(array).all():
        raise ValueError(f"Expected finite {what}, got non-finite values in rows {np.unique(np.argwhere(~np.isfinite(array))[:, 0])[:5].tolist()}")
    return np.ascontiguousarray(array)


def clip_to_limits(poses: np.ndarray) -> np.ndarray:
    """``poses (..., 25)`` clipped into :data:`DOF_LIMITS`, torso yaw wrapped into ``[-pi, pi)``. A new array."""
    array = np.array(poses, dtype=np.float64)
    if array.ndim < 1 or array.shape[-1] != N_DOF:
        raise ValueError(f"Expected poses with shape (..., {N_DOF}), got {array.shape}")
    out = np.clip(array, DOF_LIMITS[:, 0], DOF_LIMITS[:, 1])
    for i in PERIODIC_DOFS:
        out[..., i] = (array[..., i] + math.pi) % (2 * math.pi) - math.pi
    return out


def neutral_pose(root_xyz=(0.0, 0.0, BodyShape().standing_pelvis_height_m), yaw: float = 0.0) -> np.ndarray:
    """``(25,)`` standing upright, arms hanging, facing ``yaw`` (rad from world +x), pelvis at ``root_xyz`` (m)."""
    root = np.asarray(root_xyz, dtype=np.float64)
    if root.shape != (3,) or not np.isfinite(root).all() or not np.isfinite(yaw):
        raise ValueError(f"Expected root_xyz as 3 finite metres and a finite yaw, got {root_xyz!r} and {yaw!r}")
    pose = np.zeros(N_DOF)
    pose[:3] = root
    pose[3] = yaw
    return clip_to_limits(pose)


@njit_strict_serial
def _turn(r, axis, angle):
    """In place ``r = r @ R_axis(angle)`` for a 3x3 rotation ``r`` (axis 0, 1, 2 = x, y, z)."""
    c, s = math.cos(angle), math.sin(angle)
    i, j = (axis + 1) % 3, (axis + 2) % 3
    for row in range(3):
        a, b = r[row, i], r[row, j]
        r[row, i] = a * c + b * s
        r[row, j] = b * c - a * s


@njit_strict_serial
def _put(out, origin, r, column, length):
    """``out = origin + length * r[:, column]``."""
    for k in range(3):
        out[k] = origin[k] + length * r[k, column]


@njit_strict_serial
def _eye(r):
    for i in range(3):
        for j in range(3):
            r[i, j] = 1.0 if i == j else 0.0


@njit_strict_serial
def _fk_one(p, geom, rt, r, seg, jo):
    """One pose ``p (25,)`` into ``seg (10, 2, 3)`` and ``jo (15, 3)``; ``rt``, ``r`` are 3x3 scratch.
    geom: torso, neck, head, upper arm, forearm, thigh, shin lengths, shoulder and hip half widths,
    the head axis' start and end from the neck."""
    _eye(rt)
    _turn(rt, 2, p[3])
    _turn(rt, 1, p[4])
    _turn(rt, 0, p[5])
    for k in range(3):
        seg[0, 0, k] = p[k]
    pelvis = seg[0, 0]
    _put(seg[0, 1], pelvis, rt, 2, geom[0])
    neck = seg[0, 1]
    for k in range(3):
        jo[1, k] = neck[k]
        jo[2, k] = 0.5 * (pelvis[k] + neck[k])
    r[:] = rt
    _turn(r, 2, p[6])
    _turn(r, 1, p[7])
    _turn(r, 0, p[8])
    _put(seg[1, 0], neck, r, 2, geom[9])
    _put(seg[1, 1], neck, r, 2, geom[10])
    _put(jo[0], neck, r, 2, geom[1] + 0.5 * geom[2])
    for limb in range(4):  # left arm, right arm, left leg, right leg
        s = 1.0 if limb % 2 == 0 else -1.0
        leg = limb >= 2
        d, part, j = 9 + 4 * limb, 2 + 2 * limb, 3 + 3 * limb
        if leg:
            _put(jo[j], pelvis, rt, 1, s * geom[8])
        else:
            _put(jo[j], neck, rt, 1, s * geom[7])
        r[:] = rt
        _turn(r, 1, -p[d])
        _turn(r, 0, s * p[d + 1])
        _turn(r, 2, -s * p[d + 2])
        _put(jo[j + 1], jo[j], r, 2, -geom[5 if leg else 3])
        _turn(r, 1, p[d + 3] if leg else -p[d + 3])
        _put(jo[j + 2], jo[j + 1], r, 2, -geom[6 if leg else 4])
        for k in range(3):
            seg[part, 0, k] = jo[j, k]
            seg[part, 1, k] = jo[j + 1, k]
            seg[part + 1, 0, k] = jo[j + 1, k]
            seg[part + 1, 1, k] = jo[j + 2, k]
    for k in range(3):  # the torso's axis ends its top radius below the neck: its cap tops out at the neck
        seg[0, 1, k] = jo[1, k] - geom[11] * rt[k, 2]


@njit_strict_parallel
def _fk_kernel(poses, geom, segments, joints):
    for n in prange(poses.shape[0]):
        scratch = np.empty((2, 3, 3))
        _fk_one(poses[n], geom, scratch[0], scratch[1], segments[n], joints[n])


@njit_strict_serial
def _fk_kernel_serial(poses, geom, segments, joints):
    scratch = np.empty((2, 3, 3))
    for n in range(poses.shape[0]):
        _fk_one(poses[n], geom, scratch[0], scratch[1], segments[n], joints[n])


#: Below this many poses the serial kernel runs (thread start-up costs more than it saves; on this 2-core
#: machine, two threads: 200 poses 36 us against 83 us serial, timed over 500 calls of each kernel).
_PARALLEL_MIN_POSES = 64


def forward_kinematics(poses: np.ndarray, shape: BodyShape = BodyShape()) -> BodyPose:
    """Part axes and joints of ``poses (N, 25)`` (layout :data:`DOF_NAMES`) for a body ``shape``.

    Returns :class:`BodyPose` with ``segments (N, 10, 2, 3)`` and ``joints (N, 15, 3)``, world
    metres. Together with ``shape.radii()`` the segments define the cones the renderer draws.
    """
    poses = _check_poses(poses)
    n = poses.shape[0]
    segments = np.empty((n, N_PARTS, 2, 3))
    joints = np.empty((n, len(JOINT_NAMES), 3))
    kernel = _fk_kernel if n >= _PARALLEL_MIN_POSES else _fk_kernel_serial
    kernel(poses, shape._geometry(), segments, joints)
    return BodyPose(segments, joints)


def part_spheres(segments: np.ndarray, radii: np.ndarray, n: int = DEFAULT_SPHERES_PER_PART) -> np.ndarray:
    """Each part as ``n`` spheres along its axis (paper III-D, Fig. 6b): ``(N, 10, n, 4)`` centres
    (world metres) and radii. Sphere ``k`` sits at fraction ``(k + 0.5) / n`` of the axis, the middle
    of the ``k``-th of ``n`` equal slices, with the cone's radius there.

    segments : (N, 10, 2, 3) from :func:`forward_kinematics`; radii : (10, 2) from ``BodyShape.radii()``.
    """
    seg = np.asarray(segments, dtype=np.float64)
    rad = np.asarray(radii, dtype=np.float64)
    if seg.ndim != 4 or seg.shape[1:] != (N_PARTS, 2, 3):
        raise ValueError(f"Expected segments with shape (N, {N_PARTS}, 2, 3), got {seg.shape}")
    if rad.shape != (N_PARTS, 2) or not (rad >= 0).all():
        raise ValueError(f"Expected non-negative radii with shape ({N_PARTS}, 2), got shape {rad.shape}")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"Expected a positive integer number of spheres per part, got {n!r}")
    t = (np.arange(n) + 0.5) / n
    centres = seg[:, :, None, 0] + t[:, None] * (seg[:, :, None, 1] - seg[:, :, None, 0])
    sphere_radii = rad[:, None, 0] + t * (rad[:, None, 1] - rad[:, None, 0])
    return np.concatenate([centres, np.broadcast_to(sphere_radii[None, :, :, None], centres.shape[:3] + (1,))], axis=-1)
