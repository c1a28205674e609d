"""Stage 1 (paper III-A): the HMM occupancy grid. Behaviour first, then the kernel against its twin."""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest

import naive
from occlupose.camera import Camera, Intrinsics
from occlupose.grid import (
    EMPTY, HIDDEN, MOVING, STATIC, UNKNOWN, VISIBLE, GridBox, GridConfig, HMMParams, ObservationParams, OccupancyGrid,
)

SMALL = Intrinsics(fx=50.0, fy=50.0, cx=31.5, cy=23.5, width=64, height=48)
WALL_M = 3.0  # z-depth of a fronto-parallel wall


def facing_x(name="cam", eye=(0.0, 0.0, 1.0)):
    """A camera at ``eye`` looking along world +x (camera z = world x)."""
    return Camera.look_at(name, SMALL, eye=eye, target=(eye[0] + 5.0, eye[1], eye[2]))


def corridor_grid(config=GridConfig(), cameras=None):
    box = GridBox((0.5, -0.5, 0.5), (4.0, 0.5, 1.5), 0.05)
    return OccupancyGrid(box, cameras or [facing_x()], config)


def cell_at(grid, point):
    return tuple(grid.box.index_of(np.asarray(point, dtype=float)))


def wall_depth():
    return np.full(SMALL.shape, WALL_M, dtype=np.float32)


def with_patch(depth, distance_m, rows=slice(20, 28), cols=slice(28, 36)):
    """A near object filling the centre of the image at ``distance_m``."""
    depth = depth.copy()
    depth[rows, cols] = distance_m
    return depth


# ------------------------------------------------------------------ parameters and a hand-computed step
def test_transition_matrix_is_the_papers_with_psi():
    hmm = HMMParams()
    a = hmm.transition_matrix
    assert hmm.alpha == 0.01 and hmm.beta == 0.1 and hmm.gamma == 0.4 and hmm.psi == math.exp(-38)
    np.testing.assert_allclose(a.sum(axis=1), 1.0)
    assert a[0, 2] == 0.01 and a[2, 1] == 0.1 and a[1, 2] == 0.4 and a[1, 0] == math.exp(-38)
    assert a[0, 1] == 0.0 and a[2, 0] == 0.0


def test_one_update_by_hand():
    """Uniform prior, a cell on the wall (f = 0.95): Q = (1/3 (0.99), 1/3 (0.6 + 0.1), 1/3 (0.01 + 0.4 + 0.9) * 0.05 / 0.95)."""
    grid = corridor_grid()
    grid.update(wall_depth())
    cell = cell_at(grid, (WALL_M, 0.0, 1.0))
    f = 0.95
    psi = math.exp(-38)
    raw = np.array([(0.99 + psi) * f, (1 - 0.4 - psi + 0.1) * f, (0.01 + 0.4 + 0.9) * (1 - f)]) / 3
    np.testing.assert_allclose(grid.posterior[cell], raw / raw.sum(), rtol=1e-6)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(alpha=0.0), "alpha"),
        (dict(beta=1.5), "beta"),
        (dict(gamma=0.99, psi=0.02), "gamma \\+ psi"),
    ],
)
def test_bad_hmm_params(kwargs, match):
    with pytest.raises(ValueError, match=match):
        HMMParams(**kwargs)


def test_bad_observation_params():
    with pytest.raises(ValueError, match="f_free < f_unknown < f_occupied"):
        ObservationParams(f_free=0.6)


def test_bad_grid_box():
    with pytest.raises(ValueError, match="max_m > min_m"):
        GridBox((0, 0, 0), (1, -1, 1))
    with pytest.raises(ValueError, match="resolution_m"):
        GridBox((0, 0, 0), (1, 1, 1), 0.0)


def test_bad_depth_input():
    grid = corridor_grid()
    with pytest.raises(ValueError, match="shape"):
        grid.update(np.zeros((10, 10), np.float32))
    with pytest.raises(ValueError, match="float"):
        grid.update(np.zeros(SMALL.shape, np.uint16))
    bad = wall_depth()
    bad[3, 4] = np.nan
    with pytest.raises(ValueError, match=r"finite.*\(3, 4\)"):
        grid.update(bad)
    bad[3, 4] = -1.0
    with pytest.raises(ValueError, match="non-negative"):
        grid.update(bad)
    with pytest.raises(ValueError, match="missing"):
        grid.update({"other": wall_depth()})


