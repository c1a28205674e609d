"""Stage 3 inference (paper III-C): the annealed particle filter, partitioned sampling, and both combined.

The filters see a state layout, never a body. A :class:`StateModel` gives the state size, the
partitions in kinematic order, the motion model's per-DOF standard deviations and optional limits
(III-C-1: ``x^(m-1) = x^(m) + B^(m)``, ``B^(m) ~ N(0, P_m)``, ``P = diag(sigma**2)``, then clip).
The observation is a ``log_weight(particles (N, dim), dofs (k,)) -> (N,)`` callable given to every
:meth:`ParticleFilter.step` (the tracker's is ``-sigma`` of III-C-2, computed by the renderer): it is
called once per layer with the whole particle set, ``dofs`` naming the DOFs searched in that layer.

One search engine runs three plans. A plan is a list of stages; a stage searches some DOFs with
``n_layers`` layers of *diffuse -> weigh -> resample*:

==========  ======================================  ========  ===================================
filter      stages per frame                        layers    weights ``w ∝ exp(beta * log_w)``
==========  ======================================  ========  ===================================
APF         one: every active DOF                   M = 10    beta_m by bisection (annealed)
PS          one per partition, kinematic order      1         beta = 1 (the likelihood as is)
Combined    one per active partition                M = 5     beta_m by bisection (annealed)
==========  ======================================  ========  ===================================

APF is Deutscher et al. 2000, PS is MacCormick & Isard 2000, Combined is the paper's "OURS" after
Bandouch et al. 2008 (an annealed search inside each partition of PS), run over the visible DOFs only.

Conventions:

* Annealing (Deutscher): in each layer ``beta_m`` is set by bisection so that the survival rate
  ``alpha_m = ESS / N`` of the weights equals ``survival`` (Deutscher's 0.5 for APF, 0.3 for
  Combined, see :data:`PRESETS`); after resampling, the next
  layer's diffusion covariance is scaled by ``alpha_m`` (standard deviation by ``sqrt(alpha_m)``),
  restarting from ``P`` (times ``widen``) at every stage.
* Resampling is systematic, with one uniform draw from ``rng`` per layer.
* Inactive (hidden) DOFs are neither diffused nor resampled: their columns of the particle set are
  left untouched and their estimate is the plain mean of those columns (paper III-D).
* The particle set is kept between frames: frame t starts from the resampled set of frame t-1.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass, replace
from types import MappingProxyType

import numpy as np

from ._jit import njit_strict_serial

__all__ = ["LogWeight", "StateModel", "Stage", "APF", "PS", "Combined", "FilterEstimate", "ParticleFilter",
           "PRESETS", "make_filter", "anneal_beta", "survival_rate", "systematic_resample", "evaluations_per_frame"]

LogWeight = Callable[[np.ndarray, np.ndarray], np.ndarray]


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _vector(value, dim: int, what: str) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if a.shape != (dim,):
        raise ValueError(f"Expected {what} with shape ({dim},), got shape {a.shape}")
    return a


def _check_rng(rng) -> None:
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"Expected rng a numpy.random.Generator, got {type(rng).__name__}")


# ----------------------------------------------------------------------------------------------- model

@dataclass(frozen=True, eq=False)
class StateModel:
    """What the filters know of the body: a state layout and the motion model (paper III-C-1).

    sigma : (dim,) float, diffusion standard deviation per DOF (state units, metres or radians).
    partitions : ((name, dofs), ...) in kinematic order (root first); disjoint, covering 0..dim-1.
    lower, upper : (dim,) float or None, limits per DOF, applied by clipping after diffusion.
    periodic : DOF indices that are angles on a circle (a yaw): wrapped into [-pi, pi) instead of
        clipped, and averaged on the circle (a body facing -x has particles on both sides of pi).
    """

    sigma: np.ndarray
    partitions: tuple[tuple[str, np.ndarray], ...]
    lower: np.ndarray | None = None
    upper: np.ndarray | None = None
    periodic: tuple[int, ...] = ()

    def __post_init__(self):
        sigma = np.array(self.sigma, dtype=float)
        if sigma.ndim != 1 or sigma.size == 0 or not np.isfinite(sigma).all() or (sigma < 0).any():
            raise ValueError(f"Expected sigma a non-empty 1-D array of finite values >= 0, got {self.sigma!r}")
        dim = sigma.size
        parts = tuple((str(name), _frozen(np.array(dofs, dtype=np.intp).ravel())) for name, dofs in self.partitions)
        names = [name for name, _ in parts]
        if len(set(names)) != len(names):
            raise ValueError(f"Expected unique partition names, got {names}")
        every = np.concatenate([dofs for _, dofs in parts]) if parts else np.empty(0, np.intp)
        if np.sort(every).tolist() != list(range(dim)):
            raise ValueError(f"Expected partitions that cover DOFs 0..{dim - 1} once each, got {sorted(every.tolist())}")
        lower = np.full(dim, -np.inf) if self.lower is None else _vector(self.lower, dim, "lower").copy()
        upper = np.full(dim, np.inf) if self.upper is None else _vector(self.upper, dim, "upper").copy()
        if (np.isnan(lower) | np.isnan(upper) | (lower > upper)).any():
            bad = int(np.flatnonzero(~(lower <= upper))[0])
            raise ValueError(f"Expected lower <= upper for every DOF, got lower={lower[bad]}, upper={upper[bad]} at DOF {bad}")
        periodic = tuple(sorted({int(i) for i in self.periodic}))
        if any(not 0 <= i < dim for i in periodic):
            raise ValueError(f"Expected periodic DOF indices in 0..{dim - 1}, got {self.periodic!r}")
        lower[list(periodic)], upper[list(periodic)] = -np.pi, np.pi
        object.__setattr__(self, "periodic", periodic)
        for name, value in (("sigma", sigma), ("partitions", parts), ("lower", lower), ("upper", upper)):
            object.__setattr__(self, name, _frozen(value) if isinstance(value, np.ndarray) else value)

    @property
    def dim(self) -> int:
        return self.sigma.size

    def dofs(self, names: Collection[str]) -> np.ndarray:
        """The sorted DOF indices of the partitions named (e.g. the visible ones), ``(k,) intp``."""
        known = dict(self.partitions)
        unknown = [n for n in names if n not in known]
        if unknown:
            raise ValueError(f"Expected partition names among {list(known)}, got {unknown}")
        return np.sort(np.concatenate([known[n] for n in names])) if names else np.empty(0, np.intp)

    def split(self, active: np.ndarray) -> list[tuple[str, np.ndarray]]:
        """The partitions restricted to the ``active`` DOFs, in kinematic order, the empty ones dropped."""
        parts = [(name, dofs[np.isin(dofs, active)]) for name, dofs in self.partitions]
        return [(name, dofs) for name, dofs in parts if dofs.size]

    def limit(self, x: np.ndarray) -> np.ndarray:
        """States ``(..., dim)`` into the limits: periodic DOFs wrapped into [-pi, pi), the others clipped."""
        out = np.clip(x, self.lower, self.upper)
        for i in self.periodic:
            out[..., i] = (x[..., i] + np.pi) % (2 * np.pi) - np.pi
        return out

    def propagate(self, particles: np.ndarray, dofs: np.ndarray, std: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """``x + B`` on the columns ``dofs`` only, ``B ~ N(0, diag(std[dofs]**2))``, limited; a new array."""
        moved = particles.copy()
        noise = rng.standard_normal((particles.shape[0], dofs.size)) * std[dofs]
        moved[:, dofs] += noise
        return self.limit(moved) if dofs.size else moved

    def mean(self, particles: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
        """The (weighted) mean state ``(dim,)``: periodic DOFs averaged on the circle."""
        w = np.full(particles.shape[0], 1.0 / particles.shape[0]) if weights is None else weights
        mean = w @ particles
        for i in self.periodic:
            mean[i] = np.arctan2(w @ np.sin(particles[:, i]), w @ np.cos(particles[:, i]))
        return self.limit(mean)


# ----------------------------------------------------------------------------------------------- plans

@dataclass(frozen=True, eq=False)
class Stage:
    """DOFs searched by ``n_layers`` layers; ``survival`` None means beta = 1 (no annealing)."""

    name: str
    dofs: np.ndarray
    n_layers: int
    survival: float | None


def _check_settings(s) -> None:
    if not isinstance(s.n_particles, int) or s.n_particles < 1:
        raise ValueError(f"Expected n_particles an integer >= 1, got {s.n_particles!r}")
    if hasattr(s, "n_layers") and (not isinstance(s.n_layers, int) or s.n_layers < 1):
        raise ValueError(f"Expected n_layers an integer >= 1, got {s.n_layers!r}")
    if hasattr(s, "survival") and not 0 < s.survival < 1:
        raise ValueError(f"Expected survival in (0, 1), got {s.survival!r}")


@dataclass(frozen=True)
class APF:
    """Annealed particle filter (Deutscher et al. 2000): every DOF at once, ``n_layers`` layers (paper IV: 200, 10)."""

    n_particles: int = 200
    n_layers: int = 10
    survival: float = 0.5

    def __post_init__(self):
        _check_settings(self)

    def stages(self, model: StateModel, active: np.ndarray) -> list[Stage]:
        return [Stage("all", active, self.n_layers, self.survival)]


@dataclass(frozen=True)
class PS:
    """Partitioned sampling (MacCormick & Isard 2000): one diffuse-weigh-resample per partition (paper IV: 2000)."""

    n_particles: int = 2000

    def __post_init__(self):
        _check_settings(self)

    def stages(self, model: StateModel, active: np.ndarray) -> list[Stage]:
        return [Stage(name, dofs, 1, None) for name, dofs in model.split(active)]


@dataclass(frozen=True)
class Combined:
    """The paper's filter ("OURS", after Bandouch et al. 2008): an annealed search in each partition (IV: 200, 5).
    ``survival`` defaults to Deutscher's 0.5 here; the "ours" preset of :data:`PRESETS` uses 0.3."""

    n_particles: int = 200
    n_layers: int = 5
    survival: float = 0.5

    def __post_init__(self):
        _check_settings(self)

    def stages(self, model: StateModel, active: np.ndarray) -> list[Stage]:
        return [Stage(name, dofs, self.n_layers, self.survival) for name, dofs in model.split(active)]


