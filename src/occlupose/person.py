"""One person's body and particle filter, frame by frame (paper III-C and III-D): move the last pose
to the label's new centre, test which parts are visible through the grid, run the filter over the
visible tree, estimate. The rules of the person's life around it (when to start again, the body's
size) are in :mod:`occlupose.lifecycle`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .body import (LEGS, ROOT_XYZ, TORSO_PART, N_DOF, N_PARTS, PART_DOFS, PITCH, ROOT_Z, YAW, BodyShape,
                   forward_kinematics, neutral_pose, part_spheres)
from .filters import ParticleFilter
from .hypotheses import Likelihood
from .labelling import Label
from .lifecycle.recovery import Recovery, astray
from .lifecycle.sizing import BodySize
from .occlusion import PartVisibility, VisibilityState, joint_visibility, spheres_read
from .pose import PersonPose
from .scoring import DIFFUSION, Scorer, active_dofs, state_model

if TYPE_CHECKING:
    from .tracker import TrackerConfig

__all__ = ["PersonTracker", "label_points", "surface_point", "floor_leg_angles", "label_crown", "CROWN_REACH_M"]

#: How far (horizontally, metres) from the pelvis the label's points may lie and count for its crown: an
#: upright person's crown is within a head radius of the pelvis's vertical, a bending one's highest
#: point (the back) within the torso's length; 0.3 m also allows for the estimate being a torso radius off.
CROWN_REACH_M = 0.3


def floor_leg_angles(root_z: float, torso_pitch: float, shape: BodyShape, floor_z: float = 0.0) -> tuple[float, float]:
    """(hip flexion, knee flexion) rad that stand a leg on the floor under a pelvis at ``root_z``:
    the shin vertical, the thigh tilted forward from vertical just enough for the ankle to reach the
    floor (0 when standing tall, 90 degrees when the pelvis is a shin above the floor). The hip's
    flexion is relative to the torso, whose forward pitch tilts it back."""
    drop = root_z - floor_z - shape.ankle_height_m - shape.shin.length_m
    tilt = float(np.arccos(np.clip(drop / shape.thigh.length_m, 0.0, 1.0)))
    return tilt + float(torso_pitch), tilt


def nearest_depth_m(cameras, point_world) -> float:
    """The smallest z-depth (m) of ``point_world : (3,)`` over the cameras it is in front of; 0 when none."""
    depths = [float(c.camera_from_world(point_world)[2]) for c in cameras]
    return min((d for d in depths if d > 0), default=0.0)


def label_points(cameras, depth_m: dict, masks: dict, label_id: int) -> np.ndarray:
    """``(n, 3)`` world metres: the label's measured pixels back-projected, over all cameras."""
    points = [np.empty((0, 3))]
    for camera in cameras:
        depth = np.asarray(depth_m[camera.name])
        pick = (masks[camera.name] == label_id) & (depth > 0)
        if pick.any():
            local = camera.ray_map[pick] * depth[pick][:, None]
            xyz = np.column_stack([local, depth[pick]])
            points.append(xyz @ camera.T_world_camera[:3, :3].T + camera.T_world_camera[:3, 3])
    return np.concatenate(points)


def surface_point(cameras, depth_m: dict, masks: dict, label_id: int) -> np.ndarray | None:
    """``(3,)`` world metres: the median of the label's measured points (:func:`label_points`), or None."""
    points = label_points(cameras, depth_m, masks, label_id)
    return np.median(points, axis=0) if len(points) else None


def label_crown(cameras, depth_m: dict, masks: dict, label_id: int, xy, reach_m: float = CROWN_REACH_M) -> float | None:
    """The highest point (metres, world z) the label's measured points (:func:`label_points`) show
    within ``reach_m`` of ``xy`` horizontally: the 99th percentile of their heights (a stray pixel at
    the silhouette's edge does not set it), or None with fewer than 20 such points."""
    points = label_points(cameras, depth_m, masks, label_id)
    heights = points[np.sum((points[:, :2] - np.asarray(xy)[None, :2]) ** 2, axis=1) <= reach_m * reach_m, 2]
    return float(np.percentile(heights, 99)) if heights.size >= 20 else None


