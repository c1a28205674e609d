"""Stage 3's compiled stage (``occlupose.compiled_search``) against its twin, the Python engine of
``occlupose.filters`` calling the scorer layer by layer: the same particles, weights and poses, bit for bit."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from occlupose.body import N_PARTS, PART_NAMES, BodyShape, forward_kinematics, neutral_pose
from occlupose.camera import Camera, Intrinsics
from occlupose._jit import drop_stale_cache
from occlupose.compiled_search import _pairwise
from occlupose.filters import ParticleFilter, make_filter
from occlupose.hypotheses import Likelihood, LikelihoodParams
from occlupose.raycast import render
from occlupose.scene import Blob, Box, Scene
from occlupose import scoring
from occlupose.scoring import Scorer, active_dofs, state_model
from occlupose.tracker import Tracker, TrackerConfig
from occlupose.grid import GridBox

# the side camera first: its region of interest is the smaller, so the second camera's bases outgrow the first's
# buffer (the kernel's growing path)
CAMS = (Camera.look_at("side", Intrinsics(150.0, 150.0, 63.5, 47.5, 128, 96), eye=(3.0, 0.5, 2.4), target=(0.0, 0.5, 0.8)),
        Camera.look_at("front", Intrinsics(160.0, 160.0, 79.5, 59.5, 160, 120), eye=(0.0, -2.9, 2.0), target=(0.0, 1.0, 0.7)))


def test_pairwise_sums_as_numpy_does():
    for n in list(range(1, 140)) + [200, 255, 256, 257, 1000, 2000, 4099]:
        x = np.random.default_rng(n).standard_normal(n) * 10.0
        assert _pairwise(x, 0, n) == x.sum(), n
        assert _pairwise(np.concatenate([[7.0], x]), 1, n) == x.sum(), n


class _Python:
    """The scorer without its compiled stage: the Python engine calls it layer by layer."""

    def __init__(self, scorer):
        self.scorer = scorer

    def __call__(self, particles, dofs):
        return self.scorer(particles, dofs)


def _observed_scorer(visible, cameras=CAMS):
    shape = BodyShape()
    truth = neutral_pose((0.0, 0.5, shape.standing_pelvis_height_m), -np.pi / 2)
    body = forward_kinematics(truth[None], shape).segments[0]
    depths = []
    for cam in cameras:
        blank = Likelihood(cam, np.zeros(cam.shape), np.zeros(cam.shape, bool), LikelihoodParams(subsample=1))
        depths.append(render(blank.rois[0], body, shape.radii()))
    likelihood = Likelihood.from_cameras(cameras, depths, [d > 0 for d in depths], LikelihoodParams(subsample=2, occlusion_aware=True))
    scorer = Scorer(likelihood, shape, visible, 5.0, heading=-1.4, heading_prior=20.0, floor_z=0.0, floor_prior=50.0,
                    crown_z=1.8, crown_prior=50.0)
    return scorer, truth


def _three_frames(scorer, truth, settings, active, python: bool):
    model = state_model()
    filt = ParticleFilter(model, settings)
    rng = np.random.default_rng(11)
    filt.init(truth, np.full(truth.size, 0.05), rng)
    out = []
    for _ in range(3):
        log_weight = _Python(scorer) if python else scorer
        out.append(filt.step(log_weight, rng, active=active))
    return out


@pytest.mark.parametrize("method", ["ours", "apf", "ps"])
@pytest.mark.parametrize("hidden", ["left_shin", "arms_and_legs"])
def test_the_compiled_stage_gives_the_python_engines_frames_bit_for_bit(method, hidden):
    """Two cameras, every prior on, a hidden part; with no limb searched the yaw is not resampled, so the
    partitions' bases go stale between layers and are drawn again (both engines)."""
    visible = np.ones(N_PARTS, bool)
    if hidden == "left_shin":
        visible[PART_NAMES.index("left_shin")] = False
    else:
        visible[2:] = False
    active = active_dofs(visible)
    settings = make_filter(method, n_particles=300 if method == "ps" else 60)
    runs = []
    for python in (False, True):
        scorer, truth = _observed_scorer(visible)
        runs.append(_three_frames(scorer, truth, settings, active, python))
    for compiled, reference in zip(*runs):
        for name in ("mean", "particles", "weights", "log_weights"):
            np.testing.assert_array_equal(getattr(compiled, name), getattr(reference, name), err_msg=name)
        assert compiled.fit == reference.fit and compiled.survival == reference.survival


