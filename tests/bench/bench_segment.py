"""Position-only segmentation with refinement of 280 demos of 300 steps: the library's refinement
against the literal Algorithm 1 (one detection per iteration), in the same process, at the
default theta_pos and at one that makes most demos walk far.

    python tests/bench/bench_segment.py
"""

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from test_segment import LANDMARKS, literal_refinement, synthetic_gaze  # noqa: E402

from gazegoal.dataset import Demo  # noqa: E402
from gazegoal.segment import GazeSegmenter  # noqa: E402


def run(theta_pos: float):
    rng = np.random.default_rng(0)
    demos = []
    for i in range(280):
        lengths = rng.integers(80, 120, size=3)
        # operators differ: the gaze jumps of some demos fall below the default threshold
        scale = rng.uniform(0.15, 1.0)
        landmarks = [LANDMARKS[0] + scale * (p - LANDMARKS[0]) for p in LANDMARKS]
        gaze, _ = synthetic_gaze(rng, landmarks, lengths, blinks=2, glances=2)
        demos.append(Demo(f"demo_{i}", gaze[:300]))
    seg = GazeSegmenter(use_feat=False, theta_pos=theta_pos)
    scores = seg.scores(demos)
    seg.fit(demos, scores=scores)
    t0 = time.perf_counter()
    fast = seg.predict(demos, scores=scores)
    t_fast = time.perf_counter() - t0
    t0 = time.perf_counter()
    slow = [literal_refinement(s.s_pos, s.s_feat, seg.target_, seg.config, seg.theta_pos(s)) for s in scores]
    t_slow = time.perf_counter() - t0
    same = all((b is None and not r.ok) or (r.ok and np.array_equal(b, r.boundaries)) for r, b in zip(fast, slow))
    iters = sum(r.iterations for r in fast)
    print(f"theta_pos {theta_pos}: 280 demos x 300 steps, target {seg.target_}, {iters} refinement iterations")
    print(f"library refine: {t_fast * 1e3:.1f} ms   literal Algorithm 1: {t_slow * 1e3:.1f} ms   "
          f"speed-up {t_slow / t_fast:.1f}x   identical: {same}")


if __name__ == "__main__":
    for theta in (50.0, 150.0):  # the paper's default, and one far from most demos' jumps
        run(theta)