def test_depth_input_not_mutated():
    grid = corridor_grid()
    depth = with_patch(wall_depth(), 2.0)
    before = depth.copy()
    grid.update(depth)
    np.testing.assert_array_equal(depth, before)


# ------------------------------------------------------------------ behaviour the paper relies on
def test_static_wall_becomes_static_and_stays_static():
    grid = corridor_grid()
    cell = cell_at(grid, (WALL_M, 0.0, 1.0))
    states = []
    for _ in range(300):
        grid.update(wall_depth())
        states.append(grid.state[cell])
    assert states[0] == STATIC  # O already wins the first step (0.99 vs 0.7)
    assert all(s == STATIC for s in states)
    assert grid.posterior[cell][STATIC] > 0.99


def test_cells_in_front_of_the_wall_are_empty_and_behind_are_hidden():
    grid = corridor_grid()
    for _ in range(5):
        grid.update(wall_depth())
    assert grid.state[cell_at(grid, (1.5, 0.0, 1.0))] == EMPTY
    assert grid.visibility[cell_at(grid, (1.5, 0.0, 1.0))] == VISIBLE
    assert grid.visibility[cell_at(grid, (WALL_M, 0.0, 1.0))] == VISIBLE
    assert grid.visibility[cell_at(grid, (3.8, 0.0, 1.0))] == HIDDEN


def test_no_reading_and_outside_the_image_are_unknown():
    grid = corridor_grid()
    depth = wall_depth()
    depth[:, :32] = 0.0  # the left half has no reading (camera x < 0 is world y > 0)
    grid.update(depth)
    assert grid.visibility[cell_at(grid, (1.5, 0.2, 1.0))] == UNKNOWN
    assert grid.visibility[cell_at(grid, (1.5, -0.2, 1.0))] == VISIBLE
    # beside the camera: outside the field of view (the grid's near end is wider than the image)
    assert grid.visibility[cell_at(grid, (0.55, 0.45, 1.0))] == UNKNOWN
    # never seen yet: the cell keeps its prior (our departure: nothing observed, nothing to forget)
    np.testing.assert_allclose(grid.posterior[cell_at(grid, (1.5, 0.2, 1.0))], np.full(3, 1 / 3), rtol=1e-6)
    # once seen, an uninformative frame (f = 0.5) pushes the posterior through A, nothing more
    grid.update(wall_depth())
    before = grid.posterior[cell_at(grid, (1.5, 0.2, 1.0))].astype(np.float64)
    grid.update(depth)
    expected = before @ HMMParams().transition_matrix
    np.testing.assert_allclose(grid.posterior[cell_at(grid, (1.5, 0.2, 1.0))], expected / expected.sum(), rtol=1e-5)


def test_background_revealed_after_being_hidden_since_the_start_is_static_at_once():
    """A person standing in the first frame hides the wall; when they leave, the wall behind is seen
    for the first time. Under the paper's update the hidden cells would have drifted towards M and
    the revealed wall would be labelled "moving" for seconds (a phantom person)."""
    grid = corridor_grid()
    wall = cell_at(grid, (WALL_M, 0.0, 1.0))
    for _ in range(200):
        grid.update(with_patch(wall_depth(), 2.0))  # something at 2 m hides the wall's centre from frame 1
    assert grid.visibility[wall] == HIDDEN
    grid.update(wall_depth())  # it leaves
    assert grid.state[wall] == STATIC


def test_a_person_walking_in_front_of_nothing_read_is_moving_at_once():
    """The wall is beyond the sensor's range: the pixels read nothing. A person who walks in is the
    first surface ever seen in those cells, and is MOVING from the first frame (not background);
    where a wall was read from the start, a thing seen there in the first frame is STATIC."""
    grid = corridor_grid()
    nothing = np.zeros(SMALL.shape, np.float32)
    nothing[:, 38:] = WALL_M  # the right of the image reads a wall from the start
    grid.update(nothing)
    for _ in range(GridConfig().far_after_frames):
        grid.update(nothing)
    person = cell_at(grid, (2.0, 0.0, 1.0))
    grid.update(with_patch(nothing, 2.0))
    assert grid.state[person] == MOVING
    for _ in range(5):
        grid.update(with_patch(nothing, 2.0))
        assert grid.state[person] == MOVING
    assert grid.state[cell_at(grid, (WALL_M, -0.45, 1.0))] == STATIC


