"""The segmenter on synthetic gaze with known transitions (no simulator, no torch), and against a
literal implementation of the authors' released code."""

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gazegoal.data.dataset import Demo
from gazegoal.segmentation.segment import (
    BLINKS,
    GazeSegmenter,
    SegmenterConfig,
    detect,
    hold_blinks,
    median_filter,
    position_score,
    prepare_gaze,
    refine,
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


# ------------------------------------------------------------------------------------ the released code, literally
def literal_filter(gaze, window, mode="released"):
    """One ``np.nanmedian`` per step over its truncated window; a window with no sample repeats the
    previous step (a leading gap takes the first filtered value)."""
    lo, hi = (window, window) if mode == "released" else (window // 2, window - window // 2)
    out = np.full(gaze.shape, np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN windows
        for t in range(len(gaze)):
            median = np.nanmedian(gaze[max(0, t - lo) : t + hi + 1], axis=0)
            if np.isnan(median).any():
                median = out[t - 1] if t > 0 else median
            out[t] = median
    first = np.flatnonzero(~np.isnan(out).any(axis=1))[0]
    out[:first] = out[first]
    return out


def literal_detect(s_pos, s_feat, theta_pos, theta_feat, config):
    """Candidates, then the released thinning: a scan of every segment per dropped boundary."""
    n = len(s_pos)
    passing = np.ones(n, dtype=bool)
    if config.use_pos:
        passing &= s_pos > theta_pos
    if config.use_feat:
        passing &= s_feat > theta_feat
    passing[-1] = False
    strength = theta_pos * s_pos + theta_feat * s_feat
    bounds = [0, *np.flatnonzero(passing).tolist(), n]
    while len(bounds) > 3:
        lengths = np.diff(bounds)
        k = int(np.argmin(lengths))
        if lengths[k] >= config.min_segment:
            break
        if k == 0:
            del bounds[1]
        elif k == len(lengths) - 1:
            del bounds[-2]
        else:
            del bounds[k if strength[bounds[k]] <= strength[bounds[k + 1]] else k + 1]
    return np.asarray(bounds, dtype=np.int64)


def literal_refinement(s_pos, s_feat, target, config, theta_pos):
    """Algorithm 1 as the authors ran it, one detection per iteration."""
    j = 0
    for _ in range(config.max_iter + 1):
        tp = threshold_at(theta_pos, j, config.step)
        tf = threshold_at(config.theta_feat, j, config.step)
        bounds = literal_detect(s_pos, s_feat, tp, tf, config)
        if len(bounds) - 1 == target:
            return bounds
        j += -1 if len(bounds) - 1 < target else 1
    return None


def literal_segmentation(demos, config):
    """The released pipeline, position only, one step at a time: round and clip, per-step window
    medians, scores, detection at the defaults, the modal count, refinement. Each demo's boundaries,
    None where refinement fails. theta_pos is in pixels of the frame, as in the released code."""
    assert not config.use_feat
    s_pos = []
    for demo in demos:
        width, height = demo.frame
        gaze = np.asarray(demo.gaze, dtype=float)
        valid = np.isfinite(gaze).all(axis=1)
        gaze = np.clip(np.round(gaze), 0, [width, height, width, height])
        gaze[~valid] = np.nan
        if config.blinks == "hold":  # each missing sample takes the last valid one (the first, before it)
            held = gaze[int(np.argmax(valid))].copy()
            for t in range(len(gaze)):
                if valid[t]:
                    held = gaze[t].copy()
                else:
                    gaze[t] = held
        filtered = literal_filter(gaze, config.window, config.window_mode)
        s_pos.append(np.r_[0.0, np.linalg.norm(np.diff(filtered, axis=0), axis=1)])
    zeros = [np.zeros(len(s)) for s in s_pos]
    defaults = [literal_detect(s, z, config.theta_pos, config.theta_feat, config) for s, z in zip(s_pos, zeros)]
    if not config.refine:
        return defaults
    counts, freq = np.unique([len(b) - 1 for b in defaults], return_counts=True)
    target = int(counts[freq == freq.max()].min())
    return [literal_refinement(s, z, target, config, config.theta_pos) for s, z in zip(s_pos, zeros)]


# ------------------------------------------------------------------------------------ filtering
@pytest.mark.parametrize("mode", ["released", "paper"])
def test_median_filter_matches_direct_implementation(mode):
    rng = np.random.default_rng(0)
    for _ in range(60):
        n, window = int(rng.integers(1, 90)), int(rng.integers(1, 25))
        gaze = np.round(rng.normal(500, rng.choice([0.5, 3.0, 50.0]), (n, 4)))  # ties, and x.5 medians
        gaze[rng.random(n) < rng.choice([0.0, 0.2, 0.7])] = np.nan  # blinks, some longer than a window
        if rng.random() < 0.3:
            gaze[: int(rng.integers(0, n))] = np.nan  # a leading gap
        gaze[rng.random((n, 4)) < 0.05] = np.nan  # single missing coordinates
        if np.isnan(gaze).any(axis=1).all():
            gaze[-1] = 300.0
        np.testing.assert_array_equal(median_filter(gaze, window, mode), literal_filter(gaze, window, mode))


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
    fast = refine(s_pos, s_feat, target, config, config.theta_pos)
    slow = literal_refinement(s_pos, s_feat, target, config, config.theta_pos)
    if slow is None:
        assert not fast.ok
    else:
        assert fast.ok
        np.testing.assert_array_equal(fast.boundaries, slow)


@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(2, 120), density=st.sampled_from([0.05, 0.3, 1.0]),
       levels=st.sampled_from([2, 5, 1000]), min_seg=st.integers(0, 40), negative=st.booleans())
def test_thinning_identical_to_literal_thinning(seed, n, density, levels, min_seg, negative):
    rng = np.random.default_rng(seed)
    s_pos = np.where(rng.random(n) < density, rng.integers(1, levels + 1, n), 0).astype(float)  # ties
    theta = -1.0 if negative else 0.0  # below zero even step 0 is a candidate (a zero-length segment)
    config = SegmenterConfig(use_feat=False, min_seg=min_seg)
    np.testing.assert_array_equal(
        detect(s_pos, np.zeros(n), theta, 0.04, config), literal_detect(s_pos, np.zeros(n), theta, 0.04, config)
    )


def pipeline_demos(seed, n_demos=10):
    """Operators whose gaze jumps differ in size (some demos must walk), blinks, and in two demos
    gaps longer than a window: one leading, one inside."""
    rng = np.random.default_rng(seed)
    demos = []
    for i in range(n_demos):
        scale = rng.uniform(0.15, 1.0)
        landmarks = [LANDMARKS[0] + scale * (p - LANDMARKS[0]) for p in LANDMARKS]
        gaze, truth = synthetic_gaze(rng, landmarks, rng.integers(50, 80, size=3), blinks=3, glances=2)
        if i == 0:
            gaze[:45] = np.nan
        if i == 1:
            gaze[truth[0] - 30 : truth[0] + 20] = np.nan
        demos.append(Demo(f"demo_{i}", gaze))
    return demos


@pytest.mark.parametrize(
    "seed, window, mode, theta_pos, refine_on, blinks",
    [(0, 20, "released", 50.0, True, "hold"), (0, 20, "released", 50.0, True, "ignore"),
     (1, 20, "released", 150.0, True, "hold"), (2, 10, "paper", 50.0, True, "ignore"),
     (3, 20, "released", 50.0, False, "hold"), (4, 5, "paper", 100.0, True, "ignore")],
)
def test_whole_pipeline_identical_to_released_code(seed, window, mode, theta_pos, refine_on, blinks):
    demos = pipeline_demos(seed)
    config = SegmenterConfig(use_feat=False, window=window, window_mode=mode, theta_pos=theta_pos, refine=refine_on,
                             blinks=blinks)
    results = GazeSegmenter(config).fit_predict(demos)
    for result, literal in zip(results, literal_segmentation(demos, config)):
        if literal is None:
            assert not result.ok
        else:
            assert result.ok
            np.testing.assert_array_equal(result.boundaries, literal)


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


@pytest.mark.parametrize("field, value, accepted", [
    ("window", 0, "an integer >= 1"),
    ("theta_pos", float("nan"), "a finite number >= 0"),
    ("theta_feat", -0.1, "a finite number >= 0"),
    ("min_seg", -1, "None or an integer >= 0"),
    ("step", 0.0, "a finite number > 0"),
    ("window_mode", "wide", "'released' or 'paper'"),
])
def test_config_names_the_bad_field(field, value, accepted):
    with pytest.raises(ValueError, match=f"^{field}: expected {accepted}"):
        SegmenterConfig(**{field: value})


def test_segment_command_refuses_a_nan_threshold(tmp_path, capsys):
    from gazegoal.cli import main

    assert main(["segment", str(tmp_path / "any.hdf5"), "--theta-pos", "nan"]) == 2
    assert "theta_pos: expected a finite number >= 0, got nan" in capsys.readouterr().err


def test_held_blinks_take_the_last_valid_sample():
    gaze = np.array([[np.nan] * 4, [1.0] * 4, [np.nan] * 4, [np.nan] * 4, [5.0] * 4])
    np.testing.assert_array_equal(hold_blinks(gaze)[:, 0], [1, 1, 1, 1, 5])


def test_a_blink_after_a_gaze_shift_delays_the_ignoring_median_not_the_held_one():
    """Gaze jumps 300 px at step 60 and blinks for 4 samples at once: ignoring the missing
    samples leaves the new landmark outnumbered in the window for 4 more steps."""
    gaze = np.where(np.arange(120)[:, None] < 60, 300.0, 600.0) * np.ones(4)
    gaze[61:65] = np.nan
    demo = Demo("demo_0", gaze)
    found = {blinks: GazeSegmenter(use_feat=False, refine=False, blinks=blinks).fit_predict([demo])[0].boundaries
             for blinks in BLINKS}
    assert found["hold"].tolist() == [0, 60, 120] and found["ignore"].tolist() == [0, 62, 120]


def test_a_new_field_at_its_old_behaviour_leaves_the_stored_parameters_unchanged():
    """Blinks were ignored before the field existed: those segmentations (and the runs named by
    their parameters) keep their stored parameters; the held default is stored as such."""
    assert "blinks" not in SegmenterConfig(blinks="ignore").to_dict()
    assert SegmenterConfig().to_dict()["blinks"] == "hold"
    for config in (SegmenterConfig(blinks="ignore", window=5), SegmenterConfig()):
        assert SegmenterConfig.from_dict(config.to_dict()) == config


def test_every_flag_of_the_command_has_help():
    """Every flag of every ``gazegoal`` command says what it sets (the segmenter's from its
    SegmenterConfig field, as training's come from TrainConfig's)."""
    import argparse

    from gazegoal.cli import build_parser

    commands = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)).choices
    for name, command in commands.items():
        for action in command._actions:
            if action.option_strings and action.dest != "help":
                assert action.help, f"gazegoal {name} {action.option_strings[0]} has no help"
