"""Sub-goal frames: for each step of a demo, the frame the policy should reach next.

Goal schemes (the step t lies in sub-task k, whose steps are [b_k, b_{k+1})):

* ``gaze``: b from the gaze segmentation; the goal is the last frame of sub-task k,
  b_{k+1} - 1 (for the last sub-task, the demo's final frame);
* ``oracle``: the same from the recorded ground-truth sub-task indices (the upper bound);
* ``fixed``: the frame H steps ahead, clipped at the end (robomimic's HBC, SuSIE);
* ``final``: the last frame; ``none``: no goal.

A frame becomes a goal vector in a :class:`GoalSpace`: by default low-dimensional and
object-centric (both end-effector positions, both grippers, the task's object positions), computed
by the same function from any observation, so ``achieved_goal`` and ``desired_goal`` compare like
with like.

Image goals are an option on top: the goal frame's stereo pair (``stereo``, channel-first uint8
``(6, H, W)``, left then right) or its CLIP embedding (``clip``, both eyes' 512-d features
concatenated). Reaching is still judged on the goal vector; the image only conditions the policy.

What an env is given as goals (scheme, source, slack, images) is one :class:`GoalSpec`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gazegoal.segmentation.features import DEFAULT_PRETRAINED, missing_checkpoint, spells_none

SCHEMES = ("gaze", "oracle", "fixed", "final", "none")
GOAL_IMAGES = ("stereo", "clip")
# where sub-goals come from at test time: held-out demos, or a predictor (learned-windows: a fixed
# horizon's predictor with one map per window index, docs/hypotheses.md's E2)
GOAL_SOURCES = ("demo", "learned", "learned-windows")
DEFAULT_HORIZON = 10  # the fixed scheme's sub-goal horizon in steps, robomimic HBC's
# steps a rollout may spend past a sub-goal's segment length before the next sub-goal is given
DEFAULT_SLACK = 10


@dataclass(frozen=True)
class GoalSpace:
    """Which observation keys make a goal, and how close counts as reached (per key, max-abs).

        >>> space = GoalSpace.from_tolerances({"robot0_eef_pos": 0.02, "robot0_gripper": 0.5})
        >>> obs = {"robot0_eef_pos": np.array([0.1, 0.2, 0.9]), "robot0_gripper": np.array([1.0])}
        >>> space.vector(obs)
        array([0.1, 0.2, 0.9, 1. ], dtype=float32)
        >>> space.tolerance_vector(space.sizes(obs))
        array([0.02, 0.02, 0.02, 0.5 ], dtype=float32)
    """

    keys: tuple[str, ...]
    tolerances: tuple[float, ...]

    @classmethod
    def from_tolerances(cls, tolerances: dict[str, float]) -> "GoalSpace":
        """The space of a task's ``goal_tolerances``: observation key -> how close counts as reached."""
        return cls(tuple(tolerances), tuple(float(v) for v in tolerances.values()))

    def sizes(self, obs: dict) -> list[int]:
        return [int(np.asarray(obs[k]).shape[-1]) for k in self.keys]

    def vector(self, obs: dict) -> np.ndarray:
        """Goal vector(s) of one observation dict or of arrays with a leading time axis."""
        missing = [k for k in self.keys if k not in obs]
        if missing:
            raise KeyError(f"observation lacks goal keys {missing}")
        return np.concatenate([np.asarray(obs[k], dtype=np.float32) for k in self.keys], axis=-1)

    def tolerance_vector(self, sizes: list[int]) -> np.ndarray:
        return np.concatenate([np.full(n, tol, dtype=np.float32) for n, tol in zip(sizes, self.tolerances)])


@dataclass
class Episode:
    """A training or held-out demo as goal sources need it."""

    name: str
    goals: np.ndarray  # (T, G) goal vector of every frame
    boundaries: np.ndarray | None  # [0, ..., T] for the segment schemes
    initial_state: np.ndarray | None = None
    images: dict[int, np.ndarray] | None = None  # goal frame index -> image goal (see goal_frames)
    # where an episode resumes mid-task (load_episodes' start_subtask): the state at the first step of
    # that true sub-task, the actions that led there, the sub-task's index
    resume: dict | None = None

    def __len__(self) -> int:
        return len(self.goals)