def test_nothing_read_for_fewer_frames_than_far_after_frames_is_dropout_not_far():
    """A pixel that misses a few readings (dropout) is not far space: first seen occupied, STATIC."""
    grid = corridor_grid()
    holes = with_patch(wall_depth(), 0.0)
    for _ in range(GridConfig().far_after_frames - 1):
        grid.update(holes)
    grid.update(wall_depth())
    assert grid.state[cell_at(grid, (WALL_M, 0.0, 1.0))] == STATIC
    off = corridor_grid(GridConfig(far_after_frames=0))  # 0: off, every first sight keeps the prior
    for _ in range(40):
        off.update(np.zeros(SMALL.shape, np.float32))
    off.update(with_patch(np.zeros(SMALL.shape, np.float32), 2.0))
    assert off.state[cell_at(off, (2.0, 0.0, 1.0))] == STATIC


def test_a_wall_uncovered_after_nothing_was_read_beside_it_but_a_person_hid_it_is_static():
    """A person stands in the first frame in front of a wall; the wall's pixels around the person read
    nothing for a while (dropout, shadow), then the person leaves: the cells behind were hidden,
    not unread, and come out STATIC (no phantom where someone stood at the start)."""
    grid = corridor_grid()
    wall = cell_at(grid, (WALL_M, 0.0, 1.0))
    standing = with_patch(np.zeros(SMALL.shape, np.float32), 2.0)
    for _ in range(100):
        grid.update(standing)
    assert grid.visibility[wall] == HIDDEN
    grid.update(wall_depth())
    assert grid.state[wall] == STATIC


def test_bad_far_after_frames():
    for value in (-1, 255, 1.5, True):
        with pytest.raises(ValueError, match="far_after_frames an integer from 0 to 254"):
            GridConfig(far_after_frames=value)
    np.testing.assert_allclose(HMMParams().stationary, [0.0, 0.2, 0.8], atol=1e-9)


def test_a_cell_a_person_walks_through_becomes_moving_then_empty():
    grid = corridor_grid()
    cell = cell_at(grid, (2.0, 0.0, 1.0))
    for _ in range(30):
        grid.update(wall_depth())
    assert grid.state[cell] == EMPTY
    states = []
    for _ in range(10):  # a person stands at 2 m for a third of a second
        grid.update(with_patch(wall_depth(), 2.0))
        states.append(grid.state[cell])
    assert states[0] == MOVING and all(s == MOVING for s in states)
    after = []
    for _ in range(5):
        grid.update(wall_depth())
        after.append(grid.state[cell])
    assert after[0] == EMPTY and all(s == EMPTY for s in after)


def frames_until_static(hmm: HMMParams, f: float) -> float:
    """Closed form: under constant f, O/M grows by (1 - alpha) f / lambda per frame, where lambda is the
    dominant eigenvalue of the M-E block of A B; starting from O/M ~ psi, O wins after ln(1/psi) / ln(ratio)."""
    block = np.array([[(1 - hmm.gamma) * f, hmm.beta * f], [hmm.gamma * (1 - f), (1 - hmm.beta) * (1 - f)]])
    lam = max(abs(np.linalg.eigvals(block)))
    return math.log(1 / hmm.psi) / math.log((1 - hmm.alpha) * f / lam)


def test_a_box_that_appears_is_moving_then_static_after_the_time_psi_implies():
    hmm = HMMParams()
    expected = frames_until_static(hmm, ObservationParams().f_occupied)
    assert 70 < expected < 80  # about 2.5 s at 30 fps: the paper's ~2.5 s hazard
    grid = corridor_grid()
    cell = cell_at(grid, (2.0, 0.0, 1.0))
    for _ in range(30):
        grid.update(wall_depth())
    became_static = None
    for frame in range(1, 200):
        grid.update(with_patch(wall_depth(), 2.0))
        if frame == 1:
            assert grid.state[cell] == MOVING
        if grid.state[cell] == STATIC:
            became_static = frame
            break
    assert became_static is not None
    assert abs(became_static - expected) <= 3, (became_static, expected)


