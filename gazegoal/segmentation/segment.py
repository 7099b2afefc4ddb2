"""Gaze-guided task decomposition (Takizawa, Ohmura and Kuniyoshi 2025), in numpy.

The method, step by step, as the authors' released implementation runs it:

1. **Median filter.** Gaze [lx, ly, rx, ry] is rounded to integers, clipped to the frame and
   median-filtered per coordinate over the window [t - w, t + w] (2w + 1 samples, truncated at the
   ends). The paper's Eq. 3 writes [t - w/2, t + w/2]; the published defaults (w = 20) were tuned
   with the wider window, so that is the default and ``window_mode="paper"`` gives Eq. 3. Missing
   samples (NaN, blinks) are ignored inside a window (``blinks="ignore"``) or first filled with the
   last valid sample (``blinks="hold"``); a window with none carries the last value.
2. **Change scores.** s_pos[t] = ||g[t] - g[t-1]|| over the four coordinates;
   s_feat[t] = mean over eyes of (-log(1 + cos(f[t-1], f[t]) + 1e-6) + log 2); s[0] = 0.
3. **Detection.** Every step whose enabled scores strictly exceed their thresholds is a candidate
   (the last step never is). Runs of candidates are thinned: while a segment is shorter than
   ``min_seg`` (and more than one interior boundary remains) the shortest segment (first on ties)
   loses a boundary: the first segment its right one, the last its left one, any other the one with
   the lower combined score theta_pos * s_pos + theta_feat * s_feat (the left one on ties).
   Boundaries are ``[0, b1, ..., T]``: b_k is the first step of sub-task k.
4. **Refinement** (Algorithm 1). The target count is the mode of the segment counts at the default
   thresholds (the smaller on ties). Each demo starts from the defaults and moves both thresholds
   by 1 % of their defaults per iteration, down while it has too few segments, up while too many,
   stopping at the first exact match; after 500 iterations it is invalid.

Resolution: thresholds are given for the nominal 1280x720 frame. Gaze in a frame of another width
scales theta_pos (and the crop) by width / 1280; ``scale_theta_pos=False`` keeps the released
code's behaviour, which scales only the crop.

The module knows nothing of simulators or neural networks: visual features arrive as arrays.
"""

from __future__ import annotations

import heapq
import math
from collections import Counter
from dataclasses import asdict, dataclass, field, replace

import bottleneck as bn
import numpy as np

from gazegoal.constants import NOMINAL_FRAME

BLINKS = ("ignore", "hold")
# fields added after segmentations were first stored enter the stored parameters only away from
# these values (the behaviour before the field existed), so earlier runs keep their names
ADDED = {"blinks": "ignore"}


@dataclass(frozen=True)
class SegmenterConfig:
    """The method's hyperparameters; defaults are the paper's (theta_feat: the released code's).

        >>> SegmenterConfig(use_feat=False).min_segment     # round(1.5 * window)
        30
        >>> SegmenterConfig(window=0)
        Traceback (most recent call last):
        ...
        ValueError: window: expected an integer >= 1, got 0
    """

    window: int = field(default=20, metadata={"help": "median-filter window of the gaze, in steps (the paper's w)"})
    theta_pos: float = field(default=50.0, metadata={"help": "threshold of the gaze-position change score"})
    theta_feat: float = field(default=0.04, metadata={"help": "threshold of the gaze-crop feature change score"})
    crop: int = field(default=256, metadata={"help": "side of the gaze crop, in pixels of the nominal frame"})
    min_seg: int | None = field(default=None,
                                metadata={"help": "shortest segment, in steps; default round(1.5 * window)"})
    use_pos: bool = field(default=True, metadata={"help": "without the gaze-position score"})
    use_feat: bool = field(default=True, metadata={"help": "without the gaze-crop features (position only)"})
    refine: bool = field(default=True, metadata={"help": "without the thresholds' refinement towards the majority"})
    max_iter: int = 500
    step: float = 0.01  # fraction of the default thresholds per refinement iteration
    window_mode: str = "released"  # or "paper" (Eq. 3: [t - w/2, t + w/2])
    blinks: str = field(default="hold", metadata={"help": "missing gaze samples: left out of each median window "
                                                          "(ignore), or the last valid one held (hold)"})
    scale_theta_pos: bool = True

    def __post_init__(self):
        checks = [  # (field, holds, what is accepted)
            ("window", self.window >= 1, "an integer >= 1"),
            ("theta_pos", math.isfinite(self.theta_pos) and self.theta_pos >= 0, "a finite number >= 0"),
            ("theta_feat", math.isfinite(self.theta_feat) and self.theta_feat >= 0, "a finite number >= 0"),
            ("crop", self.crop >= 1, "an integer >= 1"),
            ("min_seg", self.min_seg is None or self.min_seg >= 0, "None or an integer >= 0 (0: no thinning)"),
            ("max_iter", self.max_iter >= 1, "an integer >= 1"),
            ("step", math.isfinite(self.step) and self.step > 0, "a finite number > 0"),
            ("window_mode", self.window_mode in ("released", "paper"), "'released' or 'paper'"),
            ("blinks", self.blinks in BLINKS, " or ".join(repr(b) for b in BLINKS)),
        ]
        for name, holds, accepted in checks:
            if not holds:
                raise ValueError(f"{name}: expected {accepted}, got {getattr(self, name)!r}")
        if not (self.use_pos or self.use_feat):
            raise ValueError("use_pos, use_feat: expected at least one enabled, got both False")

    @property
    def min_segment(self) -> int:
        return int(round(1.5 * self.window)) if self.min_seg is None else int(self.min_seg)

    def to_dict(self) -> dict:
        """The parameters as stored with a segmentation (and in the names of runs trained on it)."""
        return {k: v for k, v in asdict(self).items() if not (k in ADDED and v == ADDED[k])}

    @classmethod
    def from_dict(cls, params: dict) -> "SegmenterConfig":
        """The configuration of stored parameters (the inverse of :meth:`to_dict`)."""
        return cls(**{**ADDED, **params})


