"""``gazegoal view``: demos as a Rerun recording, to scrub through a segmentation by eye.

Per demo, on a ``step`` timeline and a ``time`` timeline (seconds at the recording rate): both
head-camera frames with each eye's gaze on its image (raw, absent in a blink, and filtered), the
current sub-goal frames (the gaze scheme's: the last frame of the current sub-task, from the
refined boundaries), raw and filtered gaze, the position (and feature) change score with its
thresholds at the defaults and after refinement, the boundaries before and after refinement and
the true gaze transitions as events, the sub-task index detected and true (counted from the true
transitions, as :mod:`gazegoal.segmentation.metrics` scores them) and blinks. Entities live under the demo's
name; the recording carries a blueprint with one tab per demo. Frames come from the file, or are
rendered from the stored states of a states-only file (as ``gazegoal render`` does, not written).

Evaluation episodes too (``train/bc.py --rerun N``, :func:`write_rollout`): per step the policy's
current sub-goal (its index and vector, beside the achieved goal), the sub-tasks done in the physics
and the sub-goals reached, the sub-goal switches and the outcome as events.

Rerun is an optional extra (``pip install -e ".[view]"``); only :func:`view` and
:func:`write_rollout` import it.
"""

from __future__ import annotations

import argparse
import os
import sys
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .data.dataset import IMAGE_KEYS, IMAGE_SIZE, DatasetError, load_demos, open_dataset
from .goals.schemes import goal_indices
from .segmentation.metrics import ground_truth
from .segmentation.segment import GazeSegmenter, SegmenterConfig

PAPER_RATE = 10  # Hz: the authors' recordings, whose files carry no rate
TIMELINES = ("step", "time")
MISSING_EXTRA = 'needs rerun-sdk, which the view extra installs: pip install -e ".[view]"'
JPEG_QUALITY = 90  # frames as JPEG: a tenth of the raw size, and the viewer decodes them as fast


@dataclass
class DemoView:
    """What the viewer shows of one demo; gaze in pixels of ``frame``, boundaries ``[0, ..., T]``."""

    name: str
    rate: float
    frame: tuple[int, int]
    left: np.ndarray  # (T, H, W, 3) RGB
    right: np.ndarray
    gaze: np.ndarray  # (T, 4) as recorded, NaN in a blink
    filtered: np.ndarray  # (T, 4) median-filtered
    s_pos: np.ndarray
    s_feat: np.ndarray | None  # None without image features
    theta_pos: tuple[float, float]  # (default, refined) in this demo's pixels
    theta_feat: tuple[float, float]
    default: np.ndarray  # boundaries at the default thresholds (before refinement)
    refined: np.ndarray
    truth: np.ndarray | None  # true transitions (interior steps), None where the data has none
    status: str  # "" or why refinement found no thresholds (the boundaries are then the defaults)

    def __len__(self) -> int:
        return len(self.gaze)

    @property
    def blink(self) -> np.ndarray:
        return ~np.isfinite(self.gaze).all(axis=1)

    @property
    def detected_subtask(self) -> np.ndarray:
        return np.searchsorted(self.refined, np.arange(len(self)), side="right") - 1

    @property
    def true_subtask(self) -> np.ndarray | None:
        return None if self.truth is None else np.searchsorted(self.truth, np.arange(len(self)), side="right")

    @property
    def subgoal(self) -> np.ndarray:
        """Per step, the index of its sub-goal frame."""
        return goal_indices("gaze", len(self), self.refined)

    def image_gaze(self, gaze: np.ndarray) -> np.ndarray:
        """Gaze (T, 4) in pixels of ``frame`` -> pixels of the stored images."""
        height, width = self.left.shape[1:3]
        return gaze * np.array([width / self.frame[0], height / self.frame[1]] * 2)


