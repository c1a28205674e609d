"""Stage 3 inference (paper III-C): APF, PS and the combined filter on toy models, no rendering."""

from __future__ import annotations

import numpy as np
import pytest

from occlupose.filters import (APF, PRESETS, PS, Combined, ParticleFilter, StateModel, anneal_beta,
                               evaluations_per_frame, make_filter, survival_rate, systematic_resample)

SIZES = (6, 3, 4, 4, 4, 4)
NAMES = ("torso", "head", "left_arm", "right_arm", "left_leg", "right_leg")
EDGES = np.cumsum((0,) + SIZES)
PARTITIONS = tuple((n, np.arange(a, b)) for n, a, b in zip(NAMES, EDGES[:-1], EDGES[1:]))
TRUTH = np.random.default_rng(0).normal(0.0, 0.5, 25)
WIDTH = 0.05  # standard deviation of the toy likelihood


def gaussian(x, dofs):
    """Toy log weight: separable Gaussian centred on TRUTH, over the searched DOFs only."""
    return -0.5 * np.sum(((x[:, dofs] - TRUTH[dofs]) / WIDTH) ** 2, axis=1)


def flat(x, dofs):
    return np.zeros(x.shape[0])


def body_model(sigma=0.05, **limits):
    return StateModel(np.full(25, sigma), PARTITIONS, **limits)


def started(settings, seed=1, offset=0.2, model=None):
    f = ParticleFilter(model or body_model(), settings)
    rng = np.random.default_rng(seed)
    f.init(TRUTH + offset, np.full(25, 0.05), rng)
    return f, rng


def track(settings, n_frames=8, seed=1, **step):
    f, rng = started(settings, seed)
    return f, [f.step(gaussian, rng, **step) for _ in range(n_frames)]


# ------------------------------------------------------------------------------------ convergence

@pytest.mark.parametrize("name, tol", [("ours", 0.06), ("apf", 0.12), ("ps", 0.03)])
@pytest.mark.parametrize("seed", [1, 2])
def test_each_preset_converges_from_an_offset_start(name, tol, seed):
    _, estimates = track(PRESETS[name], seed=seed)
    first, last = np.abs(estimates[0].mean - TRUTH).max(), np.abs(estimates[-1].mean - TRUTH).max()
    assert last < tol < 0.2
    assert np.sqrt(np.mean((estimates[-1].mean - TRUTH) ** 2)) < tol / 2
    assert last < first


def test_estimate_is_the_weighted_mean_and_weights_sum_to_one():
    _, estimates = track(Combined(100, 3), n_frames=2)
    e = estimates[-1]
    assert e.weights.sum() == pytest.approx(1.0)
    np.testing.assert_allclose(e.mean, e.weights @ e.particles)
    assert e.particles.shape == (100, 25) and e.log_weights.shape == (100,)


def test_ps_weights_are_the_likelihood_as_is():
    _, estimates = track(PS(500), n_frames=2)
    e = estimates[-1]
    w = np.exp(e.log_weights - e.log_weights.max())
    np.testing.assert_allclose(e.weights, w / w.sum())
    assert e.survival == pytest.approx(survival_rate(e.weights))


@pytest.mark.parametrize("settings", [APF(200, 4), Combined(200, 3), Combined(200, 3, 0.3)])
def test_annealed_filters_end_on_the_target_survival(settings):
    _, estimates = track(settings, n_frames=2)
    assert estimates[-1].survival == pytest.approx(settings.survival, abs=1e-3)


def test_fit_grows_as_the_filter_converges():
    _, estimates = track(Combined(), n_frames=6)
    assert estimates[-1].fit > estimates[0].fit


# ------------------------------------------------------------------------------------ annealing, resampling

@pytest.mark.parametrize("target", [0.2, 0.5, 0.8])
@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e4])
def test_beta_bisection_hits_the_target_survival(target, scale):
    lw = scale * np.random.default_rng(3).normal(size=300)
    beta = anneal_beta(lw, target)
    w = np.exp(beta * (lw - lw.max()))
    assert survival_rate(w / w.sum()) == pytest.approx(target, abs=1e-3)


def test_beta_edge_cases():
    assert anneal_beta(np.zeros(10), 0.5) == 1.0  # any beta fits
    lw = np.array([0.0, -1.0] + [-np.inf] * 8)  # 2 of 10 finite: survival <= 0.2 for every beta
    assert anneal_beta(lw, 0.5) == 0.0