@dataclass
class Segmentation:
    """One demo's result."""

    boundaries: np.ndarray  # [0, b1, ..., T]
    theta_pos: float
    theta_feat: float
    ok: bool = True
    reason: str = ""
    iterations: int = 0

    @property
    def n_segments(self) -> int:
        return len(self.boundaries) - 1


# ------------------------------------------------------------------------------------ filtering
def prepare_gaze(gaze: np.ndarray, frame: tuple[int, int], name: str = "demo") -> tuple[np.ndarray, int]:
    """Round and clip gaze to the frame as the released code does; returns (gaze, clipped count)."""
    gaze = np.asarray(gaze, dtype=np.float64)
    if gaze.ndim != 2 or gaze.shape[1] != 4:
        raise ValueError(f"{name}: expected gaze of shape (T, 4) [lx, ly, rx, ry], got {gaze.shape}")
    finite = np.isfinite(gaze)
    valid = finite[:, 0] & finite[:, 1] & finite[:, 2] & finite[:, 3]  # numpy reduces a 4-wide axis slowly
    if not len(gaze):
        raise ValueError(f"{name}: no gaze samples (a demo of 0 steps)")
    if not valid.any():
        raise ValueError(f"{name}: every gaze sample is missing (NaN)")
    width, height = frame
    limits = np.array([width, height, width, height], dtype=np.float64)
    rounded = np.round(gaze)
    outside = (rounded < 0) | (rounded > limits)
    clipped = np.minimum(np.maximum(rounded, 0), limits)  # np.clip's checks cost more than clipping
    clipped[~valid] = np.nan
    if not outside.any():  # the usual case, without counting rows
        return clipped, 0
    return clipped, np.count_nonzero(valid & outside.any(axis=1))


def hold_blinks(gaze: np.ndarray) -> np.ndarray:
    """Each missing (NaN) row replaced by the last valid one (a leading gap by the first)."""
    valid = ~np.isnan(gaze).any(axis=1)
    last = np.maximum.accumulate(np.where(valid, np.arange(len(gaze)), -1))
    return gaze[np.where(last < 0, np.argmax(valid), last)]


def filter_gaze(demo, config: "SegmenterConfig", name: str = "demo") -> tuple[np.ndarray, int]:
    """Step 1 for one demo: prepared, blinks handled, median-filtered; returns (filtered, clipped)."""
    gaze, clipped = prepare_gaze(demo.gaze, demo.frame, name)
    if len(gaze) <= config.window:
        raise ValueError(f"{name}: {len(gaze)} steps is not longer than the window ({config.window})")
    if config.blinks == "hold":
        gaze = hold_blinks(gaze)
    return median_filter(gaze, config.window, config.window_mode), clipped