def check_scheme(scheme: str, horizon: int = DEFAULT_HORIZON) -> None:
    if scheme not in SCHEMES:
        raise ValueError(f"goal scheme: expected one of {', '.join(SCHEMES)}, got {scheme!r}")
    if scheme == "fixed" and horizon < 1:
        raise ValueError(f"horizon: expected >= 1 steps for the fixed scheme, got {horizon}")


def check_source(scheme: str, source: str) -> None:
    """A goal source that changes something under ``scheme`` (one that would be ignored is refused)."""
    if scheme == "none" and source == "learned-windows":
        raise ValueError("goal source learned-windows: no effect with goal scheme none (no goals, so no predictor "
                         "to give one map per window); expected learned (fresh placements) or demo (the demos' own)")


class GoalSpecError(ValueError):
    """A refused :class:`GoalSpec`: ``fields`` are the fields at fault, so that a caller can name
    them as its user wrote them (:meth:`named`: bc.py's flags, ``gym.make``'s keywords)."""

    def __init__(self, fields: tuple[str, ...], reason: str):
        super().__init__(f"{'/'.join(fields)}: {reason}")
        self.fields, self.reason = fields, reason

    def named(self, names: dict[str, str]) -> ValueError:
        """The same refusal with each field called ``names[field]``."""
        return ValueError(f"{'/'.join(names[f] for f in self.fields)}: {self.reason}")


@dataclass(frozen=True)
class GoalSpec:
    """What a goal-conditioned env is given as goals, checked once, when made: the goal scheme
    ``goals`` (``horizon``: the fixed scheme's, in steps), where sub-goals come from at test time
    (``source``: one of :data:`GOAL_SOURCES`), the ``slack`` steps a rollout may spend past a
    sub-goal's segment length before the next, and the goal frame's image as an extra input
    (``images``: None, ``stereo`` or ``clip``; ``clip_pretrained``: the open_clip tag or checkpoint
    of ``clip``, None for random weights). ``gym.make`` takes one whole, and
    :attr:`TrainConfig.goal_spec <gazegoal.training.config.TrainConfig.goal_spec>` is a run's.

        >>> import gymnasium as gym
        >>> env = gym.make("gazegoal:GazeGoal-OpenCap", goal=GoalSpec("none"))  # no goals: no dataset needed
        >>> obs, info = env.reset(seed=0)
        >>> bool(obs["desired_goal"].any())
        False
        >>> env.close()
        >>> GoalSpec("fixed", horizon=5, source="learned")
        GoalSpec(goals='fixed', horizon=5, source='learned', slack=10, images=None, clip_pretrained='laion2b_s34b_b79k')
        >>> GoalSpec("gaze", source="learned", images="stereo")
        Traceback (most recent call last):
        ...
        gazegoal.goals.schemes.GoalSpecError: images: expected goal source demo and a goal scheme, got goal source learned
        and goal scheme gaze (a learned predictor outputs goal vectors, not frames)

    With demo goals, ``gym.make("GazeGoal-OpenCap", goal=GoalSpec("gaze"), dataset="data/opencap-200.hdf5")``.
    """

    goals: str = "none"
    horizon: int = DEFAULT_HORIZON
    source: str = "demo"
    slack: int = DEFAULT_SLACK
    images: str | None = None
    clip_pretrained: str | None = DEFAULT_PRETRAINED

    def __post_init__(self):
        try:
            check_scheme(self.goals, self.horizon)
        except ValueError as exc:
            raise GoalSpecError(("goals", "horizon"), str(exc)) from None
        if self.source not in GOAL_SOURCES:
            raise GoalSpecError(("source",), f"expected one of {', '.join(GOAL_SOURCES)}, got {self.source!r}")
        try:
            check_source(self.goals, self.source)
        except ValueError as exc:
            raise GoalSpecError(("source", "goals"), str(exc)) from None
        if self.slack < 0:
            raise GoalSpecError(("slack",), f"expected an integer >= 0, got {self.slack}")
        if self.images not in (None, *GOAL_IMAGES):
            raise GoalSpecError(("images",), f"expected None or one of {', '.join(GOAL_IMAGES)}, got {self.images!r}")
        if self.images is not None and (self.source != "demo" or self.goals == "none"):
            raise GoalSpecError(("images",), f"expected goal source demo and a goal scheme, got goal source "
                                f"{self.source} and goal scheme {self.goals} (a learned predictor outputs goal "
                                "vectors, not frames)")
        if self.images == "clip" and missing_checkpoint(self.clip_pretrained):
            raise GoalSpecError(("clip_pretrained",), f"expected an open_clip tag or a checkpoint file, got "
                                f"{self.clip_pretrained!r}, which does not exist")
        if self.images == "clip" and spells_none(self.clip_pretrained):
            raise GoalSpecError(("clip_pretrained",), f"expected an open_clip tag, a checkpoint file or None (random "
                                f"weights), got the string {self.clip_pretrained!r}")


