"""Stage 3's state model and scoring (paper III-C): the motion model the filters diffuse with, and the
log-weight of a particle, the paper's ``-sigma`` (III-C.2, :mod:`occlupose.hypotheses`) minus our
priors (rest pose, facing, floor, crown).
"""

from __future__ import annotations

import numpy as np

from .body import (DOF_LIMITS, HEAD_PART, LIMB_DOFS, N_PARTS, PART_DOFS, PART_PARENT, PARTITION_DOFS, PERIODIC_DOFS,
                   YAW, BodyShape, forward_kinematics)
from .compiled_search import CompiledViews, search_stage
from .filters import StateModel
from .hypotheses import Likelihood

__all__ = ["DIFFUSION", "state_model", "moved_parts", "Scorer", "floor_penetration", "crown_shortfall", "CROWN_MARGIN_M", "active_dofs"]

#: Per-DOF diffusion standard deviation per frame (metres, radians): root 3 cm, torso 0.06 rad,
#: head 0.12, shoulders 0.15, elbows 0.2, hips 0.12, knees 0.15.
DIFFUSION = np.array([0.03] * 3 + [0.06] * 3 + [0.12] * 3 + ([0.15] * 3 + [0.2]) * 2 + ([0.12] * 3 + [0.15]) * 2)


def state_model() -> StateModel:
    """The motion model of the three methods: DIFFUSION, the partitions in kinematic order, the limits."""
    order = ("torso", "head", "left_arm", "right_arm", "left_leg", "right_leg")
    partitions = tuple((name, np.array(PARTITION_DOFS[name])) for name in order)
    return StateModel(DIFFUSION.copy(), partitions, DOF_LIMITS[:, 0], DOF_LIMITS[:, 1], PERIODIC_DOFS)


def moved_parts(dofs) -> np.ndarray:
    """(N_PARTS,) bool: the parts that move when ``dofs`` change (their own joint's or an ancestor's)."""
    own = np.array([bool(set(PART_DOFS[p]) & set(np.asarray(dofs).tolist())) for p in range(N_PARTS)])
    moved = own.copy()
    for p in range(N_PARTS):  # parents come first in the part order
        if PART_PARENT[p] >= 0 and moved[PART_PARENT[p]]:
            moved[p] = True
    return moved


class Scorer:
    """One person's ``log_weight`` for one frame: ``-sigma`` (III-C.2) minus the pose prior.

    Partitioned searches move a few parts at a time; the other visible parts keep each particle's
    values through the partition's layers (resampling only copies particles). Those fixed parts are
    drawn once per distinct particle (:meth:`Likelihood.render_bases`) and every layer draws only the
    moving parts over them (:meth:`Likelihood.sigma_over`): the same sigma, several times faster.
    """

    def __init__(self, likelihood: Likelihood, shape: BodyShape, visible: np.ndarray, prior: float,
                 heading: float | None = None, heading_prior: float = 0.0, facing: float | None = None,
                 facing_prior: float = 0.0, floor_z: float = 0.0, floor_prior: float = 0.0,
                 crown_z: float | None = None, crown_prior: float = 0.0):
        self.likelihood, self.shape, self.radii = likelihood, shape, shape.radii()
        self.floor_z, self.floor_prior = floor_z, floor_prior
        self.crown_z, self.crown_prior = crown_z, crown_prior
        self.visible, self.prior = visible, prior
        self.heading, self.heading_prior = heading, heading_prior
        self.facing, self.facing_prior = facing, facing_prior
        self._dofs_key, self._bases, self._keys, self._views = None, None, {}, None

    def __call__(self, particles: np.ndarray, dofs: np.ndarray) -> np.ndarray:
        segments = forward_kinematics(particles, self.shape).segments
        moved, fixed = self._split(dofs)
        if not fixed.any() or not moved.any():  # the torso's partition moves every part
            fit = self.likelihood.sigma(segments, self.radii, self.visible)
        else:
            fit = self.likelihood.sigma_over(*self._bases_for(particles, segments, dofs, fixed), segments, self.radii, moved)
        # our additions: limbs that draw no pixel (hidden behind the person's own body) cost nothing
        # in the paper's sigma and drift to extreme angles, a weak prior keeps them sane; the
        # cylinders look the same from the front and the back, and a walking person faces where
        # they walk, so while the label walks a prior on the yaw keeps the body from turning round;
        # otherwise a weak one prefers facing the cameras to facing away (a tie-breaker)
        log_w = -fit - self.prior * np.sum(particles[:, LIMB_DOFS] ** 2, axis=1)
        yaw_target, yaw_prior = self._yaw_prior()
        if yaw_prior > 0:
            log_w = log_w - yaw_prior * (1.0 - np.cos(particles[:, YAW] - yaw_target))
        if self.floor_prior > 0:  # nothing of a body goes through the floor (a body sunk to its knees fits a label's top)
            log_w = log_w - self.floor_prior * floor_penetration(segments, self.radii, self.floor_z)
        if self.crown_z is not None and self.crown_prior > 0:  # nor does it stay under its own head's measured top
            log_w = log_w - self.crown_prior * crown_shortfall(segments, self.radii, self.crown_z)
        return log_w

    def search_stage(self, x, stage, model, std, moving, rng):
        """One stage of the filter (:func:`occlupose.filters._search`) in one compiled call, the same particles as
        the Python engine calling :meth:`__call__` layer by layer (:mod:`occlupose.compiled_search`)."""
        moved, fixed = self._split(stage.dofs)
        yaw_target, yaw_prior = self._yaw_prior()
        crown = self.crown_z is not None and self.crown_prior > 0
        return search_stage(x, stage, model, std, moving, rng, views=self._compiled_views(),
                            params=self.likelihood.params, geometry=self.shape._geometry(), radii=self.radii,
                            visible=np.ascontiguousarray(self.visible, dtype=np.bool_), moved=moved, fixed=fixed,
                            own=_own_dofs(fixed),
                            limb0=int(LIMB_DOFS[0]), prior=self.prior, yaw=YAW, yaw_target=yaw_target, yaw_prior=yaw_prior,
                            floor_z=self.floor_z, floor_prior=self.floor_prior, crown_z=self.crown_z if crown else 0.0,
                            crown_prior=self.crown_prior if crown else 0.0, crown_margin=CROWN_MARGIN_M)

    def _split(self, dofs) -> tuple[np.ndarray, np.ndarray]:
        """The visible parts that ``dofs`` move, and the visible parts they leave fixed."""
        moved = moved_parts(dofs) & self.visible
        return moved, self.visible & ~moved

    def _yaw_prior(self) -> tuple[float, float]:
        """``(target, weight)`` of the yaw prior: the walking heading, else facing the cameras; weight 0: none."""
        if self.heading is not None and self.heading_prior > 0:
            return self.heading, self.heading_prior
        if self.heading is None and self.facing is not None and self.facing_prior > 0:
            return self.facing, self.facing_prior
        return 0.0, 0.0

    def _compiled_views(self) -> CompiledViews:
        if self._views is None:
            self._views = CompiledViews(self.likelihood.rois)
        return self._views

    def _bases_for(self, particles, segments, dofs, fixed):
        """The bases (fixed parts of each distinct particle) and each particle's base index."""
        rows = np.ascontiguousarray(particles[:, _own_dofs(fixed)])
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


