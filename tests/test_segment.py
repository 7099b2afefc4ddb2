"""The segmenter on synthetic gaze with known transitions (no simulator, no torch)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gazegoal.dataset import Demo
from gazegoal.segment import (
    GazeSegmenter,
    SegmenterConfig,
    detect,
    median_filter,
    position_score,
    prepare_gaze,
    threshold_at,
)


def synthetic_gaze(rng, landmarks, lengths, jitter=5.0, blinks=3, glances=3, lookahead=True):
    """Fixations on fixed landmark pixels with jitter, NaN blinks, 1-3 step glances, a look-ahead."""
    gaze = np.concatenate([np.tile(p, (n, 1)) for p, n in zip(landmarks, lengths)]).astype(float)
    gaze += rng.normal(0, jitter, gaze.shape)
    n = len(gaze)
    for _ in range(glances):
        t = rng.integers(1, n - 3)
        gaze[t : t + rng.integers(1, 4)] = [100, 600, 80, 600]
    if lookahead:
        t = rng.integers(5, lengths[0] - 10)
        gaze[t : t + 3] = landmarks[1]
    for _ in range(blinks):
        t = rng.integers(0, n - 4)
        gaze[t : t + rng.integers(1, 5)] = np.nan
    truth = np.cumsum(lengths)[:-1]
    return gaze, truth


LANDMARKS = [np.array([600, 400, 560, 400]), np.array([620, 250, 580, 250]), np.array([900, 300, 860, 300])]


def test_median_filter_matches_direct_implementation():
    rng = np.random.default_rng(0)
    gaze = rng.normal(500, 50, (80, 4))
    gaze[rng.random(80) < 0.2] = np.nan
    w = 5
    out = median_filter(gaze, w)
    for t in range(80):
        window = gaze[max(0, t - w) : t + w + 1]
        window = window[~np.isnan(window).any(axis=1)]
        if len(window):
            np.testing.assert_allclose(out[t], np.median(window, axis=0))
    paper = median_filter(gaze, 6, mode="paper")
    for t in range(80):
        window = gaze[max(0, t - 3) : t + 4]
        window = window[~np.isnan(window).any(axis=1)]
        if len(window):
            np.testing.assert_allclose(paper[t], np.median(window, axis=0))


def test_empty_window_carries_last_value():
    gaze = np.full((30, 4), 100.0)
    gaze[10:] = 300.0
    gaze[12:25] = np.nan
    out = median_filter(gaze, 2)
    assert np.all(np.isfinite(out))
    np.testing.assert_allclose(out[17], out[16])


@pytest.mark.parametrize("seed", range(10))
def test_recovers_true_boundaries_position_only(seed):
    rng = np.random.default_rng(seed)
    demos, truths = [], []
    for i in range(6):
        lengths = rng.integers(45, 90, size=3)
        gaze, truth = synthetic_gaze(rng, LANDMARKS, lengths, blinks=2, glances=2)
        demos.append(Demo(f"demo_{i}", gaze))
        truths.append(truth)
    results = GazeSegmenter(use_feat=False).fit_predict(demos)
    for result, truth in zip(results, truths):
        assert result.ok, result.reason
        interior = result.boundaries[1:-1]
        assert len(interior) == len(truth)
        # blink and glance samples near a transition move the median's jump by a few steps
        # (each outlier sample on one side of a transition shifts the median crossing by one step)
        assert np.all(np.abs(interior - truth) <= 5), (interior, truth)


def test_boundaries_follow_released_convention():
    rng = np.random.default_rng(1)
    gaze, truth = synthetic_gaze(rng, LANDMARKS[:2], [60, 70], blinks=0, glances=0, lookahead=False)
    (result,) = GazeSegmenter(use_feat=False).fit_predict([Demo("d", gaze)])
    assert result.boundaries[0] == 0 and result.boundaries[-1] == len(gaze)
    assert abs(result.boundaries[1] - 60) <= 1


def test_thinning_collapses_a_run_to_its_strongest_step():
    s_pos = np.zeros(100)
    s_pos[[48, 49, 50, 51]] = [60, 80, 120, 70]
    config = SegmenterConfig(use_feat=False)
    bounds = detect(s_pos, np.zeros(100), 50, 0.04, config)
    np.testing.assert_array_equal(bounds, [0, 50, 100])


def test_feature_only_and_both_scores():
    s_pos = np.zeros(100)
    s_feat = np.zeros(100)
    s_pos[40], s_feat[40] = 80, 0.1
    s_pos[70] = 80  # position change without a visual change
    both = detect(s_pos, s_feat, 50, 0.04, SegmenterConfig())
    feat = detect(s_pos, s_feat, 50, 0.04, SegmenterConfig(use_pos=False))
    pos = detect(s_pos, s_feat, 50, 0.04, SegmenterConfig(use_feat=False))
    np.testing.assert_array_equal(both, [0, 40, 100])
    np.testing.assert_array_equal(feat, [0, 40, 100])
    np.testing.assert_array_equal(pos, [0, 40, 70, 100])


def literal_refinement(s_pos, s_feat, target, config, theta_pos):
    """Algorithm 1 as the authors ran it, one detection per iteration."""
    j = 0
    for _ in range(config.max_iter + 1):
        tp = threshold_at(theta_pos, j, config.step)
        tf = threshold_at(config.theta_feat, j, config.step)
        bounds = detect(s_pos, s_feat, tp, tf, config)
        if len(bounds) - 1 == target:
            return bounds
        j += -1 if len(bounds) - 1 < target else 1
    return None


@settings(max_examples=150, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    n=st.integers(40, 160),
    spikes=st.integers(0, 8),
    target=st.integers(1, 5),
    use_feat=st.booleans(),
    min_seg=st.integers(1, 40),
)
def test_refinement_identical_to_literal_algorithm(seed, n, spikes, target, use_feat, min_seg):
    rng = np.random.default_rng(seed)
    s_pos = rng.exponential(10, n)
    s_pos[rng.integers(1, n, spikes)] += rng.uniform(20, 120, spikes)
    s_feat = rng.exponential(0.01, n)
    s_feat[rng.integers(1, n, spikes)] += rng.uniform(0.01, 0.1, spikes)
    config = SegmenterConfig(use_feat=use_feat, min_seg=min_seg)
    from gazegoal.segment import refine

    fast = refine(s_pos, s_feat, target, config, config.theta_pos)
    slow = literal_refinement(s_pos, s_feat, target, config, config.theta_pos)
    if slow is None:
        assert not fast.ok
    else:
        assert fast.ok
        np.testing.assert_array_equal(fast.boundaries, slow)


def test_refinement_reaches_the_mode():
    rng = np.random.default_rng(3)
    demos = []
    for i in range(7):
        gaze, _ = synthetic_gaze(rng, LANDMARKS, [60, 60, 60], blinks=0, glances=0, lookahead=False)
        if i == 0:  # a weak transition that the default threshold misses
            gaze[120:] = gaze[120:] - (np.array(LANDMARKS[2]) - LANDMARKS[1]) * 0.85
        demos.append(Demo(f"d{i}", gaze))
    seg = GazeSegmenter(use_feat=False).fit(demos)
    assert seg.target_ == 3
    results = seg.predict(demos)
    assert all(r.n_segments == 3 for r in results)
    assert results[0].theta_pos < 50


def test_unrefined_keeps_default_thresholds():
    rng = np.random.default_rng(4)
    gaze, _ = synthetic_gaze(rng, LANDMARKS, [60, 60, 60])
    (r,) = GazeSegmenter(use_feat=False, refine=False).predict([Demo("d", gaze)])
    assert r.theta_pos == 50


def test_theta_scales_with_frame_width():
    gaze = np.zeros((50, 4))
    demo = Demo("d", gaze + 10, frame=(640, 360))
    seg = GazeSegmenter(use_feat=False)
    assert seg.theta_pos(seg.scores([demo])[0]) == 25
    released = GazeSegmenter(use_feat=False, scale_theta_pos=False)
    assert released.theta_pos(released.scores([demo])[0]) == 50


@pytest.mark.parametrize(
    "gaze, message",
    [
        (np.zeros((50, 3)), "shape"),
        (np.full((50, 4), np.nan), "missing"),
        (np.zeros((15, 4)), "not longer than the window"),
    ],
)
def test_bad_gaze_is_named(gaze, message):
    with pytest.raises(ValueError, match=message):
        GazeSegmenter(use_feat=False).fit([Demo("demo_7", gaze)])


def test_features_required_when_enabled():
    with pytest.raises(ValueError, match="needs features"):
        GazeSegmenter().fit([Demo("d", np.zeros((50, 4)))])
    with pytest.raises(ValueError, match="demo_3: 10/10 feature rows for 50"):
        GazeSegmenter().fit([Demo("demo_3", np.zeros((50, 4)))], features=[(np.ones((10, 8)), np.ones((10, 8)))])


def test_clipping_is_counted():
    gaze = np.full((50, 4), 100.0)
    gaze[3] = [-50, 100, 2000, 100]
    clipped, count = prepare_gaze(gaze, (1280, 720))
    assert count == 1 and clipped[3, 0] == 0 and clipped[3, 2] == 1280


def test_single_demo_and_no_boundary_are_handled():
    gaze = np.full((60, 4), 300.0) + np.random.default_rng(0).normal(0, 2, (60, 4))
    (r,) = GazeSegmenter(use_feat=False).fit_predict([Demo("only", gaze)])
    assert r.ok and r.n_segments == 1
    assert position_score(median_filter(gaze, 20))[0] == 0
