"""Issue 5, stage 1 against MOG2 and KNN: scores, the cells' back-projection, tables, and two small
rendered sequences end to end."""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest
from scipy import ndimage

import naive
from occlupose.camera import Camera, Intrinsics
from occlupose.demo import demo_scenario
from occlupose.evaluation import background as bg
from occlupose.evaluation.background import (BackgroundRow, SubtractorParams, background_table_markdown, compare_background,
                                             encode_depth_u8, mask_scores, moving_cells_image, tune_subtractor)
from occlupose.evaluation.behaviours import (BehaviourRow, background_behaviours, behaviour_table_markdown, chair_scenario,
                                             moved_region)
from occlupose.grid import MOVING, GridBox, OccupancyGrid
from occlupose.scene import Blob, Box, Scene
from occlupose.sim.simulate import simulate


# ----------------------------------------------------------------------------------- scores by hand
def test_scores_by_hand():
    precision, recall, f1 = mask_scores(6, 2, 4)
    assert precision == pytest.approx(0.75) and recall == pytest.approx(0.6)
    assert f1 == pytest.approx(2 * 0.75 * 0.6 / (0.75 + 0.6))
    assert all(math.isnan(v) for v in mask_scores(0, 0, 0))
    p, r, f = mask_scores(0, 5, 0)  # all foreground false, no person: precision 0, recall undefined
    assert p == 0.0 and math.isnan(r) and f == 0.0
    with pytest.raises(ValueError, match="counts >= 0"):
        mask_scores(1, -1, 0)


def test_counts_on_hand_built_masks_ignore_pixels_without_a_reading():
    mask = np.array([[1, 1, 0], [0, 1, 0]], bool)
    truth = np.array([[1, 0, 0], [1, 1, 1]], bool)
    valid = np.array([[1, 1, 1], [0, 1, 1]], bool)  # (1, 0): a missed person pixel without a reading
    np.testing.assert_array_equal(bg._counts(mask, truth, valid), [2, 1, 1])
    np.testing.assert_array_equal(bg._counts(mask, truth, np.ones_like(valid)), [2, 1, 2])
    with pytest.raises(ValueError, match="one shape"):
        bg._counts(mask, truth[:, :2], valid)


def test_depth_to_8_bits():
    depth = np.array([[0.0, 8.0, 4.0], [20.0, -1.0, np.nan]], np.float32)
    np.testing.assert_array_equal(encode_depth_u8(depth), [[0, 255, 128], [255, 0, 0]])
    assert encode_depth_u8(np.array([[0.0315]]), 8.0)[0, 0] == 2  # one level is 8 m / 254 = 3.15 cm


@pytest.mark.parametrize("size", [3, 5])
def test_opening_matches_scipy_and_removes_specks(size):
    rng = np.random.default_rng(size)
    mask = np.zeros((40, 40), bool)
    mask[5:35, 5:35] = rng.random((30, 30)) < 0.7
    mask[10:20, 10:20] = True
    element = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size)).astype(bool)
    np.testing.assert_array_equal(bg._open(mask, size), ndimage.binary_opening(mask, structure=element))
    assert bg._open(mask, size)[12:18, 12:18].all() and bg._open(mask, size).sum() < mask.sum()
    assert bg._open(mask, 0) is mask


# ----------------------------------------------------------------------------------- the cells, back-projected
def test_moving_cells_image_matches_the_per_pixel_loop():
    camera = Camera.look_at("cam", Intrinsics(80.0, 80.0, 39.5, 29.5, 80, 60), eye=(0.0, -2.9, 2.0), target=(0.0, 1.0, 0.7))
    room = (Box((-3, -3, -0.1), (3, 3, 0.0), "floor"), Box((-3, 3, 0), (3, 3.1, 3), "wall"))
    scene = Scene((camera,), room, (Blob((-1.0, 0.5), (1.0, 0.5), start_frame=5, end_frame=20),), n_frames=20)
    box = GridBox((-3, -3, 0), (3, 3, 3), 0.05)
    grid = OccupancyGrid(box, [camera])
    for frame in range(12):
        depth = scene.render(frame)
        grid.update(depth)
    fast = moving_cells_image(grid, camera, depth["cam"])
    slow = naive.label_image(camera, depth["cam"], box, (grid.state == MOVING).astype(np.int32), (0, 0, 0)) > 0
    assert fast.sum() > 100  # the blob is in view and moving
    assert (fast != slow).mean() < 2e-3  # float32 ray map vs float64 on cell borders