class PersonTracker:
    """The body model and its particle filter for one label; ``id`` is the person's (the label's, or
    a lost person's taken up again)."""

    def __init__(self, label: Label, cameras, config: TrackerConfig, rng: np.random.Generator, heading: float | None,
                 shape: BodyShape, surface: np.ndarray | None, fps: float = 30.0):
        """heading : walking direction (yaw, rad) or None; shape : the body (see :func:`~occlupose.lifecycle.sizing.initial_body`);
        surface : the label's median measured point ``(3,)`` (see :func:`surface_point`) or None;
        fps : the recording's frame rate (for the recovery rules and the size window)."""
        self.id, self.config, self.cameras = label.id, config, cameras
        self.probation: list | None = None  # agreements over the first second of a body built on a woken cluster
        self.probation_xy: np.ndarray | None = None
        self.recovery = Recovery(config.reinit_after_frames, fps)
        self.size = BodySize(config.floor_z_m, fps)
        self.last_seen_s = 0.0
        self.heading, self.shape = heading, shape
        self._start(label, rng, surface)

    def _start(self, label: Label, rng, surface: np.ndarray | None, facing: float | None = None) -> None:
        """Place a standing pose at the label, facing where it walks, else ``facing`` (the yaw it had
        before it was paused, when it is started again), else the cameras."""
        config, cameras = self.config, self.cameras
        self.recovery.reset()
        eye = np.mean([c.T_world_camera[:3, 3] for c in cameras], axis=0)
        # the paper starts at the label's centre of mass. The label's cells spread behind the
        # measured surface (the sensor noise bands), and its centre with them; the median measured
        # point of its pixels is the visible surface, and the body's axis is one torso radius behind it
        seen = label.centre_m if surface is None else surface
        towards = eye[:2] - seen[:2]
        towards /= max(np.linalg.norm(towards), 1e-9)
        root_xy = seen[:2] - self.shape.radii()[TORSO_PART, 0] * towards
        # facing: where the label walks to (people walk forwards), else where it faced before it was
        # paused (III-D's memory: a person bending behind a table has not turned round), else the cameras
        known = self.heading if self.heading is not None else facing
        yaw = known if known is not None else float(np.arctan2(towards[1], towards[0]))
        pose = neutral_pose((root_xy[0], root_xy[1], config.floor_z_m + self.shape.standing_pelvis_height_m), yaw)
        self.filter = ParticleFilter(state_model(), config.filter_settings())
        spread = DIFFUSION * 2.0
        spread[ROOT_Z] = 0.05
        spread[YAW] = 0.3 if known is not None else np.pi / 2  # unknown orientation: search it widely
        self.filter.init(pose, spread, rng)
        self.pose, self.centre = pose, label.centre_m.copy()
        self.visibility = PartVisibility(config.occlusion)
        self._unread = np.zeros(N_PARTS, dtype=bool)  # legs the depth did not read last frame (see _unread_legs)
        self.confidence = 0.0

    def step(self, label: Label, grid, depth_m: dict, masks: dict, rng, soft_ok: dict | None = None,
             unknown: dict | None = None, blank: dict | None = None) -> PersonPose:
        """One frame of this person. ``soft_ok`` and ``unknown``: camera name -> (H, W) bool (see
        :class:`~occlupose.raycast.RegionOfInterest`; None: everywhere and nowhere); ``blank``: the
        pixels with no reading, for OURS' occlusion test (see occlusion.spheres_seen: no measured
        surface stands in front of a part there; None: the paper's test)."""
        delta = np.zeros(3)
        delta[:2] = label.centre_m[:2] - self.centre[:2]  # III-D: move the estimate to the label's new centre
        self.centre = label.centre_m.copy()
        self.pose = self.pose.copy()
        self.pose[list(ROOT_XYZ)] += delta
        self.filter.translate(ROOT_XYZ, delta)
        if not self.config.handles_occlusion:  # the baselines estimate every part, seen or not
            state = VisibilityState(np.ones(N_PARTS, dtype=bool), np.zeros(N_PARTS, dtype=bool), False)
        else:
            state = self.visibility.update(self.pose, self.shape, grid, masks, label.id, blank)
        # our addition (lifecycle.recovery): paused too long, or astray (the body left its label), start again
        if self.recovery.lost(state.paused, astray(self.pose, float(self.shape.radii()[TORSO_PART, 0]), label)):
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
            searched = np.array(state.visible, dtype=bool)  # III-D: the filter estimates the visible parts
            crown = label_crown(self.cameras, depth_m, masks, label.id, self.pose[:2]) if self.config.crown_prior > 0 else None
            log_weight = Scorer(likelihood, self.shape, searched, self.config.pose_prior, self.heading,
                                 self.config.heading_prior, to_cameras, self.config.facing_prior, self.config.floor_z_m,
                                 self.config.floor_prior, crown, self.config.crown_prior)
            active = active_dofs(searched)
            widen = np.ones(N_DOF)
            for part in np.flatnonzero(state.reappeared):
                widen[list(PART_DOFS[part])] = self.config.occlusion.widen
            estimate = self.filter.step(log_weight, rng, active=active, widen=widen)
            self.pose = np.array(estimate.mean)
            if self.config.hidden_legs_on_floor:
                self._rest_hidden_legs(searched)
            # judged against the sensor's own depth error at the person's range (a far Kinect v1 reads in 12 cm steps)
            tolerance = float(grid.config.observation.error_m(nearest_depth_m(grid.cameras, self.pose[:3])))
            self.confidence = likelihood.agreement(forward_kinematics(self.pose[None], self.shape).segments[0],
                                                   self.shape.radii(), state.visible, tolerance)
            # our addition (lifecycle.recovery): facing away from where it walks, or explaining its
            # pixels poorly: start again
            if self.recovery.wrong(float(self.pose[YAW]), self.heading, self.confidence):
                self._start(label, rng, surface_point(grid.cameras, depth_m, masks, label.id))

        else:
            self.confidence = 0.0  # paused: the torso is hidden, nothing is estimated
        body = forward_kinematics(self.pose[None], self.shape)
        return PersonPose(self.id, body.joints[0], joint_visibility(state.visible), self.pose.copy(), self.confidence,
                          state.paused, state.visible, body.segments[0], self.shape.radii())

    def _unread_legs(self, depth_m: dict) -> np.ndarray:
        """Our addition: ``(N_PARTS,)`` bool, True for both parts of a leg more than half of whose
        spheres (thigh and shin together; the paper's share for hidden) fall on pixels with no
        reading, and more of them than on pixels that read the leg
        (:func:`~occlupose.occlusion.spheres_read`: dark trousers). Nothing hides such a leg, so the
        occlusion test calls it visible, but its pixels cost nothing wherever it is drawn (no reading
        where a surface was read before, see :class:`~occlupose.raycast.RegionOfInterest`) or the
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

    def rescale(self, height_m: float) -> None:
        """The body made ``height_m`` tall (same build) and the pelvis moved by the change of its
        standing height, in the estimate and every particle."""
        pelvis = self.shape.standing_pelvis_height_m
        self.shape = self.shape.scaled(height_m / self.shape.standing_height_m)
        lift = np.array([self.shape.standing_pelvis_height_m - pelvis])
        self.pose = self.pose.copy()
        self.pose[ROOT_Z] += lift[0]
        self.filter.translate((ROOT_Z,), lift)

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
