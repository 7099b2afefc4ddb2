"""Whole position-only segmentation (filter, scores, fit, refined predict) of 280 demos of 300
steps: the library against a literal implementation of the authors' released code (a Python loop
of per-step window medians, one detection per refinement iteration), in the same process, at the
default theta_pos and at one that makes most demos walk far; then ``gazegoal sweep``'s 72 settings
(windows x theta_pos x refinement on/off) over the same demos.

    python tests/bench/bench_segment.py
"""

import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from test_segment import LANDMARKS, literal_segmentation, synthetic_gaze  # noqa: E402

from gazegoal.data.dataset import Demo, write_demo  # noqa: E402
from gazegoal.segmentation.experiments import SWEEP_THETA_POS, SWEEP_WINDOWS, sweep  # noqa: E402
from gazegoal.segmentation.segment import GazeSegmenter, SegmenterConfig  # noqa: E402

REPEATS = 5  # the library's time is the best of these; the literal code runs once


def bench_demos() -> list[Demo]:
    rng = np.random.default_rng(0)
    demos = []
    for i in range(280):
        lengths = rng.integers(80, 120, size=3)
        lengths[2] = 300 - lengths[:2].sum()
        # operators differ: the gaze jumps of some demos fall below the default threshold
        scale = rng.uniform(0.15, 1.0)
        landmarks = [LANDMARKS[0] + scale * (p - LANDMARKS[0]) for p in LANDMARKS]
        gaze, _ = synthetic_gaze(rng, landmarks, lengths, blinks=2, glances=2)
        demos.append(Demo(f"demo_{i}", gaze, gaze_phase=np.repeat(np.arange(3), lengths)))
    return demos


def segmentation(demos, theta_pos: float) -> None:
    config = SegmenterConfig(use_feat=False, theta_pos=theta_pos)
    times = []
    for _ in range(REPEATS):
        seg = GazeSegmenter(config)
        t0 = time.perf_counter()
        results = seg.fit_predict(demos)
        times.append(time.perf_counter() - t0)
    t_lib = min(times)
    t0 = time.perf_counter()
    literal = literal_segmentation(demos, config)
    t_lit = time.perf_counter() - t0
    same = all((b is None and not r.ok) or (r.ok and np.array_equal(b, r.boundaries)) for r, b in zip(results, literal))
    walked = sum(r.iterations > 0 for r in results)
    iters = sum(r.iterations for r in results)
    print(f"theta_pos {theta_pos}: 280 demos x 300 steps, target {seg.target_}, {walked} demos walk, "
          f"{iters} refinement iterations")
    print(f"  library: {t_lib * 1e3:.1f} ms (best of {REPEATS})   literal released code: {t_lit * 1e3:.0f} ms   "
          f"speed-up {t_lit / t_lib:.0f}x   identical: {same}")


def sweep_time(demos) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.hdf5"
        with h5py.File(path, "w") as f:
            f.create_group("data")
            for i, d in enumerate(demos):
                write_demo(f, i, {"obs/gaze": d.gaze, "gaze_phase": d.gaze_phase, "actions": np.zeros((len(d), 1))}, {})
        t0 = time.perf_counter()
        sweep(path, SegmenterConfig())
        t_sweep = time.perf_counter() - t0
    settings = 2 * len(SWEEP_WINDOWS) * len(SWEEP_THETA_POS)
    print(f"sweep: {settings} settings over 280 demos (loading included): {t_sweep:.2f} s")


if __name__ == "__main__":
    demos = bench_demos()
    for theta in (50.0, 150.0):  # the paper's default, and one far from most demos' jumps
        segmentation(demos, theta)
    sweep_time(demos)
