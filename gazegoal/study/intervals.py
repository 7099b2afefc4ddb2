"""The study's interval and verdict rule, and the simulation of its design that calibrates them.

A comparison of two settings has, per training seed, the paired per-episode differences in success
(``{seed: array of -1, 0, 1}``). Training seeds dominate the variance (docs/hypotheses.md, power),
so the unit of replication is the seed: the interval is Student's t over the per-seed mean
differences, with S - 1 degrees of freedom. Each seed's mean already carries its episodes' noise,
so the one interval covers both levels. With one seed the spread between seeds is unknown and the
interval is the whole range. Its level, 97 %, was chosen by simulation: near the ceiling (success
0.99) the per-seed differences are skewed and a 95 % t-interval calls a difference at H3's margin
"supported" about 3.5 % of the time; at 97 % that rate stays at or below 2.5 % in every simulated
design.

The design is simulated (:class:`Design`, :func:`simulate`) to check that the rule keeps its error
rates at 3 and 5 seeds: ``tests/bench/bench_intervals.py`` prints coverage and the rate at which a
true difference at the margin is called "supported" (nominal 2.5 %), for this interval and for the
two-level percentile bootstrap the study used first (:func:`bootstrap`), which resamples 3-5 seeds
and is too narrow for it (docs/hypotheses.md, the change of 2026-12-22).

    >>> iv = seed_interval({0: np.array([1, 0, 1, 0]), 1: np.array([1, 1, 0, 1]), 2: np.array([0, 1, 1, 1])})
    >>> round(iv.mean, 3), round(iv.low, 3), round(iv.high, 3)
    (0.667, 0.196, 1.0)
    >>> verdict(iv.low, iv.high, 0.0), verdict(-0.2, 0.1, 0.0), verdict(-0.30, -0.12, -0.10)
    ('supported', 'undetermined', 'refuted')
    >>> holm([0.01, 0.04, 0.03])
    [0.03, 0.06, 0.06]
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

CONFIDENCE = 0.97  # two-sided, calibrated (above): a one-sided verdict errs at most ERROR
ERROR = 0.025  # the verdict rule's one-sided error rate, as docs/hypotheses.md fixed it
ALPHA = (1 - CONFIDENCE) / 2  # the one-sided level each verdict is read at (a Holm-adjusted p against it)
LEVEL = f"{CONFIDENCE:.0%}".replace("%", " %")  # the paired intervals' level, as the pages print it
RESAMPLES = 10_000  # the first interval's bootstrap resamples


def half_width(seed_sd, seeds: int, confidence: float = CONFIDENCE):
    """The t-interval's half-width over ``seeds`` seeds whose paired means spread ``seed_sd``."""
    from scipy.stats import t  # here: scipy.stats takes a second to import

    return t.ppf(0.5 + confidence / 2, seeds - 1) * np.asarray(seed_sd) / np.sqrt(seeds)


def t_bounds(means: np.ndarray, confidence: float = CONFIDENCE) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean, lower and upper bound of the t-interval over the last axis (the seeds), clipped to the
    range of a difference in success, [-1, 1]; with one seed, the whole range."""
    means = np.asarray(means, dtype=float)
    seeds = means.shape[-1]
    centre = means.mean(-1)
    if seeds < 2:
        return centre, np.full_like(centre, -1.0), np.full_like(centre, 1.0)
    half = half_width(means.std(-1, ddof=1), seeds, confidence)
    return centre, np.clip(centre - half, -1, 1), np.clip(centre + half, -1, 1)


@dataclass(frozen=True)
class Interval:
    """A paired difference over training seeds: its mean over the seeds' means, the 95 % t-interval,
    the seeds and the standard deviation of the per-seed differences (the sigma of the power note)."""

    mean: float
    low: float
    high: float
    seeds: int
    seed_sd: float | None  # None with one seed

    def p_above(self, margin: float) -> float:
        """One-sided p-value of "the difference is at most ``margin``" (small: supported)."""
        return _p(self, margin, +1)

    def p_below(self, margin: float) -> float:
        """One-sided p-value of "the difference is at least ``margin``" (small: refuted)."""
        return _p(self, margin, -1)


def _p(iv: Interval, margin: float, side: int) -> float:
    from scipy.stats import t

    if iv.seed_sd is None:
        return 1.0
    distance = side * (iv.mean - margin)
    if iv.seed_sd == 0:  # every seed the same: the interval is a point
        return 0.0 if distance > 0 else 1.0
    return float(t.sf(distance / (iv.seed_sd / np.sqrt(iv.seeds)), iv.seeds - 1))


def seed_interval(diffs: dict[int, np.ndarray], confidence: float = CONFIDENCE) -> Interval:
    """The t-interval of the mean paired difference over training seeds (``{seed: episode diffs}``)."""
    groups = list(diffs.values())
    if not groups or any(len(g) == 0 for g in groups):
        raise ValueError("seed_interval: expected at least one seed with episodes")
    means = np.array([np.mean(g) for g in groups])
    mean, low, high = t_bounds(means, confidence)
    return Interval(float(mean), float(low), float(high), len(means),
                    float(means.std(ddof=1)) if len(means) > 1 else None)


def verdict(low: float, high: float, margin: float) -> str:
    """docs/hypotheses.md's rule: the interval wholly above the margin supports, wholly below refutes."""
    if low > margin:
        return "supported"
    if high < margin:
        return "refuted"
    return "undetermined"