def test_a_larger_psi_makes_objects_static_sooner():
    hmm = HMMParams(psi=math.exp(-10))
    grid = corridor_grid(GridConfig(hmm=hmm))
    cell = cell_at(grid, (2.0, 0.0, 1.0))
    for _ in range(30):
        grid.update(wall_depth())
    for frame in range(1, 100):
        grid.update(with_patch(wall_depth(), 2.0))
        if grid.state[cell] == STATIC:
            break
    assert abs(frame - frames_until_static(hmm, 0.95)) <= 3


def test_a_removed_object_drifts_to_empty_at_the_rate_alpha_implies_when_unobserved():
    """A static cell that no camera reads any more (f = 0.5): p(O) decays as (1 - alpha)^t; the mass it
    loses settles between M and E as beta : gamma, so MAP turns to E when p(O) < (1 - p(O)) gamma / (beta + gamma),
    i.e. p(O) < 4/9, after about 81 frames (2.7 s at 30 fps)."""
    grid = corridor_grid()
    cell = cell_at(grid, (WALL_M, 0.0, 1.0))
    for _ in range(300):
        grid.update(wall_depth())
    p0 = float(grid.posterior[cell][STATIC])
    blank = np.zeros(SMALL.shape, np.float32)
    switched = None
    for t in range(1, 200):
        grid.update(blank)
        if t in (10, 50):
            assert grid.posterior[cell][STATIC] == pytest.approx(p0 * 0.99**t, rel=2e-3)
        if switched is None and grid.state[cell] == EMPTY:
            switched = t
    share_e = 0.4 / (0.1 + 0.4)
    expected = math.log(p0 / (share_e / (1 + share_e))) / -math.log(1 - 0.01)
    assert abs(switched - expected) <= 2, (switched, expected)


def test_a_removed_object_seen_through_is_empty_within_two_frames():
    grid = corridor_grid()
    cell = cell_at(grid, (2.0, 0.0, 1.0))
    for _ in range(300):
        grid.update(with_patch(wall_depth(), 2.0))
    assert grid.state[cell] == STATIC
    grid.update(wall_depth())
    grid.update(wall_depth())
    assert grid.state[cell] == EMPTY


def test_posteriors_stay_normalised_over_long_runs_and_reach_their_fixed_point():
    """12,000 frames (6.7 min at 30 fps) of random depth, holes included, with two stretches of
    2,000 constant frames (a cell seen as occupied, or empty, for a minute): no NaN, sums 1, no
    underflow. Within a constant stretch every cell's posterior comes within 1e-4 of its fixed point
    (it moves less than that between 1,000 and 2,000 frames in), which is what the long constant
    stretches of the hour-long version of this test (108,000 frames, 82 s of the suite, until
    2026-12-22) were there to reach."""
    rng = np.random.default_rng(2)
    grid = corridor_grid()
    images = [np.where(rng.random(SMALL.shape) < 0.2, 0.0, rng.uniform(0.5, 4.5, SMALL.shape)).astype(np.float32) for _ in range(8)]
    images += [wall_depth(), with_patch(wall_depth(), 2.0), np.zeros(SMALL.shape, np.float32)]
    schedule = rng.integers(0, len(images), size=12_000)
    schedule[2_000:4_000] = len(images) - 2
    schedule[6_000:8_000] = len(images) - 3
    checks = {2_999: None, 3_999: None, 6_999: None, 7_999: None}
    threads = numba.get_num_threads()
    numba.set_num_threads(1)  # a tiny grid: thread hand-off would cost more than the work
    try:
        for k, i in enumerate(schedule):
            grid.update(images[i])
            if k in checks:
                checks[k] = grid.posterior.copy()
    finally:
        numba.set_num_threads(threads)
    q = grid.posterior.astype(np.float64)
    assert np.isfinite(q).all()
    np.testing.assert_allclose(q.sum(axis=-1), 1.0, atol=1e-5)
    assert q.min() >= 0.0 and (q[q > 0].min() >= 1e-31)
    for half, end in ((2_999, 3_999), (6_999, 7_999)):  # near a fixed point: the second half of a stretch moves little
        np.testing.assert_allclose(checks[half], checks[end], rtol=0.0, atol=1e-4)