def test_systematic_resampling_counts_are_floor_or_ceil_of_n_w():
    rng = np.random.default_rng(4)
    w = rng.random(50) ** 3
    w /= w.sum()
    for _ in range(20):
        counts = np.bincount(systematic_resample(w, rng), minlength=50)
        assert counts.sum() == 50
        assert ((counts == np.floor(50 * w)) | (counts == np.ceil(50 * w))).all()


def test_systematic_resampling_is_unbiased_and_seeded():
    w = np.array([0.5, 0.3, 0.15, 0.05, 0.0])
    rng = np.random.default_rng(5)
    mean_counts = np.mean([np.bincount(systematic_resample(w, rng), minlength=5) for _ in range(4000)], axis=0)
    np.testing.assert_allclose(mean_counts, 5 * w, atol=0.03)
    assert mean_counts[-1] == 0  # zero weight never drawn
    a = systematic_resample(w, np.random.default_rng(6))
    np.testing.assert_array_equal(a, systematic_resample(w, np.random.default_rng(6)))


# ------------------------------------------------------------------------------------ calls and costs

def counting(log_weight=gaussian):
    calls = []

    def wrapped(x, dofs):
        assert not x.flags.writeable and not dofs.flags.writeable
        calls.append((x.shape[0], tuple(dofs)))
        return log_weight(x, dofs)
    return calls, wrapped


@pytest.mark.parametrize("settings, per_frame", [(APF(50, 7), 7), (PS(300), 6), (Combined(40, 3), 18)])
def test_log_weight_is_called_once_per_layer_with_the_whole_set(settings, per_frame):
    f, rng = started(settings)
    calls, lw = counting()
    for _ in range(3):
        e = f.step(lw, rng)
    assert len(calls) == 3 * per_frame
    assert {n for n, _ in calls} == {settings.n_particles}
    assert e.n_evaluations == per_frame * settings.n_particles == evaluations_per_frame(settings, f.model)


def test_partitioned_filters_search_the_partitions_in_kinematic_order():
    f, rng = started(Combined(20, 2))
    calls, lw = counting()
    f.step(lw, rng)
    assert [dofs for _, dofs in calls] == [tuple(d) for _, d in PARTITIONS for _ in range(2)]
    f, rng = started(APF(20, 2))
    calls, lw = counting()
    f.step(lw, rng)
    assert [dofs for _, dofs in calls] == [tuple(range(25))] * 2


def test_presets_are_the_papers_settings_and_their_costs():
    model = body_model()
    assert PRESETS["ours"] == Combined(200, 5, 0.3) and PRESETS["apf"] == APF(200, 10, 0.5) and PRESETS["ps"] == PS(2000)
    costs = {name: evaluations_per_frame(s, model) for name, s in PRESETS.items()}
    assert costs == {"ours": 200 * 5 * 6, "apf": 200 * 10, "ps": 2000 * 6}
    visible = model.dofs(["torso", "head", "left_arm", "right_arm"])
    assert evaluations_per_frame(PRESETS["ours"], model, visible) == 200 * 5 * 4


def test_make_filter_overrides():
    assert make_filter("ours", n_particles=100) == Combined(100, 5, 0.3)
    assert make_filter("apf", n_layers=3) == APF(200, 3)
    assert make_filter("ps", n_particles=10) == PS(10)
    with pytest.raises(ValueError, match=r"among \['apf', 'ours', 'ps'\], got 'pf'"):
        make_filter("pf")
    with pytest.raises(ValueError, match="Expected no n_layers for 'ps'"):
        make_filter("ps", n_layers=3)
    assert make_filter("apf", survival=0.3) == APF(200, 10, 0.3)
    assert make_filter("ours", n_layers=2, survival=0.2) == Combined(200, 2, 0.2)
    assert make_filter("ours", survival=0.5) == Combined(200, 5)  # Deutscher's rate
    with pytest.raises(ValueError, match="Expected no survival for 'ps'"):
        make_filter("ps", survival=0.3)


# ------------------------------------------------------------------------------------ occlusion, widen, limits

def test_hidden_dofs_are_left_untouched():
    f, rng = started(Combined(100, 3))
    visible = f.model.dofs(["torso", "head", "left_arm"])
    hidden = np.setdiff1d(np.arange(25), visible)
    before = f.particles.copy()
    calls, lw = counting()
    for _ in range(3):
        e = f.step(lw, rng, active=visible)
    np.testing.assert_array_equal(f.particles[:, hidden], before[:, hidden])
    np.testing.assert_allclose(e.mean[hidden], before[:, hidden].mean(axis=0))
    assert not np.array_equal(f.particles[:, visible], before[:, visible])
    assert [d for _, d in calls[:9]] == [tuple(range(6))] * 3 + [(6, 7, 8)] * 3 + [(9, 10, 11, 12)] * 3