Settings = APF | PS | Combined
#: The paper's settings (IV). The survival rate is not in the paper: APF keeps Deutscher's 0.5; OURS
#: uses 0.3, chosen as the paper chose its particle counts, on the no-occlusion sequence
#: (docs/decisions.md, "Annealing survival rate").
PRESETS: Mapping[str, Settings] = MappingProxyType({"ours": Combined(200, 5, 0.3), "apf": APF(200, 10, 0.5), "ps": PS(2000)})


def make_filter(name: str, n_particles: int | None = None, n_layers: int | None = None,
                survival: float | None = None) -> Settings:
    """The preset ``name`` ("ours", "apf", "ps") with ``n_particles`` / ``n_layers`` / ``survival`` overridden when given."""
    if name not in PRESETS:
        raise ValueError(f"Expected a filter name among {sorted(PRESETS)}, got {name!r}")
    settings = PRESETS[name]
    if n_layers is not None and not hasattr(settings, "n_layers"):
        raise ValueError(f"Expected no n_layers for {name!r} (one pass per partition), got n_layers={n_layers!r}")
    if survival is not None and not hasattr(settings, "survival"):
        raise ValueError(f"Expected no survival for {name!r} (no annealing: beta = 1), got survival={survival!r}")
    changes = {k: v for k, v in (("n_particles", n_particles), ("n_layers", n_layers), ("survival", survival)) if v is not None}
    return replace(settings, **changes)