def holm(pvalues: list[float]) -> list[float]:
    """Holm's step-down adjustment of a family's p-values, in their order."""
    order = np.argsort(pvalues, kind="stable")
    adjusted, running = np.empty(len(pvalues)), 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (len(pvalues) - rank) * pvalues[i]))
        adjusted[i] = running
    return [round(float(p), 12) for p in adjusted]


def bootstrap(diffs: dict[int, np.ndarray], resamples: int = RESAMPLES, confidence: float = 0.95,
              seed: int = 0) -> tuple[float, float, float]:
    """The study's first interval (at its level, 95 %), kept for the calibration's comparison: the
    mean paired difference and its percentile interval from a two-level bootstrap (training seeds
    resampled with replacement, then each drawn seed's episodes)."""
    groups = list(diffs.values())
    if not groups or any(len(g) == 0 for g in groups):
        raise ValueError("bootstrap: expected at least one seed with episodes")
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, len(groups), size=(resamples, len(groups)))
    slot_means = np.empty(picks.shape)
    for g, group in enumerate(groups):
        drawn = picks == g
        episodes = rng.integers(0, len(group), size=(int(drawn.sum()), len(group)))
        slot_means[drawn] = group[episodes].mean(1)
    alpha = (1 - confidence) / 2
    low, high = np.quantile(slot_means.mean(1), [alpha, 1 - alpha])
    return float(np.mean([g.mean() for g in groups])), float(low), float(high)


@dataclass(frozen=True)
class Design:
    """One simulated comparison of settings A and B with the study's shape: ``seeds`` training
    seeds x ``episodes`` paired episodes. Each seed's success rate of each setting is its setting's
    rate plus a normal seed effect (sd ``sigma`` / sqrt 2 each, so the per-seed difference has sd
    ``sigma`` before clipping to [0, 1]); with probability ``collapse`` a seed's policy collapses to
    a fifth of its rate (OpenCap's seeds that made 0/20 or 12/50). B's rate is ``base``; A's is
    solved so that the true mean paired difference, clipping and collapses included, is ``effect``.
    Paired episodes share an initial state: with probability ``rho`` their outcomes come from one
    uniform draw (both succeed on the easy states), otherwise independently."""

    seeds: int
    effect: float
    sigma: float
    base: float = 0.9
    episodes: int = 50
    collapse: float = 0.0
    rho: float = 0.5

    def __post_init__(self):
        for name, value, low, high in (("seeds", self.seeds, 1, 1000), ("episodes", self.episodes, 1, 100_000),
                                       ("effect", self.effect, -1, 1), ("sigma", self.sigma, 0, 1),
                                       ("base", self.base, 0, 1), ("collapse", self.collapse, 0, 1),
                                       ("rho", self.rho, 0, 1)):
            if not low <= value <= high:
                raise ValueError(f"Design.{name}: expected a value in [{low}, {high}], got {value}")


def _seed_rates(design: Design, centre_a: float, noise: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-seed success rates of A and B from standard normals and uniforms ``noise`` (..., 4)."""
    spread = design.sigma / np.sqrt(2)
    keep = lambda u: np.where(u < design.collapse, 0.2, 1.0)  # noqa: E731
    a = np.clip(centre_a + spread * noise[..., 0], 0, 1) * keep(noise[..., 2])
    b = np.clip(design.base + spread * noise[..., 1], 0, 1) * keep(noise[..., 3])
    return a, b


def _noise(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    return np.concatenate([rng.standard_normal((*shape, 2)), rng.random((*shape, 2))], axis=-1)


@lru_cache(maxsize=None)
def centre_of_a(design: Design, draws: int = 200_000) -> float:
    """A's rate before seed effects for which the true mean difference is ``design.effect`` (by
    bisection on common random numbers); ValueError where no rate reaches it."""
    noise = _noise(np.random.default_rng(12345), (draws,))
    gap = lambda c: float(np.mean(np.subtract(*_seed_rates(design, c, noise)))) - design.effect  # noqa: E731
    low, high = -1.0, 2.0
    if gap(low) > 0 or gap(high) < 0:
        raise ValueError(f"{design}: no rate of A gives a mean difference of {design.effect}")
    for _ in range(40):
        mid = (low + high) / 2
        low, high = (mid, high) if gap(mid) < 0 else (low, mid)
    return (low + high) / 2


def simulate(design: Design, reps: int, rng: np.random.Generator) -> np.ndarray:
    """``reps`` studies of ``design``: per study and seed, the counts of paired episodes where only A
    succeeded and where only B did, shape (reps, seeds, 2)."""
    a, b = _seed_rates(design, centre_of_a(design), _noise(rng, (reps, design.seeds)))
    together = design.rho * np.stack([np.maximum(a - b, 0), np.maximum(b - a, 0)], -1)
    apart = (1 - design.rho) * np.stack([a * (1 - b), b * (1 - a)], -1)
    only = together + apart
    cells = np.concatenate([only, 1 - only.sum(-1, keepdims=True)], -1)
    counts = rng.multinomial(design.episodes, np.clip(cells, 0, 1))
    return counts[..., :2]


def episode_diffs(counts: np.ndarray, episodes: int) -> dict[int, np.ndarray]:
    """One simulated study's per-seed episode differences, as the study's files give them."""
    return {s: np.r_[np.ones(a, int), -np.ones(b, int), np.zeros(episodes - a - b, int)]
            for s, (a, b) in enumerate(counts)}
