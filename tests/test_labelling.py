"""Stage 2 (paper III-B): connected components of the moving cells, label tracking, per-label masks."""

from __future__ import annotations

import numpy as np
import pytest

import naive
from occlupose.camera import Camera, Intrinsics
from occlupose.grid import MOVING, STATIC, GridBox, OccupancyGrid
from occlupose.labelling import Labeller, LabellingParams, LabelTracker, find_components, label_image
from occlupose.scene import Blob, Box, Scene

BOX = GridBox((0.0, 0.0, 0.0), (2.0, 2.0, 1.0), 0.05)


def blob_volume(centres, radius_cells=3, shape=BOX.shape):
    grid = np.indices(shape).transpose(1, 2, 3, 0)
    moving = np.zeros(shape, dtype=bool)
    for c in centres:
        moving |= np.linalg.norm(grid - np.asarray(c), axis=-1) <= radius_cells
    return moving


def test_three_voxels_by_hand():
    moving = np.zeros((3, 3, 3), bool)
    moving[0, 0, 0] = moving[1, 1, 1] = True  # corner neighbours
    moving[2, 2, 0] = True  # not touching (1, 1, 1)? it does: dx = dy = 1, dz = 1
    box = GridBox((0, 0, 0), (0.15, 0.15, 0.15), 0.05)
    _, comps26 = find_components(moving, box, params=LabellingParams(min_cells=1))
    _, comps6 = find_components(moving, box, params=LabellingParams(min_cells=1, connectivity=6))
    assert [c.n_cells for c in comps26] == [3]
    assert sorted(c.n_cells for c in comps6) == [1, 1, 1]
    np.testing.assert_allclose(comps26[0].centre_m, (np.array([0, 1, 2]).mean() * 0.05 + 0.025,
                                                     np.array([0, 1, 2]).mean() * 0.05 + 0.025,
                                                     np.array([0, 1, 0]).mean() * 0.05 + 0.025))


def test_two_separated_blobs_get_two_labels_with_centres_and_boxes():
    moving = blob_volume([(10, 10, 10), (30, 30, 10)])
    volume, comps = find_components(moving, BOX)
    assert len(comps) == 2
    centres = sorted(tuple(np.round(c.centre_m, 3)) for c in comps)
    np.testing.assert_allclose(centres, [(0.525, 0.525, 0.525), (1.525, 1.525, 0.525)], atol=1e-9)
    for c in comps:
        assert np.all(c.bbox_min_m <= c.centre_m) and np.all(c.centre_m <= c.bbox_max_m)
        np.testing.assert_allclose(c.bbox_max_m - c.bbox_min_m, 7 * 0.05)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("connectivity", [6, 18, 26])
def test_components_match_scipy_twin_on_random_volumes(seed, connectivity):
    rng = np.random.default_rng(seed)
    moving = rng.random((17, 13, 11)) < 0.3
    params = LabellingParams(connectivity=connectivity, min_cells=4, stack_gap_m=0.0)
    offset = (2, 3, 1)
    volume, comps = find_components(moving, GridBox((0, 0, 0), (2, 2, 2), 0.05), offset, params)
    reference = naive.connected_components(moving, connectivity, min_cells=4)
    # same partition of the cells (numbering may differ)
    assert ((volume > 0) == (reference > 0)).all()
    pairs = set(zip(volume[volume > 0].tolist(), reference[reference > 0].tolist()))
    assert len(pairs) == len(comps) == len(set(reference[reference > 0].tolist()))
    for comp in comps:
        cells = np.argwhere(volume == comp.index)
        np.testing.assert_allclose(comp.centre_m, (cells.mean(0) + offset + 0.5) * 0.05)
        assert comp.n_cells == len(cells) >= 4


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("connectivity", [6, 18, 26])
def test_the_cell_list_kernel_numbers_components_as_scipy_does(seed, connectivity):
    """The union-find over the moving cells against its twin, scipy.ndimage.label: the same label
    for every cell, numbered in raster order of each component's first cell; the volume's edges
    do not wrap around."""
    from occlupose.labelling import _label_cells_kernel, _neighbour_offsets

    rng = np.random.default_rng(seed)
    moving = rng.random(tuple(rng.integers(1, 16, 3))) < rng.uniform(0.05, 0.6)
    moving[0, 0, -1] = moving[0, 1, 0] = True  # neighbours in flat order only, across an edge
    cells = np.flatnonzero(moving).astype(np.int64)
    labels, n = _label_cells_kernel(cells, np.array(moving.shape, dtype=np.int64), _neighbour_offsets(connectivity))
    reference = naive.connected_components(moving, connectivity, min_cells=1)
    assert n == reference.max() and (labels == reference.ravel()[cells]).all()