def evaluations_per_frame(settings: Settings, model: StateModel, active=None) -> int:
    """Particle evaluations of ``log_weight`` per frame: particles x layers x stages."""
    active = np.arange(model.dim) if active is None else np.asarray(active, dtype=np.intp)
    return settings.n_particles * sum(stage.n_layers for stage in settings.stages(model, active))


# ----------------------------------------------------------------------------------------------- weights

def _normalised(log_weights: np.ndarray, beta: float) -> np.ndarray:
    finite = np.isfinite(log_weights)
    if not finite.any():
        return np.full(log_weights.size, 1.0 / log_weights.size)
    shifted = np.where(finite, log_weights - log_weights[finite].max(), 0.0)
    z = np.where(finite, beta * shifted, -np.inf)
    w = np.exp(z)
    return w / w.sum()


def survival_rate(weights: np.ndarray) -> float:
    """Deutscher's survival rate ``alpha = ESS / N = 1 / (N * sum w**2)`` of normalised weights (N,)."""
    return float(1.0 / (weights.size * np.square(weights).sum()))


@njit_strict_serial
def _survival_at(shifted, n, beta):
    """ESS / n of ``w ∝ exp(beta * shifted)`` (shifted <= 0, the finite log weights minus their max)."""
    s1, s2 = 0.0, 0.0
    for v in shifted:
        w = np.exp(beta * v)
        s1 += w
        s2 += w * w
    return s1 * s1 / (n * s2)