def _own_dofs(parts: np.ndarray) -> list[int]:
    """The DOFs of the ``parts`` themselves, sorted: what a partition's fixed parts' segments depend on (their
    ancestors are fixed too); hidden parts' columns are not resampled, so they stay out of the bases' keys."""
    return sorted(d for p in np.flatnonzero(parts) for d in PART_DOFS[p])


def floor_penetration(segments: np.ndarray, radii: np.ndarray, floor_z: float = 0.0) -> np.ndarray:
    """``(N,)`` sum over the parts of ``((floor_z - lowest point) / 0.1 m)**2`` where a part's lowest
    point (an end point less its radius there) is under the floor, for ``segments : (N, P, 2, 3)``."""
    lowest = np.minimum(segments[:, :, 0, 2] - radii[None, :, 0], segments[:, :, 1, 2] - radii[None, :, 1])
    under = np.maximum(floor_z - lowest, 0.0) / 0.1
    return np.sum(under * under, axis=1)


#: How far (m) the body's top may stay under the label's crown before the crown prior charges it: two
#: grid cells, the body's height being built from the label's cells (half a cell of rounding) and
#: re-measured within 4 cm (lifecycle.sizing); the failure the prior is for is a body 30 cm under.
CROWN_MARGIN_M = 0.10


def crown_shortfall(segments: np.ndarray, radii: np.ndarray, crown_z: float) -> np.ndarray:
    """``(N,)`` ``((crown_z - CROWN_MARGIN_M - highest point) / 0.1 m)**2`` where the body's highest
    point (over all parts: an end point plus its radius there) is more than CROWN_MARGIN_M under
    ``crown_z``, else 0, for ``segments : (N, P, 2, 3)``. The mirror of :func:`floor_penetration`:
    ``crown_z`` is the highest point the person's label measures above the body
    (:func:`occlupose.person.label_crown`), and a body whose every part is well under it leaves the
    person's own top unexplained."""
    highest = np.maximum(segments[:, :, 0, 2] + radii[None, :, 0], segments[:, :, 1, 2] + radii[None, :, 1]).max(axis=1)
    short = np.maximum(crown_z - CROWN_MARGIN_M - highest, 0.0) / 0.1
    return short * short


def active_dofs(searched: np.ndarray) -> np.ndarray:
    """The DOFs the filter estimates for the parts ``searched`` ((10,) bool), sorted. Without a limb
    among them the torso's yaw is left out and keeps its value: the torso is round and the head a
    round cone, so without a limb nothing in the image shows which way the body faces, and a
    searched yaw drifts (a person bent behind a table for 3 s came back facing away, left and right
    swapped; docs/decisions.md, "Restarted facing as before")."""
    active = np.array(sorted(d for p in np.flatnonzero(searched) for d in PART_DOFS[p]), dtype=np.intp)
    if not np.asarray(searched)[HEAD_PART + 1:].any():  # no arm nor leg
        active = active[active != YAW]
    return active