def test_the_label_volume_is_cropped_to_the_labels():
    from occlupose.labelling import LabelFrame

    grid_box = GridBox((0, 0, 0), (2, 2, 2), 0.05)
    moving = np.zeros(grid_box.shape, dtype=bool)
    moving[10:16, 10:14, 0:8] = True  # a person
    moving[0, 0, 0] = moving[39, 39, 39] = True  # two noise cells widen the moving box
    volume, comps = find_components(moving, grid_box, params=LabellingParams(min_cells=5))
    assert volume.shape == moving.shape and len(comps) == 1

    class Grid:  # what Labeller.step reads of a grid
        box, cameras = grid_box, ()
        state = np.where(moving, MOVING, STATIC).astype(np.uint8)

        def moving_bounds(self):
            return tuple(slice(int(a.min()), int(a.max()) + 1) for a in np.nonzero(moving))

    frame = Labeller(LabellingParams(min_cells=5)).step(Grid())
    assert isinstance(frame, LabelFrame) and frame.volume.shape == (6, 4, 8) and frame.offset == (10, 10, 0)
    assert (frame.volume == 1).all()


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("gap_m", [0.05, 0.3])
def test_stacked_components_match_their_twin_on_random_volumes(seed, gap_m):
    rng = np.random.default_rng(seed)
    moving = rng.random((19, 15, 23)) < 0.12
    params = LabellingParams(min_cells=3, stack_gap_m=gap_m)
    volume, comps = find_components(moving, GridBox((0, 0, 0), (2, 2, 2), 0.05), (0, 0, 0), params)
    reference = naive.connected_components_stacked(moving, round(gap_m / 0.05), min_cells=3)
    assert ((volume > 0) == (reference > 0)).all()
    pairs = set(zip(volume[volume > 0].tolist(), reference[reference > 0].tolist()))
    assert len(pairs) == len(comps) == len(set(reference[reference > 0].tolist()))
    plain = naive.connected_components(moving, min_cells=1)
    assert len(comps) < len(set(plain[plain > 0].tolist()))  # something was joined


def _person_cut_in_two(gap_cells):
    """A 'body' block and a 'head' block above it, ``gap_cells`` empty layers between them."""
    moving = np.zeros(BOX.shape, dtype=bool)
    moving[10:16, 10:14, 0:8] = True  # 30 x 20 x 40 cm
    moving[11:14, 11:13, 8 + gap_cells:12 + gap_cells] = True  # 15 x 10 x 20 cm
    return moving


def test_a_person_cut_in_two_by_a_static_layer_is_one_label():
    volume, comps = find_components(_person_cut_in_two(3), BOX, params=LabellingParams(min_cells=5))
    assert len(comps) == 1 and comps[0].n_cells == 6 * 4 * 8 + 3 * 2 * 4
    np.testing.assert_allclose(comps[0].bbox_max_m[2], (11 + 4) * 0.05)
    assert set(np.unique(volume)) == {0, 1}
    # the paper's labelling (off), and a gap wider than stack_gap_m: two labels
    assert len(find_components(_person_cut_in_two(3), BOX, params=LabellingParams(min_cells=5, stack_gap_m=0))[1]) == 2
    assert len(find_components(_person_cut_in_two(7), BOX, params=LabellingParams(min_cells=5))[1]) == 2
    # a small piece above a person is joined before the small components are dropped
    moving = _person_cut_in_two(2)
    moving[11:14, 11:13, 10:14] = False
    moving[12, 12, 10:13] = True  # 3 cells
    assert [c.n_cells for c in find_components(moving, BOX, params=LabellingParams(min_cells=5))[1]] == [6 * 4 * 8 + 3]