def boundaries_from_subtask(subtask: np.ndarray) -> np.ndarray:
    """Ground-truth boundaries [0, b1, ..., T] from per-step sub-task indices."""
    subtask = np.asarray(subtask)
    changes = np.flatnonzero(subtask[1:] != subtask[:-1]) + 1
    return np.concatenate([[0], changes, [len(subtask)]]).astype(np.int64)


def perturb_boundaries(boundaries, shift: int = 0, count: int = 0) -> np.ndarray:
    """A segmentation error of known size (the dose-response study): every interior boundary moved
    ``shift`` steps (later when positive), kept inside the demo, boundaries that meet merged; then
    with ``count=-1`` the middle interior boundary missing, with ``count=1`` an extra one in the
    middle of the longest segment.

        >>> perturb_boundaries([0, 90, 200, 250], shift=-5).tolist()
        [0, 85, 195, 250]
        >>> perturb_boundaries([0, 90, 200, 250], count=-1).tolist(), perturb_boundaries([0, 90, 250], count=1).tolist()
        ([0, 90, 250], [0, 90, 170, 250])
    """
    b = np.asarray(boundaries, dtype=np.int64)
    if count not in (-1, 0, 1):
        raise ValueError(f"perturb_boundaries: expected count -1, 0 or 1, got {count}")
    interior = np.unique(np.clip(b[1:-1] + shift, 1, b[-1] - 1))
    if count == -1 and len(interior):
        interior = np.delete(interior, len(interior) // 2)
    edges = np.concatenate([[0], interior, [b[-1]]])
    if count == 1:
        longest = int(np.argmax(np.diff(edges)))
        edges = np.insert(edges, longest + 1, (edges[longest] + edges[longest + 1]) // 2)
    return edges.astype(np.int64)


def goal_indices(scheme: str, length: int, boundaries: np.ndarray | None = None,
                 horizon: int = DEFAULT_HORIZON) -> np.ndarray:
    """Per step, the index of its goal frame (``none``: -1)."""
    check_scheme(scheme, horizon)
    t = np.arange(length)
    if scheme == "none":
        return np.full(length, -1)
    if scheme == "final":
        return np.full(length, length - 1)
    if scheme == "fixed":
        return np.minimum(t + horizon, length - 1)
    if boundaries is None:
        raise ValueError(f"the {scheme!r} scheme needs sub-task boundaries")
    boundaries = np.asarray(boundaries)
    if boundaries[0] != 0 or boundaries[-1] != length:
        raise ValueError(f"boundaries must run from 0 to the demo length {length}, got {boundaries.tolist()}")
    segment = np.searchsorted(boundaries, t, side="right") - 1
    return boundaries[segment + 1] - 1


def goal_frames(scheme: str, length: int, boundaries: np.ndarray | None = None,
                horizon: int = DEFAULT_HORIZON) -> np.ndarray:
    """Every frame that serves as a goal, in training (per-step goals) or at test time."""
    if scheme == "none":
        return np.zeros(0, dtype=np.int64)
    train = goal_indices(scheme, length, boundaries, horizon)
    return np.union1d(train, segment_ends(scheme, length, boundaries, horizon))


def segment_ends(scheme: str, length: int, boundaries: np.ndarray | None = None,
                 horizon: int = DEFAULT_HORIZON) -> np.ndarray:
    """The goal frames a policy is given in turn at test time.

    For the segment schemes, the last frame of each sub-task. For ``fixed``, robomimic HBC's
    re-planning: every H steps the frame H steps ahead, i.e. frames H, 2H, ... (and the last).
    """
    if scheme == "fixed":
        check_scheme(scheme, horizon)
        return np.unique(np.minimum(np.arange(1, -(-length // horizon) + 1) * horizon, length - 1))
    return np.unique(goal_indices(scheme, length, boundaries, horizon))