def test_the_tracker_gives_the_same_poses_with_either_engine(monkeypatch):
    cam = CAMS[1]
    room = (Box((-3, -3, -0.1), (3, 3, 0.0), "floor"), Box((-3, 3, 0), (3, 3.1, 3), "wall"))
    blob = Blob((-1.0, 0.5), (1.0, 0.5), start_frame=0, end_frame=20, height_m=1.75, radius_m=0.2)
    scene = Scene((cam,), room, (blob,), n_frames=14)
    config = TrackerConfig(n_particles=40, n_layers=2)
    runs = []
    for python in (False, True):
        if python:
            monkeypatch.setattr(scoring.Scorer, "search_stage", None)
        tracker = Tracker([cam], GridBox((-3, -3, 0), (3, 3, 3), 0.05), config, seed=3)
        runs.append([tracker.step(scene.render(f), f) for f in range(14)])
    poses = [[p.pose for p in frame.people] for frame in runs[0]]
    assert sum(len(p) for p in poses) >= 3
    for a, b in zip(runs[0], runs[1]):
        assert len(a.people) == len(b.people)
        for pa, pb in zip(a.people, b.people):
            np.testing.assert_array_equal(pa.pose, pb.pose)
            assert pa.confidence == pb.confidence


def test_the_python_engine_runs_a_plain_log_weight_and_the_compiled_one_copies_nothing_it_is_given():
    visible = np.ones(N_PARTS, bool)
    scorer, truth = _observed_scorer(visible, CAMS[1:])
    filt = ParticleFilter(state_model(), make_filter("ours", n_particles=30, n_layers=2))
    rng = np.random.default_rng(2)
    filt.init(truth, np.full(truth.size, 0.05), rng)
    given = filt.particles
    before = given.copy()
    estimate = filt.step(scorer, copy.deepcopy(rng))
    np.testing.assert_array_equal(given, before)  # the set it was given is left as it was
    assert filt.particles.shape == before.shape and not np.array_equal(filt.particles, before)
    assert not np.shares_memory(estimate.particles, given) and np.isfinite(estimate.log_weights).all()
    plain = ParticleFilter(state_model(), make_filter("ours", n_particles=30, n_layers=2))
    plain.init(truth, np.full(truth.size, 0.05), np.random.default_rng(2))
    out = plain.step(lambda p, d: -np.sum((p - truth) ** 2, axis=1), np.random.default_rng(4))
    assert np.abs(out.mean - truth).max() < 0.2


def test_a_cached_kernel_is_dropped_when_a_module_it_calls_into_changes(tmp_path):
    """Numba's cache checks a function's own file only; a kernel inlining a changed kernel of another module
    would load stale machine code (it crashed the tracker once)."""
    module, dependency = tmp_path / "kernels.py", tmp_path / "helpers.py"
    module.write_text("x = 1\n")
    dependency.write_text("y = 1\n")
    cache = tmp_path / "__pycache__"
    cache.mkdir()
    mine = [cache / "kernels._f-3.py311.nbi", cache / "kernels._f-3.py311.1.nbc"]
    other = cache / "helpers._g-1.py311.nbi"

    def write():
        for f in mine + [other]:
            f.write_text("cached")

    write()
    drop_stale_cache(str(module), [str(dependency)])  # nothing recorded yet: dropped, the sources recorded
    assert not any(f.exists() for f in mine) and other.exists()
    write()
    drop_stale_cache(str(module), [str(dependency)])  # the same sources: kept
    assert all(f.exists() for f in mine)
    dependency.write_text("y = 2\n")
    drop_stale_cache(str(module), [str(dependency)])  # a dependency changed: dropped
    assert not any(f.exists() for f in mine) and other.exists()
