"""The tracker: the paper's three stages on every frame, one body per label.

Per frame (paper III): update the occupancy grid (III-A), label and track the moving cells (III-B),
then for each person: move the last pose to the label's new centre of mass, test which parts are
visible through the grid (III-D), run the particle filter over the visible tree (III-C), estimate, and keep the cells the body
explains "moving" so a person who keeps still is not absorbed into the background.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from .body import (SHOULDER_BREADTH_FRACTION, DOF_INDEX, N_DOF, N_PARTS, PART_DOFS, PART_NAMES, PART_PARENT, PARTITION_DOFS, PERIODIC_DOFS, DOF_LIMITS, BodyShape, forward_kinematics,
                   neutral_pose, part_spheres)
from .filters import ParticleFilter, StateModel, make_filter
from .grid import STATIC, GridBox, GridConfig
from .hypotheses import Likelihood, LikelihoodParams
from .joints import JOINT_INDEX
from .labelling import Label, LabelFrame, LabellingParams, label_image
from .occlusion import OcclusionParams, PartVisibility, VisibilityState, joint_visibility, spheres_read
from .pipeline import Segmenter

__all__ = ["TrackerConfig", "PersonEstimate", "FrameEstimate", "PersonTracker", "Tracker", "DIFFUSION", "surface_point",
           "floor_leg_angles", "floor_penetration"]

#: The DOFs of the head, shoulders, elbows, hips and knees (angles relative to the parent part).
LIMB_DOFS = np.arange(6, N_DOF)
#: The width one arm at the side adds to a label's width (m), for the shoulder breadth.
ARM_WIDTH_M = 0.05
#: Frames facing more than 120 degrees away from the walking direction before the body is turned round.
TURNED_FRAMES = 5
#: Our addition: a body whose pelvis stays outside its label's box (widened by the torso's radius)
#: for this long is started again from the label (seconds).
ASTRAY_S = 1.0
#: Our addition: a body whose agreement with its pixels (:meth:`Likelihood.agreement`) stays under
#: POOR_AGREEMENT (it explains fewer than half of the pixels it is compared on) for more than POOR_S
#: seconds of frames not paused is started again from its label, its facing searched afresh.
POOR_AGREEMENT, POOR_S = 0.5, 1.0
#: Frames of label observations kept (the top's range over them tells sitting down from walking).
HISTORY_FRAMES = 15
#: Frames of label centres used to tell a walking direction.
HEADING_FRAMES = 6
#: Label cells within this horizontal distance (m) of the estimated head are the top of the head (see PersonTracker.grow).
GROW_RADIUS_M = 0.1
#: The body grows when the head's top stays this much (m) above the body's standing height for HISTORY_FRAMES frames.
GROW_MARGIN_M = 0.1
#: The shortest and the tallest body built from a label (m; Tracker._body, PersonTracker.grow).
MIN_HEIGHT_M, MAX_HEIGHT_M = 1.3, 2.1
#: Our addition, still people (see Tracker._seed_still_people): a cluster of static cells above the
#: floor (the lowest STILL_FLOOR_GAP_M left out) is taken for a person standing or seated still when
#: it reaches down to within STILL_BOTTOM_M of the floor, its top is between STILL_TOP_M and
#: MAX_HEIGHT_M (+ a cell and a half), and neither horizontal side is longer than STILL_SIDE_M; a body
#: built on it is dropped when its median agreement over its first second of frames not paused is
#: under STILL_AGREEMENT: it does not explain the majority of the pixels of its silhouette and its label's.
STILL_FLOOR_GAP_M, STILL_BOTTOM_M, STILL_TOP_M, STILL_SIDE_M, STILL_AGREEMENT = 0.1, 0.3, 1.0, 1.0, 0.5
#: ... and it must have a head (_has_head): its top STILL_HEAD_M (an adult's head, crown to chin, is
#: 0.21-0.25 m) at most STILL_HEAD_RATIO as wide as its widest layer, across the line of sight. A head
#: is 0.15-0.16 m broad and the shoulders 0.36-0.41 m (adults), about 0.6 with a cell added on each
#: side; a cupboard, a shelf or an armchair's back is as wide at the top as below (1). Halfway: 0.8.
STILL_HEAD_M, STILL_HEAD_RATIO = 0.2, 0.8

#: Our addition, the body's size from what is seen (see PersonTracker.resize): while the person is
#: upright (torso pitched under UPRIGHT_PITCH_RAD, pelvis at least UPRIGHT_PELVIS of its standing
#: height, hands under the neck), the top of the head is the highest measured point of the person's
#: pixels within HEAD_REACH_M (horizontally) of the estimated head; over the last SIZE_WINDOW_S of
#: such frames their median is the standing height, held once their quartiles lie within SIZE_SPREAD_M.
UPRIGHT_PITCH_RAD, UPRIGHT_PELVIS, HEAD_REACH_M, SIZE_WINDOW_S, SIZE_SPREAD_M = math.radians(20.0), 0.8, 0.15, 2.0, 0.04

#: Per-DOF diffusion standard deviation per frame (metres, radians): root 3 cm, torso 0.06 rad,
#: head 0.12, shoulders 0.15, elbows 0.2, hips 0.12, knees 0.15.
DIFFUSION = np.array([0.03] * 3 + [0.06] * 3 + [0.12] * 3 + ([0.15] * 3 + [0.2]) * 2 + ([0.12] * 3 + [0.15]) * 2)


@dataclass(frozen=True)
class TrackerConfig:
    """Every parameter of the three stages; defaults are the paper's (section IV) where it gives them."""

    grid: GridConfig = field(default_factory=GridConfig)
    labelling: LabellingParams = field(default_factory=LabellingParams)
    # occlusion_aware unset: on where the method handles occlusion (OURS), off for the baselines (likelihood_params)
    likelihood: LikelihoodParams = field(default_factory=lambda: LikelihoodParams(soft_silhouette=True, occlusion_aware=None))
    occlusion: OcclusionParams = field(default_factory=OcclusionParams)
    method: str = "ours"
    n_particles: int | None = None
    n_layers: int | None = None
    survival: float | None = None  # annealing survival rate ESS/N per layer (APF and OURS); None: the method's preset
    min_person_cells: int = 150  # labels smaller than this are not taken for people
    reinit_after_frames: int = 10  # a paused person is started again from its label after this many frames
    hold_still_people: bool = True
    occlusion_handling: bool | None = None  # None: on for "ours", off for the baselines "apf" and "ps" (as in the paper)
    pose_prior: float = 5.0  # weight of the soft prior towards a rest pose on the limb angles (0 = the paper)
    heading_prior: float = 20.0  # weight of the prior that a walking person faces where they walk (0 = the paper)
    facing_prior: float = 5.0  # weight of the prior that a person who is not walking faces the cameras rather than away (0 = the paper)
    floor_prior: float = 50.0  # cost of a part 10 cm under the floor (quadratic in the depth; 0 = the paper)
    body_height_m: float | None = None  # None: estimated from the label's top over the first frames
    body_width_m: float | None = None  # shoulder breadth; None: estimated from the label's width over the first frames
    floor_z_m: float = 0.0  # height of the floor in the world frame (the label's height is measured from it)
    grow_body: bool = True  # a body built smaller than the label shows above its head grows to it (first seen seated, cut labels)
    hidden_legs_on_floor: bool = True  # hidden legs stand on the floor under the pelvis (False: the paper's last visible configuration)
    search_hidden_legs: str | None = None  # estimate hidden legs anyway: "walking", "always" or "never" (None: the default, the paper)
    diffusion_scale: float = 1.0  # factor on DIFFUSION, the motion model's per-DOF standard deviations (all methods)
    reid_window_s: float = 3.0  # a person whose label is lost keeps their ID (and body) this long for a new label near them (0: off)
    reid_gate_m: float = 1.0  # how far from where a lost person was heading a new label may form and still be taken for them
    find_still_people: bool = True  # look for people standing or seated still (static, person-shaped clusters) every second

    def __post_init__(self):
        for name in ("min_person_cells", "reinit_after_frames"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"Expected {name} an integer >= 0, got {value!r}")
        for name in ("pose_prior", "heading_prior", "facing_prior", "floor_prior", "floor_z_m", "reid_window_s", "reid_gate_m", "diffusion_scale"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or (name != "floor_z_m" and value < 0):
                raise ValueError(f"Expected {name} a finite number{' >= 0' if name != 'floor_z_m' else ''}, got {value!r}")
        if self.body_height_m is not None and not (isinstance(self.body_height_m, (int, float)) and 1.0 <= self.body_height_m <= 2.3):
            raise ValueError(f"Expected body_height_m between 1.0 and 2.3 metres or None, got {self.body_height_m!r}")
        if self.body_width_m is not None and not (isinstance(self.body_width_m, (int, float)) and 0.2 <= self.body_width_m <= 0.8):
            raise ValueError(f"Expected body_width_m (shoulder breadth) between 0.2 and 0.8 metres or None, got {self.body_width_m!r}")
        if not self.diffusion_scale > 0:
            raise ValueError(f"Expected diffusion_scale > 0 (a factor on the diffusion), got {self.diffusion_scale!r}")
        if self.survival is not None and (isinstance(self.survival, bool) or not isinstance(self.survival, (int, float))
                                          or not 0 < self.survival < 1):
            raise ValueError(f"Expected survival in (0, 1) (the annealing's ESS / N per layer) or None, got {self.survival!r}")
        if self.search_hidden_legs not in (None, "walking", "always", "never"):
            raise ValueError(f"Expected search_hidden_legs 'walking', 'always' or 'never', got {self.search_hidden_legs!r}")
        if self.method not in ("ours", "apf", "ps"):
            raise ValueError(f"Expected 'method' to be ours, apf or ps, got {self.method!r}")

    @property
    def hidden_legs_search(self) -> str:
        """``search_hidden_legs`` with None resolved to its default, "never" (the paper's dropping)."""
        return self.search_hidden_legs or "never"

    @property
    def handles_occlusion(self) -> bool:
        return self.method == "ours" if self.occlusion_handling is None else bool(self.occlusion_handling)

    @property
    def likelihood_params(self) -> LikelihoodParams:
        """The likelihood as the tracker uses it: an unset ``occlusion_aware`` resolved to
        :attr:`handles_occlusion` (the occlusion-aware pixels are occlusion handling: OURS has
        them, the paper's baselines APF and PS do not; docs/decisions.md)."""
        if self.likelihood.occlusion_aware is not None:
            return self.likelihood
        return replace(self.likelihood, occlusion_aware=self.handles_occlusion)

    def filter_settings(self):
        return make_filter(self.method, self.n_particles, self.n_layers, self.survival)


@dataclass(frozen=True, eq=False)
class PersonEstimate:
    """One person in one frame: joints (15, 3) world metres, visibility flags, pose (25,), confidence (in
    [0, 1]: how well the estimated body explains the person's depth pixels, :meth:`Likelihood.agreement`;
    0 while paused),
    and the fitted body's parts: ``segments_m (10, 2, 3)`` axis end points (world metres, proximal then
    distal, :data:`~occlupose.body.PART_NAMES` order) and ``radii_m (10, 2)`` (what the renderer draws)."""

    id: int
    joints_m: np.ndarray
    joints_visible: np.ndarray
    parts_visible: np.ndarray
    pose: np.ndarray
    confidence: float
    paused: bool
    segments_m: np.ndarray | None = None
    radii_m: np.ndarray | None = None

    def as_dict(self) -> dict:
        out = {"id": self.id, "joints": np.round(self.joints_m, 4).tolist(), "joints_visible": self.joints_visible.astype(int).tolist(),
               "parts_visible": self.parts_visible.astype(int).tolist(), "pose": np.round(self.pose, 5).tolist(),
               "confidence": round(float(self.confidence), 4), "paused": self.paused}
        if self.segments_m is not None and self.radii_m is not None:
            out["segments"] = np.round(self.segments_m, 4).tolist()
            out["radii"] = np.round(self.radii_m, 4).tolist()
        return out


@dataclass(frozen=True, eq=False)
class FrameEstimate:
    index: int
    timestamp_s: float
    people: tuple[PersonEstimate, ...]
    seconds: dict  # time per stage


def _state_model(diffusion_scale: float = 1.0) -> StateModel:
    order = ("torso", "head", "left_arm", "right_arm", "left_leg", "right_leg")
    partitions = tuple((name, np.array(PARTITION_DOFS[name])) for name in order)
    return StateModel(DIFFUSION * diffusion_scale, partitions, DOF_LIMITS[:, 0], DOF_LIMITS[:, 1], PERIODIC_DOFS)


def _moved_parts(dofs) -> np.ndarray:
    """(N_PARTS,) bool: the parts that move when ``dofs`` change (their own joint's or an ancestor's)."""
    own = np.array([bool(set(PART_DOFS[p]) & set(np.asarray(dofs).tolist())) for p in range(N_PARTS)])
    moved = own.copy()
    for p in range(N_PARTS):  # parents come first in the part order
        if PART_PARENT[p] >= 0 and moved[PART_PARENT[p]]:
            moved[p] = True
    return moved


_TORSO_DOFS = set(PARTITION_DOFS["torso"])
#: The thighs and shins (PART_NAMES indices).
LEG_PARTS = tuple(PART_NAMES.index(name) for name in ("left_thigh", "left_shin", "right_thigh", "right_shin"))
#: Named indices: the root's height, the torso's yaw and pitch (pose DOFs), the head (a part).
ROOT_Z, YAW, PITCH = DOF_INDEX["root_z"], DOF_INDEX["torso_yaw"], DOF_INDEX["torso_pitch"]
HEAD_PART = PART_NAMES.index("head")
#: Each leg as (thigh, shin) part indices.
LEGS = tuple((PART_NAMES.index(f"{side}_thigh"), PART_NAMES.index(f"{side}_shin")) for side in ("left", "right"))


def _has_head(cells: np.ndarray, lo: np.ndarray, res: float, eye: np.ndarray) -> bool:
    """Our addition (still people): whether a cluster of cells ``(n, 3)`` (indices from the corner
    ``lo``, metres) has a head: its top STILL_HEAD_M is at most STILL_HEAD_RATIO as wide as its widest
    layer. Widths are measured across the line of sight from ``eye`` (x, y): along it the cells
    spread by the sensor's noise band."""
    xy = lo[:2] + (cells[:, :2] + 0.5) * res
    view = xy.mean(axis=0) - eye
    across = xy @ (np.array([-view[1], view[0]]) / max(float(np.linalg.norm(view)), 1e-9))
    layer = cells[:, 2] - cells[:, 2].min()
    n = int(layer.max()) + 1
    low, high = np.full(n, np.inf), np.full(n, -np.inf)
    np.minimum.at(low, layer, across)
    np.maximum.at(high, layer, across)
    widths = np.where(np.isfinite(low), high - low + res, 0.0)
    top = layer >= n - int(round(STILL_HEAD_M / res))
    head = float(across[top].max() - across[top].min()) + res
    return head <= STILL_HEAD_RATIO * float(widths.max())


class _Scorer:
    """One person's ``log_weight`` for one frame: ``-sigma`` (III-C.2) minus the pose prior.

    Partitioned searches move a few parts at a time; the other visible parts keep each particle's
    values through the partition's layers (resampling only copies particles). Those fixed parts are
    drawn once per distinct particle (:meth:`Likelihood.render_bases`) and every layer draws only the
    moving parts over them (:meth:`Likelihood.sigma_over`): the same sigma, several times faster.
    """

    def __init__(self, likelihood: Likelihood, shape: BodyShape, visible: np.ndarray, prior: float,
                 heading: float | None = None, heading_prior: float = 0.0, facing: float | None = None,
                 facing_prior: float = 0.0, floor_z: float = 0.0, floor_prior: float = 0.0):
        self.likelihood, self.shape, self.radii = likelihood, shape, shape.radii()
        self.floor_z, self.floor_prior = floor_z, floor_prior
        self.visible, self.prior = visible, prior
        self.heading, self.heading_prior = heading, heading_prior
        self.facing, self.facing_prior = facing, facing_prior
        self._dofs_key, self._bases, self._keys = None, None, {}

    def __call__(self, particles: np.ndarray, dofs: np.ndarray) -> np.ndarray:
        segments = forward_kinematics(particles, self.shape).segments
        moved = _moved_parts(dofs) & self.visible
        fixed = self.visible & ~moved
        if set(np.asarray(dofs).tolist()) <= _TORSO_DOFS:  # the whole body moves as one: coarse pixels place it
            fit = self.likelihood.coarse_sigma(segments, self.radii, self.visible)
        elif not fixed.any() or not moved.any():
            fit = self.likelihood.sigma(segments, self.radii, self.visible)
        else:
            fit = self.likelihood.sigma_over(*self._bases_for(particles, segments, dofs, fixed), segments, self.radii, moved)
        # our additions: limbs that draw no pixel (hidden behind the person's own body) cost nothing
        # in the paper's sigma and drift to extreme angles, a weak prior keeps them sane; the
        # cylinders look the same from the front and the back, and a walking person faces where
        # they walk, so while the label walks a prior on the yaw keeps the body from turning round;
        # otherwise a weak one prefers facing the cameras to facing away (a tie-breaker)
        log_w = -fit - self.prior * np.sum(particles[:, LIMB_DOFS] ** 2, axis=1)
        if self.heading is not None and self.heading_prior > 0:
            log_w = log_w - self.heading_prior * (1.0 - np.cos(particles[:, 3] - self.heading))
        elif self.heading is None and self.facing is not None and self.facing_prior > 0:
            log_w = log_w - self.facing_prior * (1.0 - np.cos(particles[:, 3] - self.facing))
        if self.floor_prior > 0:  # nothing of a body goes through the floor (a body sunk to its knees fits a label's top)
            log_w = log_w - self.floor_prior * floor_penetration(segments, self.radii, self.floor_z)
        return log_w

    def _bases_for(self, particles, segments, dofs, fixed):
        """The bases (fixed parts of each distinct particle) and each particle's base index."""
        # the fixed parts' segments depend on their own DOFs only (their ancestors are fixed too);
        # hidden parts' columns are not resampled, so they must not enter the key
        own = sorted(d for p in np.flatnonzero(fixed) for d in PART_DOFS[p])
        rows = np.ascontiguousarray(particles[:, own])
        keys = rows.view(np.dtype((np.void, rows.itemsize * rows.shape[1]))).ravel().tolist()  # each row's bytes
        dofs_key = np.asarray(dofs).tobytes()
        stale = dofs_key != self._dofs_key or not self._keys.keys() >= set(keys)
        if stale:  # the distinct rows, numbered in the order they first appear
            self._keys = {k: i for i, k in enumerate(dict.fromkeys(keys))}
        index = np.array([self._keys[k] for k in keys], dtype=np.int64)
        if stale:
            firsts = np.unique(index, return_index=True)[1]  # the first particle with each distinct row
            self._bases = self.likelihood.render_bases(segments[firsts], self.radii, fixed)
            self._dofs_key = dofs_key
        return self._bases, index


def floor_penetration(segments: np.ndarray, radii: np.ndarray, floor_z: float = 0.0) -> np.ndarray:
    """``(N,)`` sum over the parts of ``((floor_z - lowest point) / 0.1 m)**2`` where a part's lowest
    point (an end point less its radius there) is under the floor, for ``segments : (N, P, 2, 3)``."""
    lowest = np.minimum(segments[:, :, 0, 2] - radii[None, :, 0], segments[:, :, 1, 2] - radii[None, :, 1])
    under = np.maximum(floor_z - lowest, 0.0) / 0.1
    return np.sum(under * under, axis=1)


def floor_leg_angles(root_z: float, torso_pitch: float, shape: BodyShape, floor_z: float = 0.0) -> tuple[float, float]:
    """(hip flexion, knee flexion) rad that stand a leg on the floor under a pelvis at ``root_z``:
    the shin vertical, the thigh tilted forward from vertical just enough for the ankle to reach the
    floor (0 when standing tall, 90 degrees when the pelvis is a shin above the floor). The hip's
    flexion is relative to the torso, whose forward pitch tilts it back."""
    drop = root_z - floor_z - shape.ankle_height_m - shape.shin.length_m
    tilt = float(np.arccos(np.clip(drop / shape.thigh.length_m, 0.0, 1.0)))
    return tilt + float(torso_pitch), tilt


def surface_point(cameras, depth_m: dict, masks: dict, label_id: int) -> np.ndarray | None:
    """``(3,)`` world metres: the median of the label's measured points (its pixels back-projected), or None."""
    points = []
    for camera in cameras:
        depth = np.asarray(depth_m[camera.name])
        pick = (masks[camera.name] == label_id) & (depth > 0)
        if pick.any():
            local = camera.ray_map[pick] * depth[pick][:, None]
            xyz = np.column_stack([local, depth[pick]])
            points.append(xyz @ camera.T_world_camera[:3, :3].T + camera.T_world_camera[:3, 3])
    return np.median(np.concatenate(points), axis=0) if points else None


@dataclass(frozen=True, eq=False)
class _Lost:
    """A person whose label was lost: ID, last label centre (x, y) and velocity (m/s), when last seen (s), body."""

    person_id: int
    centre_xy: np.ndarray
    velocity_xy: np.ndarray
    seen_s: float
    shape: BodyShape


def active_dofs(searched: np.ndarray) -> np.ndarray:
    """The DOFs the filter estimates for the parts ``searched`` ((10,) bool), sorted. Without a limb
    among them the torso's yaw is left out and keeps its value: the torso is round and the head a
    round cone, so without a limb nothing in the image shows which way the body faces, and a
    searched yaw drifts (a person bent behind a table for 3 s came back facing away, left and right
    swapped; docs/decisions.md, "Restarted facing as before")."""
    active = np.array(sorted(d for p in np.flatnonzero(searched) for d in PART_DOFS[p]), dtype=np.intp)
    if not np.asarray(searched)[2:].any():
        active = active[active != YAW]
    return active


class PersonTracker:
    """The body model and its particle filter for one label; ``id`` is the person's (the label's, or
    a lost person's taken up again)."""

    def __init__(self, label: Label, cameras, config: TrackerConfig, rng: np.random.Generator, heading: float | None,
                 shape: BodyShape, surface: np.ndarray | None, fps: float = 30.0):
        """heading : walking direction (yaw, rad) or None; shape : the body (see :meth:`Tracker._body`);
        surface : the label's median measured point ``(3,)`` (see :func:`surface_point`) or None;
        fps : the recording's frame rate (for :data:`ASTRAY_S`)."""
        self.id, self.config, self.cameras = label.id, config, cameras
        self.probation: list | None = None  # agreements over the first second of a body built on a woken cluster
        self.probation_xy: np.ndarray | None = None
        self.astray_after_frames = max(1, int(round(ASTRAY_S * fps)))
        self.poor_after_frames = max(1, int(round(POOR_S * fps)))
        self.last_seen_s = 0.0
        self._tops: list[float] = []  # the label's top over the estimated head, recent frames (see grow)
        self._heights: list[float] = []  # measured standing heights of upright frames (see resize)
        self.size_window = max(1, int(round(SIZE_WINDOW_S * fps)))
        self.size_held = False
        self.heading, self.shape = heading, shape
        self._start(label, rng, surface)

    def _start(self, label: Label, rng, surface: np.ndarray | None, facing: float | None = None) -> None:
        """Place a standing pose at the label, facing where it walks, else ``facing`` (the yaw it had
        before it was paused, when it is started again), else the cameras."""
        config, cameras = self.config, self.cameras
        self.paused_frames = self.turned_frames = self.astray_frames = self.poor_frames = 0
        eye = np.mean([c.T_world_camera[:3, 3] for c in cameras], axis=0)
        # the paper starts at the label's centre of mass. The label's cells spread behind the
        # measured surface (the sensor noise bands), and its centre with them; the median measured
        # point of its pixels is the visible surface, and the body's axis is one torso radius behind it
        seen = label.centre_m if surface is None else surface
        towards = eye[:2] - seen[:2]
        towards /= max(np.linalg.norm(towards), 1e-9)
        root_xy = seen[:2] - self.shape.radii()[0, 0] * towards
        # facing: where the label walks to (people walk forwards), else where it faced before it was
        # paused (III-D's memory: a person bending behind a table has not turned round), else the cameras
        known = self.heading if self.heading is not None else facing
        yaw = known if known is not None else float(np.arctan2(towards[1], towards[0]))
        pose = neutral_pose((root_xy[0], root_xy[1], config.floor_z_m + self.shape.standing_pelvis_height_m), yaw)
        self.filter = ParticleFilter(_state_model(config.diffusion_scale), config.filter_settings())
        spread = DIFFUSION * config.diffusion_scale * 2.0
        spread[2] = 0.05
        spread[3] = 0.3 if known is not None else np.pi / 2  # unknown orientation: search it widely
        self.filter.init(pose, spread, rng)
        self.pose, self.centre = pose, label.centre_m.copy()
        self.visibility = PartVisibility(config.occlusion)
        self._unread = np.zeros(N_PARTS, dtype=bool)  # legs the depth did not read last frame (see _unread_legs)
        self.confidence = 0.0

    def step(self, label: Label, grid, depth_m: dict, masks: dict, rng, soft_ok: dict | None = None,
             unknown: dict | None = None, blank: dict | None = None) -> PersonEstimate:
        """One frame of this person. ``soft_ok`` and ``unknown``: camera name -> (H, W) bool (see
        :class:`~occlupose.hypotheses.RegionOfInterest`; None: everywhere and nowhere); ``blank``: the
        pixels with no reading, for OURS' occlusion test (see occlusion.spheres_seen: no measured
        surface stands in front of a part there; None: the paper's test)."""
        delta = np.zeros(3)
        delta[:2] = label.centre_m[:2] - self.centre[:2]  # III-D: move the estimate to the label's new centre
        self.centre = label.centre_m.copy()
        self.pose = self.pose.copy()
        self.pose[:3] += delta
        self.filter.translate((0, 1, 2), delta)
        if not self.config.handles_occlusion:  # the baselines estimate every part, seen or not
            state = VisibilityState(np.ones(N_PARTS, dtype=bool), np.zeros(N_PARTS, dtype=bool), False)
        else:
            state = self.visibility.update(self.pose, self.shape, grid, masks, label.id, blank)
        self.paused_frames = self.paused_frames + 1 if state.paused else 0
        # our addition: a body that has left its label (it followed a phantom, or the fragment it was
        # built from) explains someone else's pixels or none, paused or not; after ASTRAY_S, start again
        self.astray_frames = self.astray_frames + 1 if self._astray(label) else 0
        if self.paused_frames > self.config.reinit_after_frames or self.astray_frames > self.astray_after_frames:
            # our addition: lost, start again from the label
            self._start(label, rng, surface_point(grid.cameras, depth_m, masks, label.id), facing=float(self.pose[YAW]))
            state = self.visibility.update(self.pose, self.shape, grid, masks, label.id, blank)
        unread = np.zeros(N_PARTS, dtype=bool)
        if blank is not None and not state.paused:
            unread = self._unread_legs(depth_m)
            state = VisibilityState(state.visible & ~unread, state.reappeared | (self._unread & ~unread), False)
        self._unread = unread
        if not state.paused:
            likelihood = Likelihood.from_cameras(grid.cameras, [depth_m[c.name] for c in grid.cameras],
                                                 [masks[c.name] == label.id for c in grid.cameras], self.config.likelihood_params,
                                                 None if soft_ok is None else [soft_ok[c.name] for c in grid.cameras],
                                                 None if unknown is None else [unknown[c.name] for c in grid.cameras])
            eye = np.mean([c.T_world_camera[:2, 3] for c in self.cameras], axis=0)
            to_cameras = float(np.arctan2(eye[1] - self.pose[1], eye[0] - self.pose[0]))
            searched = self._searched_parts(state.visible)
            log_weight = _Scorer(likelihood, self.shape, searched, self.config.pose_prior, self.heading,
                                 self.config.heading_prior, to_cameras, self.config.facing_prior, self.config.floor_z_m,
                                 self.config.floor_prior)
            active = active_dofs(searched)
            widen = np.ones(N_DOF)
            for part in np.flatnonzero(state.reappeared):
                widen[list(PART_DOFS[part])] = self.config.occlusion.widen
            estimate = self.filter.step(log_weight, rng, active=active, widen=widen)
            self.pose = np.array(estimate.mean)
            if self.config.hidden_legs_on_floor:
                self._rest_hidden_legs(searched)
            self.confidence = likelihood.agreement(forward_kinematics(self.pose[None], self.shape).segments[0],
                                                   self.shape.radii(), state.visible)
            # our addition: the body faces away from where the label walks (front and back look
            # alike); after TURNED_FRAMES such frames, start again facing the walking direction
            turned = self.heading is not None and np.cos(self.pose[YAW] - self.heading) < -0.5
            self.turned_frames = self.turned_frames + 1 if turned else 0
            # our addition: a body that explains its pixels poorly for POOR_S is started again, its
            # facing searched afresh (the one it has may be what keeps it wrong)
            self.poor_frames = self.poor_frames + 1 if self.confidence < POOR_AGREEMENT else 0
            if self.turned_frames >= TURNED_FRAMES or self.poor_frames > self.poor_after_frames:
                self._start(label, rng, surface_point(grid.cameras, depth_m, masks, label.id))

        else:
            self.confidence = 0.0  # paused: the torso is hidden, nothing is estimated
        body = forward_kinematics(self.pose[None], self.shape)
        return PersonEstimate(self.id, body.joints[0], joint_visibility(state.visible), state.visible, self.pose.copy(),
                              self.confidence, state.paused, body.segments[0], self.shape.radii())

    def _unread_legs(self, depth_m: dict) -> np.ndarray:
        """Our addition: ``(N_PARTS,)`` bool, True for both parts of a leg more than half of whose
        spheres (thigh and shin together; the paper's share for hidden) fall on pixels with no
        reading, and more of them than on pixels that read the leg
        (:func:`~occlupose.occlusion.spheres_read`: dark trousers). Nothing hides such a leg, so the
        occlusion test calls it visible, but its pixels cost nothing wherever it is drawn (no reading
        where a surface was read before, see :class:`~occlupose.hypotheses.RegionOfInterest`) or the
        same everywhere: the depth cannot place it. Such a leg is treated as a hidden one: not
        searched, and (``hidden_legs_on_floor``) standing on the floor under the pelvis."""
        params = self.config.occlusion
        segments = forward_kinematics(self.pose[None], self.shape).segments
        spheres = part_spheres(segments, self.shape.radii(), params.spheres_per_part)[0]
        read, unread = spheres_read(spheres, self.cameras, depth_m)
        out = np.zeros(N_PARTS, dtype=bool)
        for leg in LEGS:
            n_unread = np.count_nonzero(unread[list(leg)])
            if n_unread > params.hidden_fraction * unread[list(leg)].size and n_unread > np.count_nonzero(read[list(leg)]):
                out[list(leg)] = True
        return out

    def _astray(self, label: Label) -> bool:
        """The pelvis is outside the label's (x, y) box widened by the torso's radius: the body does
        not stand in the cells it is meant to explain."""
        margin = float(self.shape.radii()[0, 0])
        xy = self.pose[:2]
        return bool(np.any(xy < label.bbox_min_m[:2] - margin) or np.any(xy > label.bbox_max_m[:2] + margin))

    def grow(self, label_id: int, labels: LabelFrame, box: GridBox, estimate: PersonEstimate) -> bool:
        """Our addition: a body built from a label that showed less than the person (they were seated,
        or cut in two) is too short for good; when the label's top over the estimated head (its
        cells within GROW_RADIUS_M of the head, horizontally: raised hands beside the head do not
        count) stays more than GROW_MARGIN_M above the body's standing height for HISTORY_FRAMES
        tracked frames, the body is scaled up to it (same build; at most MAX_HEIGHT_M) and the
        pelvis raised by its new leg length. Never shrinks. Returns whether it grew."""
        if estimate.paused or labels.volume.size == 0:
            self._tops.clear()
            return False
        cells = np.argwhere(labels.volume == label_id)
        res, origin = box.resolution_m, np.asarray(box.min_m)
        xy = origin[:2] + (cells[:, :2] + np.asarray(labels.offset[:2]) + 0.5) * res
        near = np.linalg.norm(xy - estimate.joints_m[0, :2], axis=1) <= GROW_RADIUS_M
        if not near.any():
            self._tops.clear()
            return False
        self._tops.append(float(origin[2] + (cells[near, 2].max() + labels.offset[2] + 1) * res))
        del self._tops[:-HISTORY_FRAMES]
        height = self.shape.standing_height_m
        shown = min(self._tops) - self.config.floor_z_m + 0.5 * res  # as Tracker._body measures a height
        if len(self._tops) < HISTORY_FRAMES or shown <= height + GROW_MARGIN_M or height >= MAX_HEIGHT_M:
            return False
        self._rescale(min(shown, MAX_HEIGHT_M))
        self._tops.clear()
        return True

    def _rescale(self, height_m: float) -> None:
        """The body made ``height_m`` tall (same build) and the pelvis moved by the change of its
        standing height, in the estimate and every particle."""
        pelvis = self.shape.standing_pelvis_height_m
        self.shape = self.shape.scaled(height_m / self.shape.standing_height_m)
        lift = np.array([self.shape.standing_pelvis_height_m - pelvis])
        self.pose = self.pose.copy()
        self.pose[ROOT_Z] += lift[0]
        self.filter.translate((ROOT_Z,), lift)

    def resize(self, cameras, depth_m: dict, masks: dict, label_id: int, estimate: PersonEstimate) -> bool:
        """Our addition: the body's height re-estimated, up or down, from what is seen while the person
        is upright (see the UPRIGHT_* and SIZE_* constants), until it is settled, then held: the
        first estimate comes from the label's first frames (:meth:`Tracker._body`), which show a
        fragment of a person who was still, seated or half hidden when first seen. The top of the
        head is measured on the depth pixels (the grid's cells would round it to 5 cm and widen it
        by their noise band). The build is kept (:meth:`BodyShape.scaled`) and the pelvis moved by
        the change of its standing height. Returns whether the body changed."""
        if self.size_held or estimate.paused or not estimate.parts_visible[HEAD_PART]:
            return False
        pose, joints = estimate.pose, estimate.joints_m
        floor = self.config.floor_z_m
        upright = (abs(pose[PITCH]) < UPRIGHT_PITCH_RAD
                   and pose[ROOT_Z] - floor >= UPRIGHT_PELVIS * self.shape.standing_pelvis_height_m
                   and max(joints[JOINT_INDEX["left_hand"], 2], joints[JOINT_INDEX["right_hand"], 2]) < joints[JOINT_INDEX["neck"], 2])
        if not upright:
            return False
        head = joints[JOINT_INDEX["head"]]
        tops = []
        for camera in cameras:
            h, w = camera.shape
            uv, z = camera.project(head[None])
            if not (z[0] > 0.1 and np.isfinite(uv).all()):
                continue
            reach = int(np.ceil(2.0 * (HEAD_REACH_M + 0.2) * max(camera.intrinsics.fx, camera.intrinsics.fy) / z[0]))
            r0, c0 = max(0, int(uv[0, 1]) - reach), max(0, int(uv[0, 0]) - reach)  # a window around the head
            r1, c1 = min(h, int(uv[0, 1]) + reach + 1), min(w, int(uv[0, 0]) + reach + 1)
            if r1 <= r0 or c1 <= c0:
                continue
            depth = np.asarray(depth_m[camera.name])[r0:r1, c0:c1]
            pick = (masks[camera.name][r0:r1, c0:c1] == label_id) & (depth > 0)
            if not pick.any():
                continue
            local = np.column_stack([camera.ray_map[r0:r1, c0:c1][pick] * depth[pick][:, None], depth[pick]])
            xyz = local @ camera.T_world_camera[:3, :3].T + camera.T_world_camera[:3, 3]
            near = np.linalg.norm(xyz[:, :2] - head[:2], axis=1) <= HEAD_REACH_M
            rows, cols = np.nonzero(pick)
            rows, cols = rows + r0, cols + c0
            cut = (rows[near].min(initial=h) <= 1 or rows[near].max(initial=0) >= h - 2
                   or cols[near].min(initial=w) <= 1 or cols[near].max(initial=0) >= w - 2)
            if np.count_nonzero(near) >= 5 and not cut:  # a head the image's edge cuts shows a lower top
                tops.append(float(xyz[near, 2].max()))  # the crown (a percentile of the head's points lies 2-3 cm under it)
        if not tops:
            return False
        self._heights.append(max(tops) - floor)
        del self._heights[:-self.size_window]
        if len(self._heights) < self.size_window:
            return False
        q1, measured, q3 = np.percentile(self._heights, [25, 50, 75])
        height = self.shape.standing_height_m
        target = float(np.clip(measured, MIN_HEIGHT_M, MAX_HEIGHT_M))
        changed = abs(target - height) > 0.01
        if changed:
            self._rescale(target)
        self.size_held = q3 - q1 <= SIZE_SPREAD_M
        return changed

    def _searched_parts(self, visible: np.ndarray) -> np.ndarray:
        """The parts the filter estimates: the visible ones (III-D), and, our option (``search_hidden_legs``,
        off by default), hidden legs while the person walks ("walking") or always ("always"): a
        stride is not a standing leg, and what the couch leaves of the legs, scored with the
        occlusion-aware pixels, can place them better than the floor rule does."""
        mode = self.config.hidden_legs_search
        searched = np.asarray(visible, dtype=bool).copy()
        if mode == "always" or (mode == "walking" and self.heading is not None):
            searched[list(LEG_PARTS)] = True
        return searched

    def _rest_hidden_legs(self, visible) -> None:
        """Our addition: a hidden leg is not estimated (III-D), and its last visible configuration
        (a walking stride) is wrong once the person sits down behind the table. Hidden legs are set
        to stand on the floor under the pelvis: the shin vertical, the thigh tilted forward just
        enough for the ankle to reach the floor (straight when standing, horizontal when seated)."""
        hip, knee = floor_leg_angles(self.pose[ROOT_Z], self.pose[PITCH], self.shape, self.config.floor_z_m)
        for thigh, shin in LEGS:
            dofs = list(PART_DOFS[thigh]) + list(PART_DOFS[shin])  # hip flexion, abduction, rotation; knee flexion
            if not visible[thigh]:
                self.pose[dofs] = [hip, 0.0, 0.0, knee]
                self.filter.set_columns(dofs, [hip, 0.0, 0.0, knee])
        self.pose = self.filter.model.limit(self.pose)

    def body_spheres(self) -> np.ndarray:
        segments = forward_kinematics(self.pose[None], self.shape).segments
        return part_spheres(segments, self.shape.radii(), self.config.occlusion.spheres_per_part)[0].reshape(-1, 4)


class Tracker:
    """Stages 1-3 over a stream of frames from fixed, calibrated cameras."""

    def __init__(self, cameras, box: GridBox, config: TrackerConfig = TrackerConfig(), seed: int = 0, fps: float = 30.0):
        if not isinstance(config, TrackerConfig):
            raise ValueError(f"Expected config a TrackerConfig, got {type(config).__name__}")
        if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not 0 < fps <= 10000:
            raise ValueError(f"Expected fps in (0, 10000] (the recording's frame rate), got {fps!r}")
        self.config, self.fps = config, float(fps)
        self.segmenter = Segmenter(cameras, box, config.grid, config.labelling)
        self.rng = np.random.default_rng(seed)
        self.people: dict[int, PersonTracker] = {}
        self._centres: dict[int, list] = {}  # recent label centres, for the walking direction
        self._lost: dict[int, _Lost] = {}  # people whose label is gone, by person ID (see _reidentify)
        self._labels: LabelFrame | None = None
        self._frames = 0
        self._seeds: list = []  # (x, y) centre and time of clusters woken as still people, not yet a person
        self._not_people: dict[int, float] = {}  # labels of woken clusters a body did not explain: when (s)
        self._rejected: list[np.ndarray] = []  # where they were (x, y): not woken again
        self._background: dict[str, np.ndarray] = {}  # per camera, sampled pixels that have measured a static surface

    @property
    def last_labels(self) -> LabelFrame | None:
        """Stage 2's labels and masks of the last frame :meth:`step` ran on (None before the first; for viewers)."""
        return self._labels

    def step(self, depth_m: dict, index: int = 0, timestamp_s: float = 0.0) -> FrameEstimate:
        seg = self.segmenter.step(depth_m, index, timestamp_s)  # III-A and III-B
        self._labels = seg.labels
        grid, labels = self.segmenter.grid, seg.labels
        t0 = time.perf_counter()
        estimates, unknown, blank = [], None, None
        static = self._static_lookup(grid, depth_m)
        soft_ok = None if static is None or not self.config.likelihood.soft_silhouette else {
            name: ~lab for name, lab in static.items()}
        for label in labels.labels:
            history = self._centres.setdefault(label.id, [])
            history.append(self._observe(label, grid.cameras, timestamp_s))
            del history[:-HISTORY_FRAMES]
            if label.id in self._not_people and timestamp_s - self._not_people[label.id] > 1.0:
                del self._not_people[label.id]  # settled, and still moving a second later: motion makes it a candidate again
            if label.id in self._not_people or (label.id not in self.people and not self._formed(history)):
                continue  # not a person (yet): too small, still forming, or not seen long enough to tell where it walks
            if label.id not in self.people:
                self.people[label.id] = self._new_person(label, history, grid, depth_m, labels, timestamp_s)
                self._claim_seed(self.people[label.id], label, timestamp_s)
            person = self.people[label.id]
            person.last_seen_s = timestamp_s
            person.heading = self._heading(history)
            if blank is None and (self.config.handles_occlusion or self.config.likelihood_params.occlusion_aware):
                blank = {c.name: np.asarray(depth_m[c.name]) <= 0 for c in grid.cameras}
                if self.config.likelihood_params.occlusion_aware:
                    unknown = {c.name: self._unknown(c, blank[c.name]) for c in grid.cameras}
            estimates.append(person.step(label, grid, depth_m, labels.masks, self.rng, soft_ok, unknown,
                                         blank if self.config.handles_occlusion else None))
            if self._reject_seeded(person, label, estimates[-1], timestamp_s):
                estimates.pop()
                grid.settle(self._label_cells(labels, label.id, grid.box))  # not a person: background again, now
                continue
            if self.config.body_height_m is None:
                person.resize(grid.cameras, depth_m, labels.masks, label.id, estimates[-1])
                if self.config.grow_body and not person.size_held:
                    person.grow(label.id, labels, grid.box, estimates[-1])
        for gone in set(self.people) - set(self.segmenter.labeller.tracker.active_ids):
            self._lose(self.people.pop(gone), self._centres.get(gone, []))
        for gone in set(self._centres) - set(self.segmenter.labeller.tracker.active_ids):
            del self._centres[gone]
        if self.config.hold_still_people:
            for person in self.people.values():
                spheres = person.body_spheres()
                grid.hold_moving(spheres[:, :3], spheres[:, 3] + grid.box.resolution_m)
        period = max(1, int(round(self.fps)))
        if self.config.find_still_people and self.config.handles_occlusion and self._frames % period == period // 2:
            self._seed_still_people(grid, labels, timestamp_s)
        self._frames += 1
        seconds = {"stage1": seg.stage1_s, "stage2": seg.stage2_s, "stage3": time.perf_counter() - t0}
        return FrameEstimate(index, timestamp_s, tuple(estimates), seconds)

    # ------------------------------------------------------------------ still people (our addition)
    def _seed_still_people(self, grid, labels: LabelFrame, timestamp_s: float) -> int:
        """The paper finds people by motion only, so a person standing or seated still from the first
        frame is background. Every second: the static cells above the floor, away from every label,
        in connected clusters (26 neighbours); a cluster shaped like a person standing or seated (see
        the STILL_* constants: it reaches the floor, its top is at a person's height, it is no wider
        than a person with arms out, it has a person's cells) is woken (its cells turn MOVING) so that
        stage 2 labels it and a body is built on it (a small label of a few moving cells on the
        person, a hand, joins it); the body must then explain it
        (:meth:`_reject_seeded`). Returns the number of clusters woken."""
        from scipy import ndimage

        box, cfg = grid.box, self.config
        res, origin = box.resolution_m, np.asarray(box.min_m)
        k_lo = max(0, int(np.ceil((cfg.floor_z_m + STILL_FLOOR_GAP_M - origin[2]) / res)))
        k_hi = min(box.shape[2], int(np.floor((cfg.floor_z_m + MAX_HEIGHT_M + 0.3 - origin[2]) / res)))
        if k_hi <= k_lo:
            return 0
        static = np.asarray(grid.state)[:, :, k_lo:k_hi] == STATIC
        for label in labels.labels:  # a person's label, or one big enough to become one: theirs
            if label.id not in self.people and label.n_cells < cfg.min_person_cells:
                continue  # a small label (a still person's hand moving) joins the woken cluster
            i0 = np.floor((label.bbox_min_m[:2] - 0.3 - origin[:2]) / res).astype(int).clip(0)
            i1 = np.ceil((label.bbox_max_m[:2] + 0.3 - origin[:2]) / res).astype(int).clip(0)
            static[i0[0]:i1[0], i0[1]:i1[1]] = False
        components, n = ndimage.label(static, structure=np.ones((3, 3, 3), dtype=bool))
        if n == 0:
            return 0
        sizes = np.bincount(components.ravel())
        woken = 0
        eye = np.mean([c.T_world_camera[:2, 3] for c in grid.cameras], axis=0)
        for index, where in enumerate(ndimage.find_objects(components), start=1):
            if where is None or sizes[index] < cfg.min_person_cells:
                continue
            lo = origin + np.array([where[0].start, where[1].start, where[2].start + k_lo]) * res
            hi = origin + np.array([where[0].stop, where[1].stop, where[2].stop + k_lo]) * res
            bottom, top, sides = lo[2] - cfg.floor_z_m, hi[2] - cfg.floor_z_m, hi[:2] - lo[:2]
            if bottom > STILL_BOTTOM_M or not STILL_TOP_M <= top <= MAX_HEIGHT_M + 1.5 * res or sides.max() > STILL_SIDE_M:
                continue
            mine = components[where] == index
            if not _has_head(np.argwhere(mine), lo, res, eye):
                continue
            centre = 0.5 * (lo[:2] + hi[:2])
            if any(np.linalg.norm(centre - spot) < 0.5 for spot in self._rejected):
                continue
            cells = np.zeros(box.shape, dtype=bool)
            cells[:, :, k_lo:k_hi][where] = mine
            grid.wake(cells)
            self._seeds.append((centre, timestamp_s))
            woken += 1
        return woken

    @staticmethod
    def _label_cells(labels: LabelFrame, label_id: int, box: GridBox) -> np.ndarray:
        """(nx, ny, nz) bool: the cells of one label."""
        cells = np.zeros(box.shape, dtype=bool)
        if labels.volume.size:
            o = labels.offset
            a, b, c = labels.volume.shape
            cells[o[0]:o[0] + a, o[1]:o[1] + b, o[2]:o[2] + c] = labels.volume == label_id
        return cells

    def _claim_seed(self, person: "PersonTracker", label: Label, timestamp_s: float) -> None:
        """A person just formed on a woken cluster is on probation (:meth:`_reject_seeded`)."""
        self._seeds = [(c, t) for c, t in self._seeds if timestamp_s - t <= 2.0]
        for k, (centre, _) in enumerate(self._seeds):
            if np.linalg.norm(label.centre_m[:2] - centre) < 0.5:
                person.probation = []
                person.probation_xy = centre
                del self._seeds[k]
                return

    def _reject_seeded(self, person: "PersonTracker", label: Label, estimate: PersonEstimate, timestamp_s: float = 0.0) -> bool:
        """A body built on a woken cluster that does not explain it as a person over its first second
        of frames not paused (median agreement under STILL_AGREEMENT: a cupboard, a lamp) is dropped,
        its label is not taken for a person for a second (the tracker settles its cells: static
        again), and the place is not woken again. Returns whether it was dropped."""
        if person.probation is None or estimate.paused:  # paused: nothing estimated, nothing to judge
            return False
        person.probation.append(estimate.confidence)
        if len(person.probation) < max(1, int(round(self.fps))):
            return False
        keep = float(np.median(person.probation)) >= STILL_AGREEMENT
        if not keep:
            self._not_people[label.id] = timestamp_s
            self._rejected.append(np.asarray(person.probation_xy))
            del self.people[label.id]
        person.probation = None
        return not keep

    def _new_person(self, label: Label, history, grid, depth_m, labels: LabelFrame, timestamp_s: float) -> "PersonTracker":
        """A body for a label just taken for a person: a person lost nearby keeps their ID and body."""
        lost = self._reidentify(label, {other.id for other in labels.labels}, timestamp_s)
        shape = self._body(history) if lost is None else lost.shape
        person = PersonTracker(label, grid.cameras, self.config, self.rng, self._heading(history), shape,
                               surface_point(grid.cameras, depth_m, labels.masks, label.id), self.fps)
        if lost is not None:
            person.id = lost.person_id
        return person

    def _lose(self, person: "PersonTracker", history) -> None:
        """Remember a person whose label is gone (see :meth:`_reidentify`)."""
        self._lost[person.id] = self._as_lost(person, history)

    def _as_lost(self, person: "PersonTracker", history) -> "_Lost":
        """Where a person was last seen, how fast their label walked (over its last person-sized frames), their body."""
        rows = [row for row in history if row[4] >= self.config.min_person_cells][-HEADING_FRAMES:]
        return _Lost(person.id, person.centre[:2].copy(), self._velocity(rows), person.last_seen_s, person.shape)

    def _reidentify(self, label: Label, present: set, timestamp_s: float) -> "_Lost | None":
        """Two people crossing: the one behind is hidden, their label is lost, and a new label forms
        when they come out. The candidates are the people lost within ``reid_window_s`` and those whose
        label is missing from this frame (stage 2 keeps a missing label for a while); the one nearest to
        the new label, if within ``reid_gate_m`` of where they were heading (walking on for at most
        1 s), is taken for it, and a missing label's body is ended."""
        window = self.config.reid_window_s
        self._lost = {k: v for k, v in self._lost.items() if timestamp_s - v.seen_s <= window}
        candidates = [(None, lost) for lost in self._lost.values()]
        candidates += [(key, self._as_lost(person, self._centres.get(key, []))) for key, person in self.people.items()
                       if key not in present and timestamp_s - person.last_seen_s <= window]
        best, best_distance = None, self.config.reid_gate_m
        for key, lost in candidates:
            ahead = lost.centre_xy + lost.velocity_xy * min(timestamp_s - lost.seen_s, 1.0)
            distance = float(np.linalg.norm(label.centre_m[:2] - ahead))
            if distance <= best_distance:
                best, best_distance = (key, lost), distance
        if best is None:
            return None
        key, lost = best
        if key is None:
            del self._lost[lost.person_id]
        else:
            del self.people[key]
        return lost

    @property
    def _stride(self) -> int:
        """The pixels the likelihoods sample: every gcd(subsample, coarse_subsample)."""
        params = self.config.likelihood
        return math.gcd(params.subsample, params.coarse_subsample)

    def _static_lookup(self, grid, depth_m: dict) -> dict | None:
        """Camera name -> ``(H, W)`` bool: pixels whose measured point lies in a STATIC grid cell (or
        outside the grid), or that have no reading; only the pixels the likelihoods sample are looked
        up (:attr:`_stride`), the others are True and never read. Its complement is where our soft
        silhouette may count a depth match (a body must not be rewarded for lying on the couch).
        Also records, per sampled pixel, whether it has ever measured a static surface (see
        :meth:`_unknown`). None when neither extension is on (the baselines)."""
        if not (self.config.likelihood.soft_silhouette or self.config.likelihood_params.occlusion_aware):
            return None
        s, out = self._stride, {}
        for camera in grid.cameras:
            depth = depth_m[camera.name]
            lab = label_image(camera, depth, grid.box, grid.state, stride=s, outside=STATIC) == STATIC
            seen = self._background.setdefault(camera.name, np.zeros(lab[::s, ::s].shape, dtype=bool))
            seen |= lab[::s, ::s] & (np.asarray(depth)[::s, ::s] > 0)
            out[camera.name] = lab
        return out

    def _unknown(self, camera, blank) -> np.ndarray:
        """Our addition: ``(H, W)`` bool, of the pixels that read nothing now (``blank``), those that
        have measured a static surface before (the sampled pixel nearest to each). Nothing there is
        known to be in front of that surface, and the sensor reads the surface when nothing is:
        something it cannot read (dark or shiny clothing) may be there, so a part rendered on it costs
        nothing (hypotheses: it cannot tell); a pixel that has never read anything (space beyond the
        sensor's range) keeps the paper's mismatch."""
        s, seen = self._stride, self._background[camera.name]
        h, w = camera.shape
        return blank & seen.repeat(s, axis=0).repeat(s, axis=1)[:h, :w]

    @staticmethod
    def _observe(label: Label, cameras, timestamp_s: float) -> np.ndarray:
        """What the first frames tell of a label: (x, y) centre, top height, width across the cameras' view,
        cells, and the frame's timestamp."""
        eye = np.mean([c.T_world_camera[:2, 3] for c in cameras], axis=0)
        view = label.centre_m[:2] - eye
        view /= max(np.linalg.norm(view), 1e-9)
        extent = label.bbox_max_m[:2] - label.bbox_min_m[:2]
        across = abs(extent[0] * view[1]) + abs(extent[1] * view[0])  # the box's extent across the line of sight
        return np.array([label.centre_m[0], label.centre_m[1], label.bbox_max_m[2], across, label.n_cells, timestamp_s])

    def _velocity(self, rows) -> np.ndarray:
        """(x, y) m/s of the label's centre from the first of ``rows`` (:meth:`_observe`) to the last: over
        their timestamps, so frames a live source dropped count as the time they took; over the frame
        count at ``fps`` when the timestamps do not increase (a caller that gives none)."""
        if len(rows) < 2:
            return np.zeros(2)
        moved, elapsed = rows[-1][:2] - rows[0][:2], rows[-1][5] - rows[0][5]
        return moved / elapsed if elapsed > 0 else moved / (len(rows) - 1) * self.fps

    def _formed(self, history) -> bool:
        """A label is taken for a person once it has held at least ``min_person_cells`` cells for
        HEADING_FRAMES frames without growing by more than 15 % over them: a label still forming (a
        person who stood in the first frame turns "moving" cell by cell as they leave) has a centre
        and a walking direction that mislead the start."""
        cells = [row[4] for row in history[-HEADING_FRAMES:]]
        return (len(cells) >= HEADING_FRAMES and min(cells) >= self.config.min_person_cells
                and cells[-1] <= 1.15 * cells[0])

    def _body(self, history) -> BodyShape:
        """The body: the configuration's dimensions, else the label's over the first frames in which it
        is big enough to be a person: the median top above the floor plus half a cell, and the
        narrowest width across the line of sight less the arms at the sides (2 x 5 cm), kept
        within 15 % of the average build for that height (a walking label is widened by the stride
        and the arms' swing, so its width is a loose cue)."""
        rows = np.array(history)
        rows = rows[rows[:, 4] >= self.config.min_person_cells]
        height = self.config.body_height_m
        if height is None:
            height = float(np.clip(np.median(rows[:, 2]) - self.config.floor_z_m + 0.5 * self.segmenter.grid.box.resolution_m,
                                   MIN_HEIGHT_M, MAX_HEIGHT_M))
        width = self.config.body_width_m
        if width is None:
            average = SHOULDER_BREADTH_FRACTION * height
            width = float(np.clip(rows[:, 3].min() - 2 * ARM_WIDTH_M, 0.85 * average, 1.15 * average))
        return BodyShape.from_dimensions(height, width)

    def _heading(self, history) -> float | None:
        """Walking direction (yaw, rad) of a label over the last frames, or None below 0.3 m/s or
        when the label's top has moved by more than a cell and a half over the last HISTORY_FRAMES
        (people sit down backwards)."""
        rows = [row for row in history if row[4] >= self.config.min_person_cells]  # a label still forming moves oddly
        if len(rows) < HEADING_FRAMES:
            return None
        tops = [row[2] for row in rows]
        if max(tops) - min(tops) > 0.075:  # the head goes down or up by 2 cells: sitting down (backwards) or standing up
            return None
        rows = rows[-HEADING_FRAMES:]
        step = (rows[-1][:2] - rows[0][:2]) / (len(rows) - 1)
        return float(np.arctan2(step[1], step[0])) if np.linalg.norm(self._velocity(rows)) > 0.3 else None

    def run(self, frames):
        for frame in frames:
            yield self.step(frame.depth_m, frame.index, frame.timestamp_s)
