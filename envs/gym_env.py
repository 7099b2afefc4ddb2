"""A gazegoal task as a plain Gymnasium environment with Dict observations of float32 arrays.

robosuite's own GymWrapper returns float64 observations under a float32 space, which both
Gymnasium's and SB3's env checkers reject; this adapter casts, seeds the task's generator from
``reset(seed=...)``, and can start an episode from a recorded simulator state
(``reset(options={"state": ...})``), which is how held-out demos are replayed, or resume one
mid-task (``"resume"``: a :class:`MidTaskStart`, a demo's later state with its free hands moved).
A step returns the observation robosuite's own step makes, as the recorder stores it: a demo's
actions replayed from its first state give back its observations bit for bit (re-sampling the
sensors after the step instead gave values off by up to 1e-2 in joint velocities). A step that
MuJoCo refuses to simulate truncates the episode instead of raising.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import mujoco
import numpy as np

from gazegoal.constants import IMAGE_SIZE

from .base import CONTROL_FREQ, GRIPPER_DIMS
from .control import DEFAULT_LOOP
from .placements import MID_TASK_HANDS, TRAIN, region
from .tasks import make_task


@dataclass(frozen=True)
class MidTaskStart:
    """Where an episode resumes: a demo's ``state`` after its executed ``actions``, where its true
    sub-task ``subtask`` (>= 1) begins, the free hands moved by the offset of the arms region
    ``hands`` (None: not moved)."""

    state: np.ndarray
    actions: np.ndarray
    subtask: int
    hands: str | None = MID_TASK_HANDS

    @property
    def step(self) -> int:
        return len(self.actions)


class TaskEnv(gym.Env):
    """Gymnasium view of a :class:`~envs.base.DualArmTask`; the reward is task success (0/1).

    ``info["progress"]`` counts the ground-truth sub-tasks physically done so far, in order (the
    task's own completion checks, latched): a graded outcome where success alone is too coarse.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": CONTROL_FREQ}

    def __init__(self, task: str = "OpenCap", image_size=IMAGE_SIZE, render_mode: str | None = None,
                 control_loop: str = DEFAULT_LOOP, placements: str = TRAIN):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode: expected None or 'rgb_array', got {render_mode!r}")
        self.task_name, self.render_mode = task, render_mode
        self.task = make_task(task, image_size=tuple(image_size), render_images=render_mode is not None,
                              control_loop=control_loop, placements=placements)
        self.task.reset()
        obs = self._observe()
        self.observation_space = gym.spaces.Dict(
            {k: gym.spaces.Box(-np.inf, np.inf, v.shape, np.float32) for k, v in obs.items()}
        )
        self.action_space = gym.spaces.Box(-1.0, 1.0, (self.task.action_dim,), np.float32)
        self.goal_tolerances = dict(self.task.goal_tolerances)
        self.gripper_dims = GRIPPER_DIMS

    def _observe(self) -> dict:
        return self._cast(self.task._get_observations(force_update=True))

    def _cast(self, obs: dict) -> dict:
        return {k: np.atleast_1d(np.asarray(obs[k], dtype=np.float32)) for k in self.task.policy_keys()}

    def reset(self, *, seed=None, options=None):
        """A new episode: drawn from ``seed``, or from a recorded first state (``options["state"]``),
        and then, with ``options["resume"]`` (a :class:`MidTaskStart` or a dict of its fields),
        continued mid-task: its free hands moved by a seeded offset, ``info["progress"]`` and
        ``info["start_subtask"]`` its sub-task, ``info["start_step"]`` the step it resumes at."""
        super().reset(seed=seed)
        options = options or {}
        self.task.rng = np.random.default_rng([int(self.np_random.integers(2**31)), 0])
        self.task.reset()
        state = options.get("state")
        if state is not None:
            self.task.set_state(state)
        self.task.start_episode()
        self._progress = 0
        info = {"success": False, "progress": 0}
        start = options.get("resume")
        if isinstance(start, dict):
            start = MidTaskStart(**start)
        if start is not None:
            hands = region(type(self.task), start.hands) if start.hands else None
            self.task.resume(start.state, start.actions, hands)
            self._progress = start.subtask
            info.update(progress=start.subtask, start_subtask=start.subtask, start_step=start.step)
        self._last = self._observe()
        return self._last, info

    def step(self, action):
        action = np.asarray(action, dtype=np.float64)
        if action.shape != self.action_space.shape:
            raise ValueError(f"action: expected shape {self.action_space.shape}, got {action.shape}")
        if not np.isfinite(action).all():
            # robosuite would keep a NaN in the controller's goal for the rest of the episode (the
            # arm sags while nothing reports it): the episode ends here instead
            info = {"success": False, "unstable": True, "progress": self._progress,
                    "error": f"action: expected finite values, got {action.tolist()}"}
            return self._last, 0.0, False, True, info
        try:
            observed, *_ = self.task.step(action)
        except mujoco.FatalError as error:
            # a policy can drive the scene where MuJoCo gives up (seen: more contacts for one geom
            # pair than mj_maxContact); that episode fails, the evaluation around it goes on. The
            # state is half-stepped, so the last good observation is returned.
            info = {"success": False, "unstable": True, "progress": self._progress, "error": str(error)}
            return self._last, 0.0, False, True, info
        success = bool(self.task._check_success())
        unstable = bool(self.task.is_unstable())
        n_subtasks = len(self.task.subtasks)
        while self._progress < n_subtasks and self.task.subtask_complete(self._progress):
            self._progress += 1
        info = {"success": success, "unstable": unstable, "progress": self._progress}
        self._last = self._cast(observed)
        return self._last, float(success), success, unstable, info

    def render(self):
        if self.render_mode == "rgb_array":
            self.task.sim.forward()
            return self.task.render_stereo()[0]
        return None

    def close(self):
        self.task.close()