def test_moving_cells_image_is_empty_without_moving_cells():
    camera = Camera.look_at("cam", Intrinsics(40.0, 40.0, 19.5, 14.5, 40, 30), eye=(0.0, -2.0, 1.5), target=(0.0, 1.0, 0.5))
    grid = OccupancyGrid(GridBox((-2, -2, 0), (2, 2, 2), 0.1), [camera])
    assert not moving_cells_image(grid, camera, np.full((30, 40), 2.0, np.float32)).any()


# ----------------------------------------------------------------------------------- parameters
def test_subtractor_defaults_are_opencvs():
    mog2, knn = SubtractorParams("mog2").create(), SubtractorParams("knn").create()
    assert (mog2.getHistory(), mog2.getVarThreshold(), mog2.getDetectShadows()) == (500, 16.0, False)
    assert (knn.getHistory(), knn.getDist2Threshold(), knn.getDetectShadows()) == (500, 400.0, False)
    assert "varThreshold 16, learning rate auto, no opening" in SubtractorParams().describe()


@pytest.mark.parametrize("kwargs, match", [
    ({"kind": "gmm"}, "'mog2' or 'knn', got 'gmm'"), ({"history": 0}, "history an integer >= 1"),
    ({"threshold": -1.0}, "threshold > 0"), ({"learning_rate": 2.0}, "learning_rate -1"),
    ({"opening_px": 1.5}, "opening_px an integer"), ({"max_depth_m": 0.1}, "max_depth_m between"),
])
def test_bad_subtractor_params(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SubtractorParams(**kwargs)


def test_bad_hmm_params():
    with pytest.raises(ValueError, match="min_person_cells an integer >= 1, got 0"):
        bg.HMMMaskParams(min_person_cells=0)


# ----------------------------------------------------------------------------------- tables
def _row(sequence, method, p, r, f, ms, tuning=False):
    return BackgroundRow(sequence, method, p, r, f, ms, 10, 1, 1, 1, tuning)


def test_table_bolds_the_best_per_sequence_and_means_over_held_out_sequences():
    rows = [_row("a", "hmm", 0.9, 0.5, 0.6, 20.0), _row("a", "mog2", 0.5, 0.8, 0.7, 5.0),
            _row("b", "hmm", 0.8, 0.7, 0.75, 21.0, True), _row("b", "mog2", 0.8, 0.6, 0.7, 6.0, True)]
    text = background_table_markdown(rows)
    lines = text.splitlines()
    assert lines[0] == "| sequence | method | precision | recall | F1 | ms/frame |"
    assert lines[2] == "| a | hmm | **0.900** | 0.500 | 0.600 | 20.0 |"
    assert lines[3] == "|  | mog2 | 0.500 | **0.800** | **0.700** | **5.0** |"
    assert lines[4].startswith("| b (tuning) | hmm | **0.800** |") and lines[5].startswith("|  | mog2 | **0.800** |")
    assert lines[6:8] == ["| mean, all (2) | hmm | **0.850** | 0.600 | 0.675 | 20.5 |",
                          "|  | mog2 | 0.650 | **0.700** | **0.700** | **5.5** |"]
    assert lines[8] == "| mean, held out (1) | hmm | **0.900** | 0.500 | 0.600 | 20.0 |" and len(lines) == 10
    with pytest.raises(ValueError, match="at least one BackgroundRow"):
        background_table_markdown([])


def test_behaviour_table():
    rows = [BehaviourRow("hmm", 80, True, 0.0, 0.0), BehaviourRow("mog2", 300, False, 12.5, None)]
    lines = behaviour_table_markdown(rows).splitlines()
    assert lines[2] == "| hmm | **80 (2.7 s)** | **0.0** | **0.0** |"
    assert lines[3] == "| mog2 | > 300 (never) | 12.5 | - |"


# ----------------------------------------------------------------------------------- end to end
@pytest.fixture(scope="module")
def walk_in(tmp_path_factory):
    """1 s of the demo scene (the person walks in from the left edge of the view)."""
    return simulate(dataclasses.replace(demo_scenario(), duration_s=1.0), tmp_path_factory.mktemp("bg") / "walk", progress=False)


def test_compare_background_on_a_rendered_second(walk_in):
    rows = compare_background([walk_in], tuning_sequences=(walk_in.name,))
    assert [r.method for r in rows] == list(bg.DEFAULT_METHODS)
    truth = {r.true_positives + r.false_negatives for r in rows}
    assert len(truth) == 1 and truth.pop() > 1000  # every method is scored against the same person pixels
    for row in rows:
        assert row.frames == 30 and row.tuning and row.ms_per_frame > 0
        assert 0 <= row.precision <= 1 and 0 <= row.recall <= 1
        assert (row.precision, row.recall, row.f1) == mask_scores(row.true_positives, row.false_positives, row.false_negatives)
    hmm = next(r for r in rows if r.method == "hmm_cells")
    assert hmm.precision > 0.8 and hmm.recall > 0.3  # the person walks in: the grid sees them move
    assert "| walk (tuning) | hmm |" in background_table_markdown(rows)


def test_tuning_picks_the_best_of_its_trials(walk_in):
    space = {"history": (500,), "threshold": (9.0, 16.0), "learning_rate": (-1.0,), "opening_px": (0, 3)}
    result = tune_subtractor("mog2", [walk_in], space)
    assert len(result.trials) == 4
    assert result.best_f1 == max(f1 for _, f1 in result.trials)
    rows = compare_background([walk_in], methods=("mog2_tuned",), tuned={"mog2": result.best})
    assert rows[0].f1 == pytest.approx(result.best_f1)  # the search scores as the comparison does
    with pytest.raises(ValueError, match="keys"):
        tune_subtractor("mog2", [walk_in], {"history": (500,)})


def test_tuning_ties_go_to_opencvs_defaults(walk_in):
    # with a fixed learning rate MOG2's history changes nothing: the default 500 is reported
    space = {"history": (150, 500), "threshold": (16.0,), "learning_rate": (0.01,), "opening_px": (0,)}
    result = tune_subtractor("mog2", [walk_in], space)
    assert result.trials[0][1] == result.trials[1][1] and result.best.history == 500


def test_subtractors_keep_their_model_across_frames_without_the_grid(walk_in):
    """Regression (issue 5): without an HMM method, every frame re-created the subtractors, so every
    frame was OpenCV's first (all foreground)."""
    alone = compare_background([walk_in], methods=("mog2",))[0]
    beside = compare_background([walk_in], methods=("hmm", "mog2"))[1]
    counts = lambda r: (r.true_positives, r.false_positives, r.false_negatives)
    assert counts(alone) == counts(beside)
    assert alone.false_positives < 0.2 * 30 * 640 * 480


def test_bad_comparison_arguments(walk_in, tmp_path):
    with pytest.raises(ValueError, match="methods among"):
        compare_background([walk_in], methods=("vibe",))
    with pytest.raises(ValueError, match=r"tuned\['knn'\] a SubtractorParams of kind 'knn'"):
        compare_background([walk_in], methods=("knn_tuned",), tuned={"knn": SubtractorParams("mog2")})
    bare = tmp_path / "bare"
    simulate(dataclasses.replace(demo_scenario(), duration_s=0.1), bare, progress=False)
    for png in (bare / "masks" / "kinect").iterdir():
        png.unlink()
    with pytest.raises(ValueError, match="expected the simulator's person mask"):
        compare_background([bare], methods=("mog2",))


@pytest.fixture(scope="module")
def chair(tmp_path_factory):
    scenario = chair_scenario(duration_s=3.0, move_at_s=1.2)
    return scenario, simulate(scenario, tmp_path_factory.mktemp("bg") / "chair", progress=False)


def test_chair_behaviours_on_a_short_move(chair):
    scenario, folder = chair
    regions, start, end = moved_region(scenario, "chair")
    assert (start, end) == (36, 81) and regions["kinect"].sum() > 5000
    rows = {r.method: r for r in background_behaviours(folder, scenario, methods=("hmm", "hmm_cells", "mog2"))}
    assert rows["mog2"].false_cells_per_frame is None and rows["hmm_cells"].false_cells_per_frame >= 0
    assert rows["hmm"].false_cells_per_frame <= rows["hmm_cells"].false_cells_per_frame
    for row in rows.values():
        assert 0 <= row.release_frames <= scenario.n_frames - end
    # 9 frames after the move: the grid's new chair cells are still MOVING (psi keeps them ~2.5 s)
    assert not rows["hmm_cells"].released and rows["hmm_cells"].release_frames == scenario.n_frames - end


def test_bad_behaviour_arguments(chair):
    scenario, folder = chair
    with pytest.raises(ValueError, match="furniture name among"):
        moved_region(scenario, "couch")
    still = dataclasses.replace(scenario, furniture=(dataclasses.replace(scenario.furniture[0], moves=()),))
    with pytest.raises(ValueError, match="no moves"):
        moved_region(still, "chair")
    with pytest.raises(ValueError, match="warmup_frames in 0..35"):
        background_behaviours(folder, scenario, methods=("mog2",), warmup_frames=40)
    with pytest.raises(ValueError, match="expected the rendering of scenario"):
        background_behaviours(folder, chair_scenario(duration_s=4.0, move_at_s=1.2), methods=("mog2",))
    with pytest.raises(ValueError, match="move_at_s"):
        chair_scenario(duration_s=3.0, move_at_s=2.0)