@njit_strict_serial
def _anneal_kernel(shifted, n, survival, n_iter):
    """Bisection of :func:`anneal_beta` on the finite shifted log weights (max 0, min < 0)."""
    lo, hi = 0.0, -1.0 / shifted.min()
    while _survival_at(shifted, n, hi) > survival and hi < 1e12:
        lo, hi = hi, 4.0 * hi
    for _ in range(n_iter):
        mid = 0.5 * (lo + hi)
        if _survival_at(shifted, n, mid) > survival:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def anneal_beta(log_weights: np.ndarray, survival: float = 0.5, n_iter: int = 60) -> float:
    """The exponent beta >= 0 with ``survival_rate(w ∝ exp(beta * log_weights)) ~= survival``, by bisection.

    The survival rate decreases with beta. Returns 1.0 when every log weight is equal (any beta
    fits), 0.0 when even beta -> 0 (uniform over the finite ones) survives less than ``survival``.
    (The bisection runs in a numba kernel; tests/naive.py holds its NumPy twin.)
    """
    lw = np.asarray(log_weights, dtype=float)
    finite = lw[np.isfinite(lw)]
    if finite.size == 0 or finite.max() == finite.min():
        return 1.0
    if finite.size / lw.size <= survival:  # the survival rate at beta -> 0: uniform over the finite ones
        return 0.0
    return float(_anneal_kernel(np.ascontiguousarray(finite - finite.max()), lw.size, float(survival), int(n_iter)))


