"""SubgoalWrapper: a task as a goal-conditioned Gymnasium environment, fed sub-goals by a source.

The wrapper follows the GoalEnv convention (Gymnasium-Robotics, SB3's ``HerReplayBuffer``): the
observation is a Dict of ``observation`` (the task's low-dimensional observation, flattened),
``achieved_goal`` (the goal vector of the current observation) and ``desired_goal`` (the current
sub-goal), and ``compute_reward`` is vectorised. Where sub-goals come from at test time is a
pluggable goal source:

* :class:`DemoGoals`: reset to a held-out demo's initial state and feed that demo's sub-goal
  frames in order, advancing when the current one is reached or after its segment length plus a
  slack (the fixed scheme advances every H steps), as UVD and goal-conditioned BC evaluate;
  With episodes carrying image goals (:func:`gazegoal.goals.episodes.attach_goal_images`), the
  observation also holds ``desired_goal_image``, the current goal frame's stereo pair or CLIP
  embedding;
* :class:`LearnedGoals`: a ridge-regression sub-goal predictor fitted on training demos (inputs:
  the achieved goal where a sub-task starts and the sub-task index; output: its sub-goal), with no
  demo needed at test time. A fixed horizon's H-step windows share one map, or with
  ``per_window=True`` (goal source ``learned-windows``) each window index gets its own, as each
  sub-task index does.

A source of two sub-goals, as :func:`gazegoal.goals.episodes.load_episodes` reads them from a dataset:

    >>> from gazegoal.goals.schemes import Episode
    >>> episode = Episode("demo_0", np.arange(10, dtype=np.float32)[:, None], boundaries=np.array([0, 4, 10]))
    >>> source = DemoGoals([episode], "gaze")
    >>> source.start(seed=0)
    {}
    >>> source.goal(achieved=None), source.advance(achieved=None)  # the last frames of the two sub-tasks
    (array([3.], dtype=float32), array([9.], dtype=float32))
    >>> LearnedGoals([episode], "gaze").count
    2
    >>> shared, per_window = LearnedGoals([episode], "fixed", 3), LearnedGoals([episode], "fixed", 3, per_window=True)
    >>> len(shared.models), len(per_window.models), per_window.count  # one map, or one per goal of 3 steps
    (1, 3, 3)

:class:`DemoStarts` gives a policy without goals the same held-out initial states as
:class:`DemoGoals`, so every scheme is evaluated on the same placements.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from .schemes import DEFAULT_HORIZON, DEFAULT_SLACK, Episode, GoalSpace, check_scheme, goal_indices, segment_ends


class GoalSource:
    """What the wrapper asks of a source: start an episode, the current goal, advance, due."""

    index: int = 0  # sub-goals passed so far
    elapsed: int = 0  # steps spent on the current sub-goal
    count: int = 1  # sub-goals in an episode
    image_space: gym.spaces.Box | None = None  # set by sources that also give image goals
    demo: str | None = None  # the demo the episode started from, for sources that start from demos

    def start(self, seed: int | None = None) -> dict:
        """Begin an episode; returns options for the task's reset (for example an initial state)."""
        self.index, self.elapsed = 0, 0
        return {}

    def goal(self, achieved: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def due(self) -> bool:
        """Whether the current sub-goal's time is up."""
        raise NotImplementedError

    def goal_image(self) -> np.ndarray | None:
        return None

    def advance(self, achieved: np.ndarray) -> np.ndarray:
        self.index += 1
        self.elapsed = 0
        return self.goal(achieved)

    def resume(self, step: int, subtask: int) -> None:
        """The episode starts mid-task, at control step ``step`` where true sub-task ``subtask``
        begins: the sub-goal of that sub-task, none of its time spent."""
        self.index, self.elapsed = min(subtask, self.count - 1), 0


def window_at(step: int, horizon: int, count: int) -> tuple[int, int]:
    """A fixed horizon's sub-goal at ``step`` of an episode and the steps spent on it, as a source
    that stepped there from the start holds them (of ``count`` sub-goals)."""
    return min(step // horizon, count - 1), step % horizon


class DemoOrder:
    """Which demo an episode starts from: demo ``seed % n`` when seeded (reproducible resets), else
    the next one in turn."""

    def __init__(self, n: int):
        self.n, self._next = n, 0

    def pick(self, seed: int | None = None) -> int:
        if seed is not None:
            self._next = seed
        index = self._next % self.n
        self._next += 1
        return index


class DemoGoals(GoalSource):
    """Sub-goals of held-out demos, one demo per episode in turn."""

    def __init__(self, episodes: list[Episode], scheme: str, horizon: int = DEFAULT_HORIZON,
                 slack: int = DEFAULT_SLACK):
        check_scheme(scheme, horizon)
        if not episodes:
            raise ValueError("DemoGoals: expected at least one demo, got none")
        if slack < 0:
            raise ValueError(f"DemoGoals: expected slack >= 0, got {slack}")
        self.episodes, self.scheme, self.horizon, self.slack = episodes, scheme, horizon, slack
        self.order = DemoOrder(len(episodes))
        with_images = [e.images is not None for e in episodes]
        if any(with_images) and not all(with_images):
            raise ValueError("DemoGoals: either every episode has image goals or none has")
        if all(with_images):
            sample = next(iter(episodes[0].images.values()))
            low, high = (0, 255) if sample.dtype == np.uint8 else (-np.inf, np.inf)
            self.image_space = gym.spaces.Box(low, high, sample.shape, sample.dtype)

    def start(self, seed: int | None = None) -> dict:
        """The demo ``seed % len(episodes)`` when seeded (reproducible resets), else the next one."""
        super().start()
        episode = self.episodes[self.order.pick(seed)]
        self.demo = episode.name
        ends = segment_ends(self.scheme, len(episode), episode.boundaries, self.horizon)
        self.targets = episode.goals[ends]
        starts = np.concatenate([[0], ends[:-1] + 1])
        self.budgets = (ends - starts + 1) + self.slack
        self.count = len(self.targets)
        self.images = [episode.images[f] for f in ends.tolist()] if self.image_space is not None else None
        self.ends = ends
        options = {"state": episode.initial_state} if episode.initial_state is not None else {}
        return options | ({"resume": episode.resume} if episode.resume is not None else {})

    def resume(self, step: int, subtask: int) -> None:
        """The demo's own sub-goal at ``step``: the one whose segment holds it, its elapsed steps
        counted (a fixed horizon's window of ``step``)."""
        if self.scheme == "fixed":
            self.index, self.elapsed = window_at(step, self.horizon, self.count)
            return
        self.index = min(int(np.searchsorted(self.ends, step)), self.count - 1)
        self.elapsed = step - (int(self.ends[self.index - 1]) + 1 if self.index else 0)

    def goal(self, achieved: np.ndarray) -> np.ndarray:
        return self.targets[min(self.index, len(self.targets) - 1)]

    def goal_image(self) -> np.ndarray | None:
        return None if self.images is None else self.images[min(self.index, len(self.images) - 1)]

    def due(self) -> bool:
        if self.scheme == "fixed":
            return self.elapsed >= self.horizon
        return self.elapsed >= self.budgets[min(self.index, len(self.budgets) - 1)]


class LearnedGoals(GoalSource):
    """Predicts each sub-goal from the achieved goal where its sub-task starts (ridge regression),
    one map per sub-task index; a fixed horizon's windows share one unless ``per_window``."""

    def __init__(self, episodes: list[Episode], scheme: str, horizon: int = DEFAULT_HORIZON,
                 slack: int = DEFAULT_SLACK, ridge: float = 1e-3, per_window: bool = False):
        check_scheme(scheme, horizon)
        if not episodes:
            raise ValueError("LearnedGoals: expected at least one training demo, got none")
        if slack < 0 or ridge < 0:
            raise ValueError(f"LearnedGoals: expected slack >= 0 and ridge >= 0, got {slack} and {ridge}")
        self.scheme, self.horizon, self.slack, self.ridge = scheme, horizon, slack, ridge
        self.shared = scheme == "fixed" and not per_window  # one model applied every H steps
        inputs: dict[int, list] = {}
        outputs: dict[int, list] = {}
        lengths: dict[int, list] = {}
        for episode in episodes:
            index = goal_indices(scheme, len(episode), episode.boundaries, horizon)
            if scheme == "fixed" and per_window:  # goal k is given at step kH, as the source steps through them
                starts = horizon * np.arange(len(segment_ends(scheme, len(episode), None, horizon)))
            else:  # where each goal begins: a fixed horizon's sliding goal, every step
                starts = np.flatnonzero(np.r_[True, index[1:] != index[:-1]])
            for k, start in enumerate(starts):
                key = 0 if self.shared else k
                inputs.setdefault(key, []).append(episode.goals[start])
                outputs.setdefault(key, []).append(episode.goals[index[start]])
                lengths.setdefault(key, []).append(index[start] - start + 1)
        self.models = {k: self._fit(np.array(inputs[k]), np.array(outputs[k])) for k in inputs}
        self.budgets = {k: int(np.mean(v)) + slack for k, v in lengths.items()}
        self.count = max(len(segment_ends(scheme, len(e), e.boundaries, horizon)) for e in episodes)

    def _fit(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        x1 = np.hstack([x, np.ones((len(x), 1))])
        reg = self.ridge * np.eye(x1.shape[1])
        reg[-1, -1] = 0.0
        return np.linalg.solve(x1.T @ x1 + reg, x1.T @ y)

    def _key(self) -> int:
        return 0 if self.shared else min(self.index, max(self.models))

    def resume(self, step: int, subtask: int) -> None:
        """Sub-task ``subtask``'s sub-goal, predicted from here; a fixed horizon's window of ``step``."""
        if self.scheme == "fixed":
            self.index, self.elapsed = window_at(step, self.horizon, self.count)
        else:
            super().resume(step, subtask)

    def goal(self, achieved: np.ndarray) -> np.ndarray:
        return (np.append(achieved, 1.0) @ self.models[self._key()]).astype(np.float32)

    def due(self) -> bool:
        if self.scheme == "fixed":
            return self.elapsed >= self.horizon
        return self.elapsed >= self.budgets[self._key()]


class EntryPointWrapper(gym.Wrapper):
    """A wrapper that the registered ids' entry point builds in: its env's spec is the id's own, so
    ``gym.make(env.spec)`` builds it again through the entry point rather than re-applying it."""

    @property
    def spec(self):
        return self.env.spec


class SubgoalWrapper(EntryPointWrapper):
    """Expose the current sub-goal of a task whose observations are Dicts of low-dim arrays.

    Example (with held-out demos read by ``load_episodes("opencap.hdf5", space, "gaze")``; here
    one made-up demo whose two sub-goals are its first and last frames):

        >>> from gazegoal.envs.gym_env import TaskEnv      # or any env with Dict observations
        >>> base = TaskEnv("OpenCap")
        >>> space = GoalSpace.from_tolerances(base.goal_tolerances)
        >>> first, _ = base.reset(seed=0)
        >>> goals = np.repeat(space.vector(first)[None], 20, axis=0)
        >>> demo = Episode("demo_0", goals, boundaries=np.array([0, 1, 20]))
        >>> env = SubgoalWrapper(base, space, DemoGoals([demo], "gaze"))
        >>> obs, info = env.reset(seed=0)
        >>> sorted(obs), info["subtask"]
        (['achieved_goal', 'desired_goal', 'observation'], 0)
        >>> obs, reward, terminated, truncated, info = env.step(np.zeros(env.action_space.shape))
        >>> float(reward), info["subgoals_reached"]     # the arms have not left the first sub-goal
        (0.0, 1)
        >>> env.close()

    Without a source, ``desired_goal`` is zeros and the reward is the task's own. With one, the
    reward of a step is ``compute_reward(achieved_goal, desired_goal, info)`` of the observation it
    returns and of the observation its action was taken on: 0 when every goal dimension is within
    its tolerance, -1 otherwise. That is the convention of SB3's ``HerReplayBuffer``, which relabels
    a transition with the goal of its first observation, so real and relabelled rewards agree; a
    reached goal moves on at once, so the returned ``desired_goal`` is already the next one.
    ``info["subtask"]`` counts the sub-goals reached or passed, ``info["subgoals_reached"]`` those
    reached (the last also when the task reports success). ``compute_terminated`` and
    ``compute_truncated`` complete Gymnasium-Robotics' GoalEnv methods.
    """

    def __init__(self, env: gym.Env, space: GoalSpace, source: GoalSource | None = None):
        if not isinstance(env.observation_space, gym.spaces.Dict):
            raise TypeError(f"SubgoalWrapper: expected an env with a Dict observation space, got "
                            f"{type(env.observation_space).__name__}")
        missing = [k for k in space.keys if k not in env.observation_space.spaces]
        if missing:
            raise ValueError(f"SubgoalWrapper: expected goal keys among the observation's "
                             f"{sorted(env.observation_space.spaces)}, got {missing} that it lacks")
        super().__init__(env)
        self.space, self.source = space, source
        inner = env.observation_space
        probe = {k: np.zeros(s.shape, dtype=np.float32) for k, s in inner.spaces.items()}
        self._sizes = space.sizes(probe)
        self._tolerance = space.tolerance_vector(self._sizes)
        goal = gym.spaces.Box(-np.inf, np.inf, (int(sum(self._sizes)),), np.float32)
        flat = gym.spaces.flatten_space(inner)
        spaces = {
            "observation": gym.spaces.Box(-np.inf, np.inf, flat.shape, np.float32),
            "achieved_goal": goal,
            "desired_goal": goal,
        }
        if source is not None and source.image_space is not None:
            spaces["desired_goal_image"] = source.image_space
        self.observation_space = gym.spaces.Dict(spaces)
        self._desired = np.zeros(goal.shape, dtype=np.float32)

    def _wrap(self, obs: dict, achieved: np.ndarray) -> dict:
        wrapped = {
            "observation": gym.spaces.flatten(self.env.observation_space, obs).astype(np.float32),
            "achieved_goal": achieved,
            "desired_goal": self._desired.copy(),
        }
        if "desired_goal_image" in self.observation_space.spaces:
            wrapped["desired_goal_image"] = self.source.goal_image().copy()
        return wrapped

    def compute_reward(self, achieved_goal, desired_goal, info) -> np.ndarray:
        """0 where every dimension is within tolerance, -1 elsewhere (vectorised over a batch)."""
        achieved_goal, desired_goal = np.asarray(achieved_goal), np.asarray(desired_goal)
        if achieved_goal.shape != desired_goal.shape or achieved_goal.shape[-1:] != self._tolerance.shape:
            raise ValueError(f"compute_reward: expected achieved_goal and desired_goal of one shape (..., "
                             f"{len(self._tolerance)}), got {achieved_goal.shape} and {desired_goal.shape}")
        reached = np.all(np.abs(achieved_goal - desired_goal) <= self._tolerance, axis=-1)
        return reached.astype(np.float32) - 1.0

    def compute_terminated(self, achieved_goal, desired_goal, info) -> bool | np.ndarray:
        """Whether the task succeeded: its own check, reported in ``info``; the goal vectors do not
        decide it (a batch of infos gives an array)."""
        return _flag(info, "success")

    def compute_truncated(self, achieved_goal, desired_goal, info) -> bool | np.ndarray:
        """Whether the simulation gave up (``info["unstable"]``); the step limit is TimeLimit's."""
        return _flag(info, "unstable")

    def reset(self, *, seed=None, options=None):
        options = dict(options or {})
        if self.source is not None:
            options.update(self.source.start(seed))
        obs, info = self.env.reset(seed=seed, options=options)
        self._reached = 0
        achieved = self.space.vector(obs)
        if self.source is not None and "start_step" in info:
            self.source.resume(info["start_step"], info["start_subtask"])
        self._desired = self.source.goal(achieved) if self.source else np.zeros_like(self._desired)
        info.update(subtask=self.source.index if self.source else 0, subgoals_reached=0)
        if self.source is not None and self.source.demo is not None:
            info["demo"] = self.source.demo
        return self._wrap(obs, achieved), info

    def step(self, action):
        obs, task_reward, terminated, truncated, info = self.env.step(action)
        achieved = self.space.vector(obs)
        if self.source is None:
            reward = float(task_reward)
        else:
            reward = float(self.compute_reward(achieved, self._desired, info))
            self.source.elapsed += 1
            # the last sub-goal is the end of the task: the task's own success reaches it
            last = self.source.index == self.source.count - 1
            reached = reward == 0.0 or (last and bool(info.get("success")))
            if (reached or self.source.due()) and self.source.index < self.source.count:
                self._reached += int(reached)
                self._desired = self.source.advance(achieved)
        info.update(subtask=self.source.index if self.source else 0, subgoals_reached=self._reached)
        return self._wrap(obs, achieved), reward, terminated, truncated, info


def _flag(info, key: str) -> bool | np.ndarray:
    """``info[key]`` of one step's info, or an array of them for a batch of infos."""
    if isinstance(info, dict):
        return bool(info.get(key, False))
    return np.array([bool(i.get(key, False)) for i in info])


class GoalEnvMethods(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """The GoalEnv methods of the :class:`SubgoalWrapper` inside, on the outermost wrapper.

    Gymnasium's wrappers no longer forward attributes, so on what ``gym.make`` returns (TimeLimit
    and the checkers around the SubgoalWrapper) ``env.compute_reward`` would be missing; the
    registered ids add this wrapper last (``additional_wrappers``).
    """

    def __init__(self, env: gym.Env):
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)

    def compute_reward(self, achieved_goal, desired_goal, info):
        return self.env.get_wrapper_attr("compute_reward")(achieved_goal, desired_goal, info)

    def compute_terminated(self, achieved_goal, desired_goal, info):
        return self.env.get_wrapper_attr("compute_terminated")(achieved_goal, desired_goal, info)

    def compute_truncated(self, achieved_goal, desired_goal, info):
        return self.env.get_wrapper_attr("compute_truncated")(achieved_goal, desired_goal, info)


class DemoStarts(EntryPointWrapper):
    """Start every episode from a demo's recorded initial simulator state.

    The held-out placements of :class:`DemoGoals` for an env without a goal source, so a policy
    without goals is evaluated on the same initial states as the goal-conditioned ones.

    Example (the states of held-out demos are ``episode.initial_state`` of
    ``load_episodes("opencap.hdf5", space, "final", names=["demo_3", "demo_7"])``; here the
    states of two seeded resets):

        >>> from gazegoal.envs.gym_env import TaskEnv
        >>> base = TaskEnv("OpenCap")
        >>> states = []
        >>> for seed in (3, 7):
        ...     _ = base.reset(seed=seed)
        ...     states.append(base.task.get_state())
        >>> env = DemoStarts(base, states)
        >>> obs, info = env.reset(seed=1)               # the second state (seed % 2)
        >>> bool(np.array_equal(base.task.get_state(), states[1]))
        True
        >>> env.close()
    """

    def __init__(self, env: gym.Env, states: list[np.ndarray], names: list[str] | None = None,
                 resumes: list[dict] | None = None):
        super().__init__(env)
        if not states:
            raise ValueError("DemoStarts: expected at least one initial state, got none")
        for what, given in (("name", names), ("mid-task start", resumes)):
            if given is not None and len(given) != len(states):
                raise ValueError(f"DemoStarts: expected a {what} per state ({len(states)}), got {len(given)}")
        self.states, self.names, self.resumes = states, names, resumes
        self.order = DemoOrder(len(states))

    def reset(self, *, seed=None, options=None):
        """The episode's demo state (``info["demo"]``: its name, where names were given), resumed
        mid-task where ``resumes`` says (:class:`~gazegoal.envs.gym_env.TaskEnv`'s ``resume`` option)."""
        index = self.order.pick(seed)
        start = {"state": self.states[index]} | ({"resume": self.resumes[index]} if self.resumes else {})
        obs, info = self.env.reset(seed=seed, options=start | (options or {}))
        if self.names is not None:
            info["demo"] = self.names[index]
        return obs, info