def test_side_by_side_components_stay_apart():
    moving = np.zeros(BOX.shape, dtype=bool)
    moving[10:16, 10:14, 0:8] = True
    moving[18:24, 10:14, 0:8] = True  # beside it, 10 cm apart: footprints do not overlap
    moving[10:16, 16:20, 9:12] = True  # 10 cm off in y and above: footprints do not overlap either
    assert len(find_components(moving, BOX, params=LabellingParams(min_cells=5))[1]) == 3


def test_stack_gap_is_validated():
    for bad in (-0.1, 2.5, True, "0.3"):
        with pytest.raises(ValueError, match="stack_gap_m"):
            LabellingParams(stack_gap_m=bad)


def test_small_components_are_dropped():
    moving = blob_volume([(10, 10, 10)])
    moving[35, 35, 15] = True
    _, comps = find_components(moving, BOX, params=LabellingParams(min_cells=5))
    assert len(comps) == 1


def _components(moving, offset=(0, 0, 0)):
    return find_components(moving, BOX, offset)[1]


def test_ids_survive_a_frame_where_a_blob_moves_20_cm():
    tracker = LabelTracker(LabellingParams(match_distance_m=0.5))
    first = tracker.update(_components(blob_volume([(10, 10, 10), (30, 30, 10)])))
    second = tracker.update(_components(blob_volume([(14, 10, 10), (30, 30, 10)])))  # 4 cells = 20 cm
    by_x = lambda ids, comps: {round(float(c.centre_m[0]), 1): ids[c.index] for c in comps}
    a = by_x(first, _components(blob_volume([(10, 10, 10), (30, 30, 10)])))
    b = by_x(second, _components(blob_volume([(14, 10, 10), (30, 30, 10)])))
    assert a[0.5] == b[0.7] and a[1.5] == b[1.5] and a[0.5] != a[1.5]


def test_a_new_blob_gets_a_new_id_and_a_vanished_blob_loses_its_id_after_the_limit():
    params = LabellingParams(max_missed_frames=3)
    tracker = LabelTracker(params)
    ids = tracker.update(_components(blob_volume([(10, 10, 10)])))
    (first_id,) = ids.values()
    for _ in range(3):  # missing for 3 frames: still kept
        tracker.update([])
    assert first_id in tracker.active_ids
    ids = tracker.update(_components(blob_volume([(10, 10, 10)])))
    assert list(ids.values()) == [first_id]  # came back within the limit: same ID
    for _ in range(4):  # missing for 4 > 3 frames: dropped
        tracker.update([])
    assert first_id not in tracker.active_ids
    ids = tracker.update(_components(blob_volume([(10, 10, 10)])))
    assert list(ids.values())[0] > first_id


def test_a_blob_jumping_farther_than_the_threshold_is_a_new_label():
    tracker = LabelTracker(LabellingParams(match_distance_m=0.3))
    (a,) = tracker.update(_components(blob_volume([(10, 10, 10)]))).values()
    (b,) = tracker.update(_components(blob_volume([(20, 10, 10)]))).values()  # 50 cm
    assert a != b


def test_bad_labelling_params():
    with pytest.raises(ValueError, match="connectivity"):
        LabellingParams(connectivity=8)
    with pytest.raises(ValueError, match="min_cells"):
        LabellingParams(min_cells=0)


SMALL = Intrinsics(fx=60.0, fy=60.0, cx=39.5, cy=29.5, width=80, height=60, distortion=(0.02, -0.01, 0.001, 0.0, 0.0))


def test_label_image_matches_the_per_pixel_brute_force():
    camera = Camera.look_at("cam", SMALL, eye=(1.0, -1.5, 0.9), target=(1.0, 1.0, 0.4))
    rng = np.random.default_rng(5)
    depth = rng.uniform(0.5, 4.0, SMALL.shape).astype(np.float32)
    depth[rng.random(SMALL.shape) < 0.1] = 0.0
    offset = (5, 3, 2)
    volume = rng.integers(0, 4, size=(30, 34, 16)).astype(np.int32)
    fast = label_image(camera, depth, BOX, volume, offset)
    slow = naive.label_image(camera, depth, BOX, volume, offset)
    assert (fast != slow).mean() < 2e-3  # float32 ray map vs float64 undistortion on cell borders
    assert (fast > 0).sum() > 100
    # a grid state volume (uint8) looked up every third pixel, -1 elsewhere: the full image's values there
    states = volume.astype(np.uint8)
    strided = label_image(camera, depth, BOX, states, offset, stride=3, outside=-1)
    slow = naive.label_image(camera, depth, BOX, states, offset, stride=3, outside=-1)
    assert (strided != slow).mean() < 2e-3 and (strided == -1).mean() > 8 / 9
    on_grid = np.zeros(SMALL.shape, bool)
    on_grid[::3, ::3] = True
    full = label_image(camera, depth, BOX, states, offset, outside=-1)
    assert np.array_equal(strided[on_grid], full[on_grid]) and (strided[~on_grid] == -1).all()
    assert np.array_equal(np.where(full == -1, 0, full), fast)  # uint8 and int32 volumes agree
    with pytest.raises(ValueError, match="Expected stride an integer >= 1 \\(pixels\\), got 0"):
        label_image(camera, depth, BOX, states, offset, stride=0)