# ------------------------------------------------------------------ several cameras
def test_a_cell_hidden_from_one_camera_but_seen_by_another_is_visible():
    front = facing_x("front")
    side = Camera.look_at("side", SMALL, eye=(2.5, -3.0, 1.0), target=(2.5, 0.0, 1.0))  # looks along +y
    grid = corridor_grid(cameras=[front, side])
    behind_patch = cell_at(grid, (2.4, 0.0, 1.0))
    front_depth = with_patch(wall_depth(), 2.0)  # an object at x = 2 hides x = 2.4 from the front camera
    side_depth = np.full(SMALL.shape, 4.0, np.float32)  # the side camera sees through to y = 1
    grid.update({"front": front_depth, "side": side_depth})
    assert grid.visibility_of("front")[behind_patch] == HIDDEN
    assert grid.visibility_of("side")[behind_patch] == VISIBLE
    assert grid.visibility[behind_patch] == VISIBLE


# ------------------------------------------------------------------ the kernel against its naive twin
@pytest.mark.parametrize("seed, far_after", [(0, 15), (1, 15), (2, 15), (3, 2), (4, 3), (5, 0), (6, 15), (7, 0)])
def test_kernel_matches_the_dense_numpy_twin(seed, far_after):
    """Random cameras and depth images with holes; for ``far_after`` 2-3, blocks of pixels that read
    nothing for the first frames, so cells are first seen after reading nothing, or after being hidden.
    Seeds 6 and 7: rational lenses (8 coefficients, an Azure Kinect's model; issue 21)."""
    rng = np.random.default_rng(seed)
    cams = []
    for c in range(rng.integers(1, 3) + (seed == 2)):
        n_coefficients = 8 if seed >= 6 else 5
        k = Intrinsics(40.0 + 20 * rng.random(), 40.0 + 20 * rng.random(), 15.5, 11.5, 32, 24,
                       tuple(rng.normal(0, 0.05, n_coefficients)) if rng.random() < 0.7 or seed >= 6 else (0,) * 5)
        eye = rng.uniform([-1, -3, 0.5], [1, -2, 2.5])
        cams.append(Camera.look_at(f"c{c}", k, eye=eye, target=rng.uniform([-0.5, 0, 0.5], [0.5, 1, 1.5])))
    box = GridBox((-1.0, -0.7, 0.2), (1.0, 1.3, 1.8), 0.1)
    config = GridConfig(far_after_frames=far_after)
    grid = OccupancyGrid(box, cams, config)
    q = np.full(box.shape + (3,), 1 / 3)
    seen, state = np.zeros(box.shape, bool), np.asarray(grid.state).copy()
    blank = np.zeros(box.shape, np.int64)
    for frame in range(8):
        depths = []
        for c in cams:
            d = np.where(rng.random(c.shape) < 0.1, 0.0, rng.uniform(1.0, 5.0, c.shape)).astype(np.float32)
            if frame < 5:
                d[:, : 8 * (frame + 1)] = 0.0  # nothing read on the left, less of it every frame
            depths.append(d)
        grid.update(depths)
        q, state, vis, codes = naive.grid_update(q, box, cams, depths, config, seen, state, blank)
        np.testing.assert_allclose(grid.posterior, q, rtol=2e-4, atol=1e-6)
        q = grid.posterior.astype(np.float64)  # keep the two in lock-step despite float32 storage
        assert (grid.state != state).mean() < 1e-3
        np.testing.assert_array_equal(grid.visibility, vis)
        np.testing.assert_array_equal(grid._blank[~seen], blank[~seen])
        for c, camera in enumerate(cams):
            np.testing.assert_array_equal(grid.visibility_of(camera.name), codes[c])
    assert grid.moving_count == int((grid.state == MOVING).sum())
    if far_after in (2, 3):
        assert (seen & (blank >= far_after) & (blank < 255)).any() and (seen & (blank == 255)).any()  # both paths were taken