def median_filter(gaze: np.ndarray, window: int, mode: str = "released") -> np.ndarray:
    """Per-coordinate running median ignoring NaN; empty windows carry the last filtered value."""
    half_lo, half_hi = (window, window) if mode == "released" else (window // 2, window - window // 2)
    n = len(gaze)
    # NaN padding truncates the windows at the ends: bottleneck's trailing median ignores NaN
    padded = np.full((n + half_lo + half_hi, gaze.shape[1]), np.nan)
    padded[half_lo : half_lo + n] = gaze
    filtered = bn.move_median(padded, half_lo + half_hi + 1, min_count=1, axis=0)[half_lo + half_hi :]
    if np.isnan(filtered).any():  # a gap longer than the window: empty windows carry the last row
        complete = ~np.isnan(filtered).any(axis=1)
        first = int(np.argmax(complete))  # a leading gap takes the first one
        filtered = filtered[np.maximum.accumulate(np.where(complete, np.arange(n), first))]
    return filtered


# ------------------------------------------------------------------------------------ scores
def position_score(filtered: np.ndarray) -> np.ndarray:
    step = filtered[1:] - filtered[:-1]
    score = np.zeros(len(filtered))
    score[1:] = np.sqrt((step * step).sum(axis=1))
    return score


def feature_score(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """Visual change of the gaze crops between consecutive steps (features need not be unit norm)."""
    def cosine(f):
        f = f / np.linalg.norm(f, axis=1, keepdims=True)
        return np.sum(f[1:] * f[:-1], axis=1)

    score = np.zeros(len(left))
    eyes = [-np.log(1 + cosine(f) + 1e-6) + np.log(2) for f in (left, right)]
    score[1:] = 0.5 * (eyes[0] + eyes[1])
    return score


# ------------------------------------------------------------------------------------ detection
def thin(candidates: np.ndarray, strength: np.ndarray, n: int, min_seg: int) -> np.ndarray:
    """The released thinning of candidate steps into boundaries [0, ..., n].

    ``strength`` is each candidate's combined score. A heap of (length, position) yields "the
    shortest segment, first on ties" in O(log k) per merge instead of a scan of every segment;
    entries of segments merged since they were pushed are skipped.
    """
    bounds = [0, *candidates.tolist(), n]
    score = [0.0, *strength.tolist(), 0.0]
    last = len(bounds) - 1
    nxt, prev = list(range(1, last + 2)), list(range(-1, last))
    heap = [(bounds[i + 1] - bounds[i], i) for i in range(last)]
    heapq.heapify(heap)
    interior = last - 1
    while interior > 1:
        length, i = heapq.heappop(heap)
        right = nxt[i]
        if right > last or bounds[right] - bounds[i] != length:
            continue  # merged since
        if length >= min_seg:
            break
        if i == 0:
            drop = right
        elif right == last:
            drop = i
        else:
            drop = i if score[i] <= score[right] else right
        left, after = prev[drop], nxt[drop]
        nxt[left], prev[after] = after, left
        nxt[drop] = last + 1  # its segment is gone
        interior -= 1
        heapq.heappush(heap, (bounds[after] - bounds[left], left))
    kept, i = [0], 0
    while i != last:
        i = nxt[i]
        kept.append(bounds[i])
    return np.asarray(kept, dtype=np.int64)


def detect(
    s_pos: np.ndarray, s_feat: np.ndarray, theta_pos: float, theta_feat: float, config: SegmenterConfig
) -> np.ndarray:
    """Boundaries [0, b1, ..., T] at the given thresholds."""
    if config.use_pos and config.use_feat:
        passing = (s_pos > theta_pos) & (s_feat > theta_feat)
    else:
        passing = s_pos > theta_pos if config.use_pos else s_feat > theta_feat
    candidates = np.flatnonzero(passing[:-1])  # the last step never is one
    strength = theta_pos * s_pos[candidates] + theta_feat * s_feat[candidates]
    return thin(candidates, strength, len(s_pos), config.min_segment)


def threshold_at(default: float, j: int, step: float) -> float:
    """Threshold after a net ``j`` refinement steps (linear steps of ``step`` x the default)."""
    return default + j * (step * default)


class _Counter:
    """Detection at integer refinement offsets ``j``, thinning once per candidate set.

    Both thresholds rise with j, so the candidate set shrinks monotonically: each step has a last
    offset at which it still passes, and the set at offset j is "the steps whose last offset is at
    least j". A refinement walk therefore needs one sorted array, a binary search per candidate
    set it passes through, and one thinning per set.
    """

    def __init__(self, s_pos, s_feat, theta_pos, theta_feat, config):
        self.s_pos, self.s_feat, self.config = s_pos, s_feat, config
        self.theta = (theta_pos, theta_feat)
        bound = config.max_iter + 2
        offsets = []
        if config.use_pos:
            offsets.append(self._last_offsets(s_pos, theta_pos, bound))
        if config.use_feat:
            offsets.append(self._last_offsets(s_feat, theta_feat, bound))
        last = np.minimum.reduce(offsets)
        last[-1] = -bound - 1  # the last step is never a boundary
        self._sorted_last = np.sort(last)
        self._by_key: dict[tuple, np.ndarray] = {}
        # the key can only change between offsets l and l + 1 (a step stops passing) or where the
        # thresholds change sign
        zero = int(np.floor(-1.0 / config.step))
        points = np.concatenate([last, last + 1, [zero - 1, zero, zero + 1, zero + 2]])
        self._points = np.unique(points)

    def _last_offsets(self, scores: np.ndarray, default: float, bound: int) -> np.ndarray:
        """Per step, the largest j in [-bound, bound] with score > threshold_at(default, j), else -bound-1.

        The thresholds rise with j, so a binary search in the table of all of them makes the very
        comparison ``detect`` makes (NaN scores never pass).
        """
        table = threshold_at(default, np.arange(-bound, bound + 1), self.config.step)
        last = np.searchsorted(table, scores, side="left") - (bound + 1)
        return np.where(np.isnan(scores), -bound - 1, last)

    def thresholds(self, j: int) -> tuple[float, float]:
        return (threshold_at(self.theta[0], j, self.config.step), threshold_at(self.theta[1], j, self.config.step))

    def key(self, j: int) -> tuple:
        passing = len(self._sorted_last) - int(np.searchsorted(self._sorted_last, j, side="left"))
        # below -100 % the thresholds turn negative and the thinning's ranking flips with them
        return passing, float(np.sign(threshold_at(1.0, j, self.config.step)))

    def next_change(self, j: int, direction: int) -> int | None:
        """The nearest offset beyond ``j`` in ``direction`` whose candidate set differs, if any."""
        here = self.key(j)
        i = int(np.searchsorted(self._points, j, side="right" if direction > 0 else "left"))
        candidates = self._points[i:] if direction > 0 else self._points[:i][::-1]
        for c in candidates:
            if self.key(int(c)) != here:
                return int(c)
        return None

    def boundaries(self, j: int) -> np.ndarray:
        key = self.key(j)
        if key not in self._by_key:
            tp, tf = self.thresholds(j)
            self._by_key[key] = detect(self.s_pos, self.s_feat, tp, tf, self.config)
        return self._by_key[key]


def refine(
    s_pos: np.ndarray, s_feat: np.ndarray, target: int, config: SegmenterConfig, theta_pos: float,
    start: np.ndarray | None = None,
) -> Segmentation:
    """Algorithm 1 for one demo: walk both thresholds until the demo has ``target`` segments.

    The walk moves one offset per iteration, but between two offsets where the candidate set
    changes the count cannot change, so it jumps from change to change and counts the offsets it
    skipped. If the next set sends it straight back, the literal walk would oscillate until it
    runs out of iterations: the demo is invalid at once. ``start``: the boundaries at the default
    thresholds, where already detected.
    """
    if start is None:
        start = detect(s_pos, s_feat, theta_pos, config.theta_feat, config)
    if len(start) - 1 == target:  # already there: no walk, no counter to build
        return Segmentation(start, theta_pos, config.theta_feat)
    counter = _Counter(s_pos, s_feat, theta_pos, config.theta_feat, config)
    j, moves, bounds = 0, 0, start
    while True:
        count = len(bounds) - 1
        if count == target:
            tp, tf = counter.thresholds(j)
            return Segmentation(bounds, tp, tf, iterations=moves)
        direction = -1 if count < target else 1
        nxt = counter.next_change(j, direction)
        if nxt is None or moves + abs(nxt - j) > config.max_iter:
            break
        moves += abs(nxt - j)
        j = nxt
        bounds = counter.boundaries(j)
        after = len(bounds) - 1
        if after != target and (-1 if after < target else 1) != direction:
            break
    return Segmentation(
        start, theta_pos, config.theta_feat, ok=False,
        reason=f"no thresholds within {config.max_iter} steps give {target} segments",
        iterations=config.max_iter,
    )


@dataclass
class Scores:
    """A demo's change scores and filtered gaze."""

    name: str
    filtered: np.ndarray
    s_pos: np.ndarray
    s_feat: np.ndarray
    pos_scale: float  # theta_pos multiplier for this demo's frame (width / 1280, or 1)
    clipped: int = 0
    # boundaries at default thresholds, by setting: fit, predict and a sweep's settings share them
    _detected: dict = field(default_factory=dict, repr=False, compare=False)


class GazeSegmenter:
    """The estimator: ``fit`` learns the target segment count, ``predict`` segments demos.

    Example: three demos whose gaze dwells on one landmark, then jumps 400 px to the next:

        >>> from gazegoal.data.dataset import Demo
        >>> rng = np.random.default_rng(0)
        >>> def demo(name, switch, length=120):
        ...     gaze = np.where(np.arange(length)[:, None] < switch, [300, 360, 300, 360], [700, 360, 700, 360])
        ...     return Demo(name, gaze + rng.normal(0, 3, (length, 4)))
        >>> demos = [demo("a", 50), demo("b", 60), demo("c", 55)]
        >>> seg = GazeSegmenter(window=20, theta_pos=50, use_feat=False).fit(demos)
        >>> seg.target_                                  # the modal number of segments
        2
        >>> [r.boundaries.tolist() for r in seg.predict(demos)]
        [[0, 50, 120], [0, 60, 120], [0, 55, 120]]

    ``demos`` are :class:`gazegoal.data.dataset.Demo` (``gaze``, ``frame``); visual features are passed
    as ``features`` = one (left, right) pair of (T, D) arrays per demo, from any extractor.
    """

    def __init__(self, config: SegmenterConfig | None = None, **overrides):
        self.config = replace(config or SegmenterConfig(), **overrides)
        self.target_: int | None = None
        self.counts_: Counter | None = None

    def scores(self, demos, features=None) -> list[Scores]:
        config = self.config
        if not demos:
            raise ValueError("no demos to segment")
        if config.use_feat and features is None:
            raise ValueError("use_feat=True needs features (or set use_feat=False)")
        out = []
        for i, demo in enumerate(demos):
            name = getattr(demo, "name", f"demo {i}")
            filtered, clipped = filter_gaze(demo, config, name)
            s_pos = position_score(filtered)
            if features is not None:
                left, right = features[i]
                if len(left) != len(filtered) or len(right) != len(filtered):
                    raise ValueError(f"{name}: {len(left)}/{len(right)} feature rows for {len(filtered)} gaze steps")
                s_feat = feature_score(np.asarray(left, float), np.asarray(right, float))
            else:
                s_feat = np.zeros(len(filtered))
            scale = demo.frame[0] / NOMINAL_FRAME[0] if config.scale_theta_pos else 1.0
            out.append(Scores(name, filtered, s_pos, s_feat, scale, clipped))
        return out

    def theta_pos(self, s: Scores) -> float:
        """The default theta_pos in the pixels of this demo's frame."""
        return self.config.theta_pos * s.pos_scale

    def _detect_default(self, s: Scores) -> np.ndarray:
        config = self.config
        key = (self.theta_pos(s), config.theta_feat, config.use_pos, config.use_feat, config.min_segment)
        if key not in s._detected:
            s._detected[key] = detect(s.s_pos, s.s_feat, key[0], key[1], config)
        return s._detected[key]

    def fit(self, demos, features=None, scores: list[Scores] | None = None) -> "GazeSegmenter":
        scores = scores or self.scores(demos, features)
        self.counts_ = Counter(len(self._detect_default(s)) - 1 for s in scores)
        top = max(self.counts_.values())
        self.target_ = min(c for c, n in self.counts_.items() if n == top)
        return self

    def predict(self, demos, features=None, scores: list[Scores] | None = None) -> list[Segmentation]:
        scores = scores or self.scores(demos, features)
        if not self.config.refine:
            return [Segmentation(self._detect_default(s), self.theta_pos(s), self.config.theta_feat) for s in scores]
        if self.target_ is None:
            raise RuntimeError("call fit() before predict() when refine=True")
        return [
            refine(s.s_pos, s.s_feat, self.target_, self.config, self.theta_pos(s), self._detect_default(s))
            for s in scores
        ]

    def fit_predict(self, demos, features=None) -> list[Segmentation]:
        scores = self.scores(demos, features)
        return self.fit(demos, scores=scores).predict(demos, scores=scores)