def systematic_resample(weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Indices ``(N,) intp`` drawn by systematic resampling: index i appears floor(N w_i) or ceil(N w_i) times."""
    _check_rng(rng)
    w = np.asarray(weights, dtype=float)
    if w.ndim != 1 or w.size == 0 or not np.isfinite(w).all() or (w < 0).any() or w.sum() <= 0:
        raise ValueError(f"Expected weights a non-empty 1-D array of finite values >= 0 with a positive sum, got {weights!r}")
    cumulative = np.cumsum(w / w.sum())
    cumulative[-1] = 1.0
    u = (rng.random() + np.arange(w.size)) / w.size
    return np.searchsorted(cumulative, u, side="right")


# ----------------------------------------------------------------------------------------------- engine

@dataclass(frozen=True, eq=False)
class FilterEstimate:
    """One frame's output of a filter (paper III-D).

    mean : (dim,) chi_t = sum_i w_i x_i over the active DOFs; the plain mean of the kept columns elsewhere.
    particles : (N, dim) the last layer's weighted set (before its resampling); weights : (N,) sum 1.
    log_weights : (N,) the last layer's ``log_weight`` (not annealed).
    survival : ESS / N of the last layer's weights (~ the target when annealed; informative for PS).
    fit : the confidence: sum over stages of the last layer's weighted mean ``log_weight`` (higher is
        better; the tracker's ``-sigma``); comparable between frames of one filter and one set of active DOFs.
    n_evaluations : particle evaluations of ``log_weight`` this frame (particles x layers x stages).
    """

    mean: np.ndarray
    particles: np.ndarray
    weights: np.ndarray
    log_weights: np.ndarray
    survival: float
    fit: float
    n_evaluations: int


def _evaluate(log_weight: LogWeight, particles: np.ndarray, dofs: np.ndarray) -> np.ndarray:
    view = particles.view()
    view.setflags(write=False)
    lw = np.asarray(log_weight(view, dofs), dtype=float)
    if lw.shape != (particles.shape[0],):
        raise ValueError(f"Expected log_weight to return shape ({particles.shape[0]},), got shape {lw.shape}")
    if np.isnan(lw).any() or (lw == np.inf).any():
        raise ValueError(f"Expected log_weight values finite or -inf, got {lw[np.isnan(lw) | (lw == np.inf)][0]}")
    return lw


def _resample(particles: np.ndarray, index: np.ndarray, moving: np.ndarray) -> np.ndarray:
    out = particles.copy()
    out[:, moving] = particles[np.ix_(index, moving)]
    return out


def _search(x, stage, log_weight, model, std, moving, rng):
    """One stage: ``n_layers`` x (diffuse, weigh, anneal, resample), the diffusion shrinking by alpha_m. A
    ``log_weight`` with a ``search_stage`` method runs the stage itself, compiled, with the same result
    (:mod:`occlupose.compiled_search`); this loop is the reference."""
    compiled = getattr(log_weight, "search_stage", None)
    if compiled is not None:
        return compiled(x, stage, model, std, moving, rng)
    scale = 1.0
    for _ in range(stage.n_layers):
        x = model.propagate(x, stage.dofs, scale * std, rng)
        lw = _evaluate(log_weight, x, _frozen(stage.dofs.copy()))
        beta = 1.0 if stage.survival is None else anneal_beta(lw, stage.survival)
        w = _normalised(lw, beta)
        weighted, alpha = (x, w, lw), survival_rate(w)
        x = _resample(x, systematic_resample(w, rng), moving)
        scale *= np.sqrt(alpha)
    return x, weighted


class ParticleFilter:
    """A filter over frames: the plan of ``settings`` on ``model``, the particle set kept between frames."""

    def __init__(self, model: StateModel, settings: Settings):
        if not isinstance(settings, (APF, PS, Combined)):
            raise ValueError(f"Expected settings an APF, PS or Combined, got {type(settings).__name__}")
        self.model, self.settings = model, settings
        self._particles: np.ndarray | None = None

    @property
    def particles(self) -> np.ndarray:
        """(N, dim) the current, resampled (unweighted) particle set; read-only."""
        if self._particles is None:
            raise RuntimeError("Expected init(mean, spread, rng) before reading particles")
        return self._particles

    def init(self, mean, spread, rng: np.random.Generator) -> None:
        """Draw N particles ``mean + spread * N(0, 1)`` per DOF, clipped to the limits. mean, spread : (dim,)."""
        _check_rng(rng)
        mean, spread = _vector(mean, self.model.dim, "mean"), _vector(spread, self.model.dim, "spread")
        if not (np.isfinite(mean).all() and np.isfinite(spread).all() and (spread >= 0).all()):
            raise ValueError(f"Expected finite mean and finite spread >= 0, got mean={mean}, spread={spread}")
        x = mean + spread * rng.standard_normal((self.settings.n_particles, self.model.dim))
        self._particles = _frozen(self.model.limit(x))

    def translate(self, dofs, delta) -> None:
        """Move every particle by ``delta`` on ``dofs`` (e.g. the root following its label)."""
        x = self.particles.copy()
        x[:, list(dofs)] += np.asarray(delta, dtype=np.float64)
        self._particles = _frozen(self.model.limit(x))

    def set_columns(self, dofs, values) -> None:
        """Set DOFs ``dofs`` of every particle to ``values`` (e.g. a hidden part placed by a rule), limited."""
        x = self.particles.copy()
        x[:, list(dofs)] = np.asarray(values, dtype=np.float64)
        self._particles = _frozen(self.model.limit(x))

    def step(self, log_weight: LogWeight, rng: np.random.Generator, active=None, widen=None) -> FilterEstimate:
        """One frame. active : (k,) DOF indices estimated (None: all; see :meth:`StateModel.dofs`);
        widen : (dim,) factors > 0 on the diffusion standard deviation of this frame (None: 1)."""
        _check_rng(rng)
        x = self.particles
        active = self._active(active)
        std = self.model.sigma * (1.0 if widen is None else self._widen(widen))
        fit, n_evaluations = 0.0, 0
        for stage in self.settings.stages(self.model, active):
            x, (xw, w, lw) = _search(x, stage, log_weight, self.model, std, active, rng)
            fit += float(np.sum(w * np.where(w > 0, lw, 0.0)))
            n_evaluations += stage.n_layers * x.shape[0]
        self._particles = _frozen(x)
        mean = self.model.mean(x)
        mean[active] = self.model.mean(xw, w)[active]
        return FilterEstimate(_frozen(mean), _frozen(xw), _frozen(w), _frozen(lw), survival_rate(w), fit, n_evaluations)

    def _active(self, active) -> np.ndarray:
        if active is None:
            return np.arange(self.model.dim)
        a = np.asarray(active)
        if a.ndim != 1 or a.size == 0 or not np.issubdtype(a.dtype, np.integer) or a.min() < 0 or a.max() >= self.model.dim:
            raise ValueError(f"Expected active a non-empty 1-D array of DOF indices in 0..{self.model.dim - 1}, got {active!r}")
        return np.unique(a).astype(np.intp)

    def _widen(self, widen) -> np.ndarray:
        w = _vector(widen, self.model.dim, "widen")
        if not (np.isfinite(w).all() and (w > 0).all()):
            raise ValueError(f"Expected widen factors finite and > 0, got {w}")
        return w