@pytest.mark.parametrize("seed", range(4))
def test_hold_moving_kernel_matches_its_numpy_twin(seed):
    rng = np.random.default_rng(seed)
    grid = corridor_grid()
    q = rng.dirichlet([1.0, 1.0, 1.0], size=grid.box.shape).astype(np.float32)
    grid._q[...] = q
    state = np.asarray(grid.state).copy()
    centres = rng.uniform(grid.box.min_m, grid.box.max_m, size=(12, 3))
    centres[0] = np.asarray(grid.box.min_m) - 0.05  # a sphere half outside the box
    radii = rng.uniform(0.02, 0.3, size=12)
    expected_q, expected_state = q.copy(), state.copy()
    expected = naive.hold_moving(expected_q, expected_state, grid.box, centres, radii, grid.config.floor, MOVING, STATIC, EMPTY)
    assert grid.hold_moving(centres, radii) == expected > 0
    np.testing.assert_array_equal(grid.posterior, expected_q)
    np.testing.assert_array_equal(grid.state, expected_state)


def test_hold_moving_leaves_static_background_alone():
    """Holding a static wall would make background "moving" (a phantom label a phantom person keeps alive)."""
    grid = corridor_grid()
    for _ in range(5):
        grid.update(wall_depth())
    wall = cell_at(grid, (WALL_M, 0.0, 1.0))
    assert grid.state[wall] == STATIC
    before = grid.posterior[wall].copy()
    assert grid.hold_moving(np.array([[WALL_M, 0.0, 1.0]]), np.array([0.2])) == 0
    np.testing.assert_array_equal(grid.posterior[wall], before)
    assert grid.state[wall] == STATIC


def test_wake_turns_static_cells_moving_and_leaves_empty_ones():
    grid = corridor_grid()
    for _ in range(5):
        grid.update(wall_depth())
    wall, free = cell_at(grid, (WALL_M, 0.0, 1.0)), cell_at(grid, (2.0, 0.0, 1.0))
    assert grid.state[wall] == STATIC and grid.state[free] == EMPTY
    cells = np.zeros(grid.box.shape, bool)
    cells[wall] = cells[free] = True
    assert grid.wake(cells) == 1
    assert grid.state[wall] == MOVING and grid.state[free] == EMPTY
    np.testing.assert_allclose(grid.posterior[wall].sum(), 1.0, rtol=1e-6)
    grid.update(wall_depth())  # still read there: it stays MOVING (until psi's time), as a person who stands would
    assert grid.state[wall] == MOVING
    with pytest.raises(ValueError, match="Expected cells a bool array of shape"):
        grid.wake(np.zeros(3, bool))
    assert grid.settle(cells) == 1  # and back: static at once, the empty cell left alone
    assert grid.state[wall] == STATIC and grid.state[free] == EMPTY
    np.testing.assert_allclose(grid.posterior[wall].sum(), 1.0, rtol=1e-6)
    grid.update(wall_depth())
    assert grid.state[wall] == STATIC
    with pytest.raises(ValueError, match="Expected cells a bool array of shape"):
        grid.settle(np.zeros(3, bool))


@pytest.mark.parametrize("wall_m", [2.0, 4.0, 6.5])
def test_the_reach_of_a_surfaces_static_cells_is_what_the_observation_params_say(wall_m):
    """Issue 19: ``ObservationParams.band_m`` (how far a still surface's STATIC cells spread along the ray:
    the floor's slab far from the camera) matches the kernel: the cells on the optical axis in front of
    a wall at ``wall_m`` are STATIC from ``wall_m - band`` (within a cell)."""
    box = GridBox((0.5, -0.1, 0.9), (8.0, 0.1, 1.1), 0.05)
    grid = OccupancyGrid(box, [facing_x()], GridConfig())
    depth = np.full(SMALL.shape, wall_m, dtype=np.float32)
    for _ in range(30):
        grid.update(depth)
    xs = box.min_m[0] + (np.arange(box.shape[0]) + 0.5) * box.resolution_m
    column = np.asarray(grid.state)[:, box.shape[1] // 2, box.shape[2] // 2]
    nearest = xs[np.flatnonzero((column == STATIC) & (xs < wall_m))].min()
    band = float(ObservationParams().band_m(wall_m, box.resolution_m))  # a noise-free wall: the band alone
    assert abs((wall_m - nearest) - band) <= 0.05, (wall_m - nearest, band)
    assert ObservationParams().reach_m(wall_m, box.resolution_m) > band  # the reading's noise on top
    assert ObservationParams().error_m(6.5) == pytest.approx(2 * (0.0012 + 0.0019 * 6.1 ** 2) + 0.5 * 2.85e-3 * 6.5 ** 2)