def test_a_partly_hidden_partition_searches_its_visible_dofs_only():
    f, rng = started(Combined(30, 1))
    calls, lw = counting()
    f.step(lw, rng, active=np.r_[0:6, 9:11])
    assert [d for _, d in calls] == [tuple(range(6)), (9, 10)]


def test_widen_increases_the_spread_of_the_widened_dofs():
    widen = np.ones(25)
    widen[9:13] = 4.0
    spreads = []
    for factors in (None, widen):
        f, rng = started(APF(400, 3), seed=7)
        f.step(flat, rng, widen=factors)
        spreads.append(f.particles.std(axis=0))
    assert (spreads[1][9:13] > 2 * spreads[0][9:13]).all()
    np.testing.assert_allclose(spreads[1][13:], spreads[0][13:], rtol=0.2)


def test_limits_are_respected():
    lower, upper = TRUTH - 1.0, TRUTH - 0.1  # the true pose lies beyond the upper limits
    model = body_model(sigma=0.2, lower=lower, upper=upper)
    for settings in (APF(100, 3), PS(200), Combined(50, 2)):
        f, rng = started(settings, offset=-0.3, model=model)
        assert ((f.particles >= lower) & (f.particles <= upper)).all()
        for _ in range(5):
            e = f.step(gaussian, rng)
            assert ((e.particles >= lower) & (e.particles <= upper)).all()
            assert (e.particles == upper).any()  # clipped onto the limit, towards the true pose
        assert ((e.mean >= lower) & (e.mean <= upper)).all()


# ------------------------------------------------------------------------------------ reproducibility

@pytest.mark.parametrize("settings", [APF(50, 3), PS(100), Combined(30, 2)])
def test_same_seed_same_estimates_other_seed_different(settings):
    runs = [np.array([e.mean for e in track(settings, n_frames=2, seed=s)[1]]) for s in (11, 11, 12)]
    np.testing.assert_array_equal(runs[0], runs[1])
    assert not np.allclose(runs[0], runs[2])


def test_inputs_are_not_mutated_and_results_are_read_only():
    mean, spread = TRUTH + 0.1, np.full(25, 0.05)
    mean0, spread0 = mean.copy(), spread.copy()
    f = ParticleFilter(body_model(), APF(20, 2))
    rng = np.random.default_rng(0)
    f.init(mean, spread, rng)
    e = f.step(gaussian, rng)
    np.testing.assert_array_equal(mean, mean0)
    np.testing.assert_array_equal(spread, spread0)
    for a in (e.mean, e.particles, e.weights, e.log_weights, f.particles):
        assert not a.flags.writeable


# ------------------------------------------------------------------------------------ errors

def test_model_errors():
    with pytest.raises(ValueError, match="Expected sigma a non-empty 1-D array"):
        StateModel(np.full(25, -1.0), PARTITIONS)
    with pytest.raises(ValueError, match="cover DOFs 0..25 once each"):
        StateModel(np.ones(26), PARTITIONS)
    with pytest.raises(ValueError, match="unique partition names"):
        StateModel(np.ones(2), (("a", [0]), ("a", [1])))
    with pytest.raises(ValueError, match=r"lower with shape \(25,\), got shape \(3,\)"):
        body_model(lower=np.zeros(3))
    with pytest.raises(ValueError, match="lower <= upper"):
        body_model(lower=np.ones(25), upper=np.zeros(25))
    with pytest.raises(ValueError, match=r"names among .*got \['arm'\]"):
        body_model().dofs(["torso", "arm"])


def test_settings_errors():
    with pytest.raises(ValueError, match="n_particles an integer >= 1, got 0"):
        APF(0)
    with pytest.raises(ValueError, match="n_layers an integer >= 1, got 0"):
        Combined(10, 0)
    with pytest.raises(ValueError, match=r"survival in \(0, 1\), got 1.5"):
        APF(survival=1.5)
    with pytest.raises(ValueError, match="APF, PS or Combined, got dict"):
        ParticleFilter(body_model(), {})