def test_labeller_on_a_scene_tracks_a_walking_blob_with_one_id_and_its_mask_is_on_the_blob():
    camera = Camera.look_at("cam", Intrinsics(160.0, 160.0, 79.5, 59.5, 160, 120), eye=(0.0, -2.9, 2.0), target=(0.0, 1.0, 0.7))
    room = (Box((-3, -3, -0.1), (3, 3, 0.0), "floor"), Box((-3, 3, 0), (3, 3.1, 3), "wall"))
    blob = Blob((-1.5, 0.5), (1.5, 0.5), start_frame=0, end_frame=60)
    scene = Scene((camera,), room, (blob,), n_frames=60)
    grid = OccupancyGrid(GridBox((-3, -3, 0), (3, 3, 3), 0.05), [camera])
    labeller = Labeller()
    seen = []
    for frame in range(60):
        depth = scene.render(frame)
        grid.update(depth)
        out = labeller.step(grid, depth)
        if frame >= 10:
            assert len(out.labels) == 1, frame
            label = out.labels[0]
            seen.append(label.id)
            truth = blob.centre_at(frame)
            assert np.linalg.norm(label.centre_m[:2] - truth[:2]) < 0.25
            mask = out.mask(label.id, "cam")
            points = camera.backproject(np.argwhere(mask)[:, ::-1].astype(float), depth["cam"][mask])
            radial = np.linalg.norm(points[:, :2] - truth[:2], axis=1)
            assert mask.sum() > 200 and np.quantile(radial, 0.99) < blob.radius_m + 0.1
            # the volume is cropped to the labels: the whole grid's masks are the same
            whole = np.zeros(grid.box.shape, dtype=np.int32)
            a, b, c = out.offset
            whole[a:a + out.volume.shape[0], b:b + out.volume.shape[1], c:c + out.volume.shape[2]] = out.volume
            assert np.array_equal(label_image(camera, depth["cam"], grid.box, whole, (0, 0, 0)), out.masks["cam"])
            assert (out.volume > 0).sum() == label.n_cells and (out.volume > 0).any(axis=(1, 2))[[0, -1]].all()
    assert len(set(seen)) == 1


def test_issue2_hazard_a_person_standing_still_fades_into_the_background():
    """Known hazard (issue 2, docs/decisions.md): psi turns a still person static in ~2.5 s.
    Pinned here so that the stage 3 feedback (issue 4) is seen to change it."""
    camera = Camera.look_at("cam", Intrinsics(160.0, 160.0, 79.5, 59.5, 160, 120), eye=(0.0, -2.9, 2.0), target=(0.0, 1.0, 0.7))
    room = (Box((-3, -3, -0.1), (3, 3, 0.0), "floor"), Box((-3, 3, 0), (3, 3.1, 3), "wall"))
    blob = Blob((-1.5, -0.5), (0.0, 0.0), start_frame=0, end_frame=30)  # walks for 1 s, then stands still
    scene = Scene((camera,), room, (blob,), n_frames=160)
    grid = OccupancyGrid(GridBox((-3, -3, 0), (3, 3, 3), 0.05), [camera])
    labeller = Labeller()
    last_seen = None
    for frame in range(160):
        depth = scene.render(frame)
        grid.update(depth)
        if labeller.step(grid, depth).labels:
            last_seen = frame
    still_frames = last_seen - 30
    assert 60 <= still_frames <= 100, still_frames  # 2-3.3 s at 30 fps