def demo_range(text: str) -> range:
    """``--demos A-B``: demos A to B, both included."""
    try:
        first, last = (int(v) for v in text.split("-"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected A-B (demo indices, both included), got {text!r}") from None
    if not 0 <= first <= last:
        raise argparse.ArgumentTypeError(f"expected A-B with 0 <= A <= B, got {text!r}")
    return range(first, last + 1)


def load_views(path, config: SegmenterConfig, indices, flag: str, clip_pretrained=None, encoder=None,
               image_size: str | None = None) -> list[DemoView]:
    """Segment every demo of ``path`` (refinement's target count is the dataset's) and describe the
    demos at ``indices``; ``flag`` names the selection in an error, ``image_size`` (WxH, default
    IMAGE_SIZE) the frames rendered for a states-only file."""
    from .segmentation.pipeline import compute_features, feature_cache_dir

    path = Path(path)
    # an authors' folder is read whole: its demos are one file each, with their frames
    demos = load_demos(path, images=config.use_feat or path.is_dir())
    if indices[-1] >= len(demos):
        raise ValueError(f"{path}: {flag} out of range (0..{len(demos) - 1})")
    features = (compute_features(demos, config, clip_pretrained, cache_dir=feature_cache_dir(path), encoder=encoder)
                if config.use_feat else None)
    segmenter = GazeSegmenter(config)
    try:
        scores = segmenter.scores(demos, features)
    except ValueError as exc:  # a demo the segmenter cannot take: name the file
        raise DatasetError(f"{path}: {exc}") from None
    refined = segmenter.fit(demos, scores=scores).predict(demos, scores=scores)
    default = GazeSegmenter(config, refine=False).predict(demos, scores=scores)
    truth = ground_truth(demos)
    rate = PAPER_RATE if path.is_dir() else _rate(path)
    frames = _frames(path, [demos[k] for k in indices], image_size)
    return [
        DemoView(
            name=demos[k].name, rate=rate, frame=demos[k].frame, left=left, right=right, gaze=demos[k].gaze,
            filtered=scores[k].filtered, s_pos=scores[k].s_pos, s_feat=scores[k].s_feat if config.use_feat else None,
            theta_pos=(default[k].theta_pos, refined[k].theta_pos), theta_feat=(default[k].theta_feat, refined[k].theta_feat),
            default=default[k].boundaries, refined=refined[k].boundaries, truth=truth[k] if truth else None,
            status=refined[k].reason,
        )
        for k, (left, right) in zip(indices, frames)
    ]


def _rate(path: Path) -> float:
    with open_dataset(path) as f:
        return float(f["data"].attrs["control_freq"])


def _frames(path: Path, demos, image_size: str | None) -> list[tuple[np.ndarray, np.ndarray]]:
    """Each demo's (left, right) frames: loaded, read from the file, or rendered from its states."""
    out, states, task = [], {}, None
    with nullcontext() if path.is_dir() else open_dataset(path) as f:  # a folder's demos come with frames
        for i, demo in enumerate(demos):
            if demo.left_images is not None:
                out.append((demo.left_images, demo.right_images))
                continue
            group = f["data"][demo.name]
            if all(key in group for key in IMAGE_KEYS):
                out.append(tuple(np.asarray(group[key]) for key in IMAGE_KEYS))
            else:
                out.append(None)
                states[i], task = np.asarray(group["states"]), str(f["data"].attrs["task"])
    if states:
        for i, frames in zip(states, _render(task, list(states.values()), image_size)):
            out[i] = frames
    return out


def _render(task: str, states: list[np.ndarray], image_size: str | None):
    """Stereo frames of stored states, rendered as ``gazegoal render`` renders them."""
    from gazegoal.constants import parse_size
    from gazegoal.envs.recorder import env_render
    from gazegoal.envs.tasks import make_task

    env = make_task(task, image_size=parse_size(image_size) if image_size else IMAGE_SIZE, render_images=True)
    env.reset()
    try:
        for demo_states in states:
            pairs = [env_render(env, s) for s in demo_states]
            yield np.stack([p[0] for p in pairs]), np.stack([p[1] for p in pairs])
    finally:
        env.close()


# ------------------------------------------------------------------------------------ recording
RAW, FILTERED = (255, 220, 0), (0, 200, 255)  # gaze points: the eye as recorded, what the segmenter uses
EYES = (("left", slice(0, 2)), ("right", slice(2, 4)))
GAZE_NAMES = ["lx", "ly", "rx", "ry"]


def view(path, config: SegmenterConfig, indices, flag: str, out=None, spawn: bool = False, clip_pretrained=None,
         encoder=None, image_size: str | None = None, png=None, at: int | None = None) -> str:
    """Write the demos at ``indices`` to ``out`` (default ``<dataset>.rrd``), or stream them to a
    spawned viewer where there is a display; ``png``: also a still of the first demo's panels at step
    ``at`` (default its first refined boundary). Returns what was done, in one line."""
    try:
        import rerun as rr
    except ImportError:
        raise ValueError(MISSING_EXTRA) from None
    if at is not None and not png:
        raise ValueError(f"--at {at}: the step of a still, expected with --png FILE")
    views = load_views(path, config, indices, flag, clip_pretrained, encoder, image_size)
    out = Path(out or f"{Path(path).stem}.rrd")
    names = ", ".join(v.name for v in views)
    still = ""
    if png:
        from .segmentation.plots import viewer_still

        first = views[0]
        step = at if at is not None else int(first.refined[1]) if len(first.refined) > 2 else 0
        if not 0 <= step < len(first):
            raise ValueError(f"--at {step}: expected a step of {first.name} (0..{len(first) - 1})")
        viewer_still(first, step, png)
        still = f"; a still of {first.name} at step {step} in {png}"
    shown = spawn and has_display()
    with rr.RecordingStream("gazegoal") as rec:
        rec.set_log_time_enabled(False)  # the demos' own timelines only, not when they were logged
        if shown:
            rec.spawn(default_blueprint=blueprint(views))
        else:
            out.parent.mkdir(parents=True, exist_ok=True)
            rec.save(out, default_blueprint=blueprint(views))
        rec.send_recording_name(f"{Path(path).name}: {names}")
        for v in views:
            record(rec, v)
    demos = f"{len(views)} demo{'s' * (len(views) != 1)} ({names})"
    if shown:
        return f"sent {demos} to a Rerun viewer{still}"
    where = "no display to open a viewer on: " if spawn else ""
    return f"{where}wrote {demos} to {out}; open it with `rerun {out}`{' where there is a display' * spawn}{still}"


def has_display() -> bool:
    return sys.platform in ("darwin", "win32") or bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def entity(v: DemoView | RolloutView, *parts: str) -> str:
    import rerun as rr

    return "/".join([rr.escape_entity_path_part(v.name), *parts])


def timeline(steps: np.ndarray, rate: float) -> list:
    """The ``step`` and ``time`` columns of samples at ``steps``."""
    import rerun as rr

    return [rr.TimeColumn(TIMELINES[0], sequence=steps), rr.TimeColumn(TIMELINES[1], duration=steps / rate)]


def log_series(rec, path: str, times: list, values, labels, colors=None) -> None:
    import rerun as rr

    rec.log(path, rr.SeriesLines(names=labels, colors=colors), static=True)
    rec.send_columns(path, indexes=times, columns=rr.Scalars.columns(scalars=values))


def log_events(rec, path: str, at, texts: list[str], rate: float, level: str = "INFO") -> None:
    import rerun as rr

    at = np.asarray(at, dtype=np.int64)
    rec.send_columns(path, indexes=timeline(at, rate), columns=rr.TextLog.columns(text=texts, level=[level] * len(at)))


def record(rec, v: DemoView) -> None:
    """Log one demo into a recording stream."""
    import rerun as rr

    steps = np.arange(len(v))
    times = timeline(steps, v.rate)

    def series(name, values, labels, colors=None):
        log_series(rec, entity(v, name), times, values, labels, colors)

    def events(name, at, texts, level="INFO"):
        log_events(rec, entity(v, "events", name), at, texts, v.rate, level)

    def points(name, gaze, color, label):
        valid = np.isfinite(gaze).all(axis=1)
        rec.send_columns(entity(v, name), indexes=times,
                         columns=rr.Points2D.columns(positions=gaze[valid], colors=[color] * int(valid.sum()),
                                                     labels=[label] * int(valid.sum()), radii=[3.0] * int(valid.sum()))
                         .partition(valid.astype(np.int64)))

    series("gaze/raw", v.gaze, [f"{n} raw" for n in GAZE_NAMES])
    series("gaze/filtered", v.filtered, [f"{n} filtered" for n in GAZE_NAMES])
    series("blink", v.blink.astype(np.float64), "blink", [(128, 128, 128)])
    for score, label, values, (default, refined) in (("position", "s_pos", v.s_pos, v.theta_pos),
                                                     ("feature", "s_feat", v.s_feat, v.theta_feat)):
        if values is None:
            continue
        series(f"scores/{score}/score", values, label, [(214, 39, 40)])
        series(f"scores/{score}/theta_default", np.full(len(v), default), "default threshold", [(150, 150, 150)])
        series(f"scores/{score}/theta_refined", np.full(len(v), refined), "refined threshold", [(0, 0, 0)])
    series("subtask/detected", v.detected_subtask.astype(np.float64), "detected", [(31, 119, 180)])
    if v.truth is not None:
        series("subtask/true", v.true_subtask.astype(np.float64), "true", [(44, 160, 44)])
    for name, bounds, how in (("boundary_default", v.default, "default thresholds"),
                              ("boundary_refined", v.refined, "refined")):
        interior = bounds[1:-1]
        events(name, interior, [f"boundary {k + 1} ({how})" for k in range(len(interior))])
    if v.truth is not None:
        events("transition_true", v.truth, [f"true transition {k + 1}" for k in range(len(v.truth))])
    starts = np.flatnonzero(np.diff(v.blink.astype(np.int8), prepend=0) == 1)
    ends = np.flatnonzero(np.diff(v.blink.astype(np.int8), append=0) == -1) + 1
    events("blink", starts, [f"blink, {n} step{'' if n == 1 else 's'}" for n in ends - starts], level="DEBUG")
    if v.status:
        events("status", [0], [f"refinement failed: {v.status}; the boundaries are the defaults'"], level="WARN")

    raw, filtered = v.image_gaze(v.gaze), v.image_gaze(v.filtered)
    for eye, columns in EYES:
        points(f"live/{eye}/gaze", raw[:, columns], RAW, "gaze")
        points(f"live/{eye}/filtered", filtered[:, columns], FILTERED, "filtered")
    subgoal = v.subgoal
    for t in steps:
        rec.set_time(TIMELINES[0], sequence=t)
        rec.set_time(TIMELINES[1], duration=t / v.rate)
        changed = t == 0 or subgoal[t] != subgoal[t - 1]  # the viewer holds the latest sub-goal frame
        for eye, frames in (("left", v.left), ("right", v.right)):
            rec.log(entity(v, "live", eye), rr.Image(frames[t]).compress(jpeg_quality=JPEG_QUALITY))
            if changed:
                rec.log(entity(v, "subgoal", eye), rr.Image(frames[subgoal[t]]).compress(jpeg_quality=JPEG_QUALITY))


def blueprint(views: list[DemoView]):
    """One tab per demo: frames on top, the series below, the events beside them."""
    import rerun.blueprint as rrb

    def tab(v):
        frames = [rrb.Spatial2DView(origin=entity(v, part, eye), name=f"{label} ({eye})")
                  for part, label in (("live", "live"), ("subgoal", "sub-goal")) for eye, _ in EYES]
        plots = [rrb.TimeSeriesView(origin=entity(v, "gaze"), name="gaze (px)"),
                 rrb.TimeSeriesView(origin=entity(v, "scores", "position"), name="position score")]
        if v.s_feat is not None:
            plots.append(rrb.TimeSeriesView(origin=entity(v, "scores", "feature"), name="feature score"))
        plots.append(rrb.TimeSeriesView(origin=entity(v), contents=["$origin/subtask/**", "$origin/blink"],
                                        name="sub-task and blinks"))
        return rrb.Vertical(rrb.Horizontal(*frames),
                            rrb.Horizontal(rrb.Vertical(*plots), rrb.TextLogView(origin=entity(v, "events"), name="events"),
                                           column_shares=[3, 1]),
                            row_shares=[1, 2], name=v.name)

    return rrb.Blueprint(rrb.Tabs(*(tab(v) for v in views)), collapse_panels=True)


# ------------------------------------------------------------------------------------- rollouts
@dataclass
class RolloutView:
    """What the viewer shows of one evaluation episode: per sample, the reset and then each control
    step, what the env returned (an episode of L steps has L + 1 samples, as its GIF has frames)."""

    name: str
    rate: float
    goal_names: list[str]  # one per dimension of the goal vector
    subgoal: np.ndarray  # (L + 1,) the current sub-goal's index: those reached or passed over (info["subtask"])
    desired: np.ndarray  # (L + 1, G) the current sub-goal, which the policy acts on next
    achieved: np.ndarray  # (L + 1, G)
    progress: np.ndarray  # (L + 1,) sub-tasks done in the physics
    reached: np.ndarray  # (L + 1,) sub-goals reached
    success: bool
    cause: str  # why a failure ended (the step limit, or the simulation giving up); "" for a success

    def __len__(self) -> int:
        return len(self.subgoal) - 1

    @classmethod
    def from_steps(cls, name: str, rate: float, goal_names: list[str], steps: list[tuple[dict, dict]]) -> RolloutView:
        """From the ``(obs, info)`` of the reset and of every step, as ``training.rollouts.play`` gives them."""
        if len(steps) < 2:
            raise ValueError(f"{name}: expected the reset and at least one step, got {len(steps)} samples")
        obs, info = zip(*steps)
        last = info[-1]
        if last["success"]:
            cause = ""
        elif last.get("unstable"):
            cause = f"the simulation gave up: {last.get('error', 'unstable')}"
        else:
            cause = "the step limit"
        return cls(name=name, rate=rate, goal_names=goal_names,
                   subgoal=np.array([i["subtask"] for i in info]), desired=np.stack([o["desired_goal"] for o in obs]),
                   achieved=np.stack([o["achieved_goal"] for o in obs]),
                   progress=np.array([i["progress"] for i in info]),
                   reached=np.array([i["subgoals_reached"] for i in info]), success=bool(last["success"]), cause=cause)

    @property
    def switches(self) -> np.ndarray:
        """The samples where the current sub-goal changed."""
        return np.flatnonzero(np.diff(self.subgoal)) + 1

    @property
    def outcome(self) -> str:
        done, reached = int(self.progress[-1]), int(self.reached[-1])
        cause = f" ({self.cause})" if self.cause else ""
        return (f"{'success' if self.success else 'failure'} after {len(self)} steps{cause}: "
                f"{done} sub-task{'s' * (done != 1)} done, {reached} sub-goal{'s' * (reached != 1)} reached")


def goal_names(keys, sizes) -> list[str]:
    """A goal vector's dimensions, named by observation key (``cap_pos[2]``)."""
    return [f"{key}[{i}]" for key, size in zip(keys, sizes) for i in range(size)]


def write_rollout(out, v: RolloutView, title: str) -> None:
    """One episode's recording to ``out``, named ``title`` in the viewer."""
    try:
        import rerun as rr
    except ImportError:
        raise ValueError(MISSING_EXTRA) from None
    with rr.RecordingStream("gazegoal") as rec:
        rec.set_log_time_enabled(False)
        rec.save(out, default_blueprint=rollout_blueprint(v))
        rec.send_recording_name(title)
        record_rollout(rec, v)


def record_rollout(rec, v: RolloutView) -> None:
    """Log one episode into a recording stream."""
    times = timeline(np.arange(len(v) + 1), v.rate)

    def series(name, values, labels, colors=None):
        log_series(rec, entity(v, name), times, np.asarray(values, dtype=np.float64), labels, colors)

    series("subgoal/index", v.subgoal, "sub-goal index", [(31, 119, 180)])
    series("subgoal/vector", v.desired, v.goal_names)
    series("achieved", v.achieved, [f"{n} achieved" for n in v.goal_names])
    series("progress/subtasks_done", v.progress, "sub-tasks done", [(44, 160, 44)])
    series("progress/subgoals_reached", v.reached, "sub-goals reached", [(255, 127, 14)])
    at = v.switches
    how = np.where(v.reached[at] > v.reached[at - 1], "reached", "passed over")
    log_events(rec, entity(v, "events", "subgoal_switch"), at,
               [f"sub-goal {v.subgoal[t - 1]} {h}: on to {v.subgoal[t]}" for t, h in zip(at, how)], v.rate)
    log_events(rec, entity(v, "events", "outcome"), [len(v)], [v.outcome], v.rate,
               level="INFO" if v.success else "WARN")


def rollout_blueprint(v: RolloutView):
    """The sub-goal index with the progress, the sub-goal and achieved vectors, the events beside them."""
    import rerun.blueprint as rrb

    plots = [rrb.TimeSeriesView(origin=entity(v), contents=["$origin/subgoal/index", "$origin/progress/**"],
                                name="sub-goal and progress"),
             rrb.TimeSeriesView(origin=entity(v, "subgoal", "vector"), name="sub-goal"),
             rrb.TimeSeriesView(origin=entity(v, "achieved"), name="achieved goal")]
    return rrb.Blueprint(rrb.Horizontal(rrb.Vertical(*plots), rrb.TextLogView(origin=entity(v, "events"), name="events"),
                                        column_shares=[3, 1]), collapse_panels=True)