def test_step_errors():
    f = ParticleFilter(body_model(), APF(10, 1))
    rng = np.random.default_rng(0)
    with pytest.raises(RuntimeError, match=r"init\(mean, spread, rng\) before"):
        f.step(gaussian, rng)
    with pytest.raises(ValueError, match=r"mean with shape \(25,\), got shape \(24,\)"):
        f.init(np.zeros(24), np.ones(25), rng)
    with pytest.raises(ValueError, match="numpy.random.Generator, got int"):
        f.init(np.zeros(25), np.ones(25), 0)
    f.init(TRUTH, np.ones(25), rng)
    with pytest.raises(ValueError, match=r"log_weight to return shape \(10,\), got shape \(10, 1\)"):
        f.step(lambda x, d: np.zeros((10, 1)), rng)
    with pytest.raises(ValueError, match="finite or -inf, got nan"):
        f.step(lambda x, d: np.full(10, np.nan), rng)
    with pytest.raises(ValueError, match=r"DOF indices in 0..24, got array\(\[25\]\)"):
        f.step(gaussian, rng, active=np.array([25]))
    with pytest.raises(ValueError, match=r"widen with shape \(25,\), got shape \(2,\)"):
        f.step(gaussian, rng, widen=np.ones(2))
    with pytest.raises(ValueError, match="widen factors finite and > 0"):
        f.step(gaussian, rng, widen=np.zeros(25))
    with pytest.raises(ValueError, match="positive sum"):
        systematic_resample(np.zeros(3), rng)


def test_impossible_particles_get_zero_weight():
    f, rng = started(APF(50, 2))
    e = f.step(lambda x, d: np.where(x[:, 0] > TRUTH[0] + 0.2, -np.inf, gaussian(x, d)), rng)
    assert (e.weights[e.log_weights == -np.inf] == 0).all()
    assert np.isfinite(e.mean).all()


@pytest.mark.parametrize("seed", range(6))
def test_beta_kernel_matches_its_numpy_twin(seed):
    import naive

    rng = np.random.default_rng(seed)
    lw = rng.normal(scale=10.0 ** rng.uniform(-3, 4), size=int(rng.integers(2, 500)))
    lw[rng.random(lw.size) < 0.2] = -np.inf
    for target in (0.1, 0.5, 0.9):
        assert anneal_beta(lw, target) == pytest.approx(naive.anneal_beta(lw, target), rel=1e-9, abs=1e-12)


def test_a_periodic_yaw_wraps_and_averages_on_the_circle():
    """A body facing -x has yaw particles on both sides of pi: clipping would pile them at the limit
    and a plain mean of +3.1 and -3.1 would face +x."""
    model = StateModel(np.full(25, 0.05), PARTITIONS, np.full(25, -1.0), np.full(25, 1.0), periodic=(3,))
    assert model.lower[3] == -np.pi and model.upper[3] == np.pi
    x = np.zeros((400, 25))
    x[:, 3] = np.pi - 0.01
    moved = model.propagate(x, np.array([3]), np.full(25, 0.1), np.random.default_rng(0))
    assert (moved[:, 3] < 0).mean() > 0.3 and np.all(np.abs(moved[:, 3]) <= np.pi)  # wrapped, not clipped at pi
    assert abs(np.cos(model.mean(moved)[3] - np.pi)) > 0.99  # the circular mean faces -x
    x[:, 0] = 5.0
    assert model.limit(x)[0, 0] == 1.0  # the others are still clipped
    with pytest.raises(ValueError, match="periodic"):
        StateModel(np.full(25, 0.05), PARTITIONS, periodic=(25,))


def test_a_filter_tracks_a_yaw_across_pi():
    model = StateModel(np.full(25, 0.05), PARTITIONS, periodic=(3,))
    target = np.zeros(25)
    target[3] = -np.pi + 0.05

    def around(x, dofs):
        return -50.0 * ((1 - np.cos(x[:, 3] - target[3])) + np.sum((x[:, 4:] - target[4:]) ** 2, axis=1) + np.sum(x[:, :3] ** 2, axis=1))

    pf = ParticleFilter(model, APF(200, 5))
    start = np.zeros(25)
    start[3] = np.pi - 0.1  # 0.15 rad away, across the cut
    rng = np.random.default_rng(2)
    pf.init(start, np.full(25, 0.02), rng)
    for _ in range(6):
        estimate = pf.step(around, rng)
    assert np.cos(estimate.mean[3] - target[3]) > np.cos(0.05)
