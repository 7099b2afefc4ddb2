"""A scripted demonstrator: waypoints for each arm, followed on OSC_POSE.

A task writes its plan as a list of steps (:class:`Move`, :class:`Wait`, :class:`Confirm`); the
:class:`Expert` turns the plan into 14-dimensional actions (per arm: 3 position deltas, 3
axis-angle deltas, 1 gripper command). Targets are evaluated from the simulator when a move starts,
so the expert reacts to where objects really are. An arm that is not moving holds its last target
and gripper command, which is what keeps the right hand closed on the bottle while the left works.

Per-demonstration variation (speed, offsets, pauses) is drawn by the task's plan from the expert's
random generator; the follower itself is deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.spatial.transform import Rotation

POS_SCALE = 0.05  # OSC_POSE output_max for position (m per step at action 1)
ROT_SCALE = 0.5  # ... and for rotation (rad per step)
# a hand that has come no closer than this over a move's ``stall`` steps is pushing against
# something (a flap resting on what it covers): a person stops there rather than keep pressing
STALL_PROGRESS = 0.001


Target = Callable[[object], tuple[np.ndarray, np.ndarray]]


@dataclass
class Move:
    """Bring one arm's end effector to a pose, then pause there."""

    arm: int
    target: Target  # env -> (position, rotation matrix), evaluated when the move starts
    grip: float  # -1 open, +1 closed
    speed: float = 0.3  # cap on the position action (x 5 cm per step)
    tol: float = 0.008
    rot_tol: float = 0.08
    pause: int = 0
    max_steps: int = 60
    stall: int = 0  # move on after this many steps without coming STALL_PROGRESS closer (0: never)


@dataclass
class Wait:
    """Both arms hold still (for example while the eyes move ahead of the hand)."""

    steps: int


@dataclass
class Confirm:
    """Hold still until ``check(env)`` has held for ``steps`` consecutive steps: a sub-task ends."""

    check: Callable[[object], bool]
    steps: int = 3
    max_steps: int = 40


def gripper_frame(approach, fingers) -> np.ndarray:
    """Rotation of a gripper's end-effector site pointing along ``approach``, closing along ``fingers``.

    The robosuite Robotiq site has its z axis along the approach and its x axis between the
    finger pads.
    """
    z = np.asarray(approach, dtype=float) / np.linalg.norm(approach)
    x = np.asarray(fingers, dtype=float) / np.linalg.norm(fingers)
    return np.column_stack([x, np.cross(z, x), z])


def rotation_delta(current: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Axis-angle (world frame) that rotates ``current`` onto ``target``."""
    return Rotation.from_matrix(target @ current.T).as_rotvec()


class Expert:
    """Follows a plan on a :class:`~envs.base.DualArmTask`.

    ``subtask`` counts the :class:`Confirm` steps passed: the ground-truth sub-task index.
    """

    def __init__(self, env, plan: list):
        self.env = env
        self.plan = list(plan)
        self.index = 0
        self.subtask = 0
        self.failed = False
        self._hold = [(env.eef_pos(a), env.eef_mat(a)) for a in (0, 1)]
        self._grip = [-1.0, -1.0]
        self._started = False
        self._elapsed = 0
        self._streak = 0
        self._target = None
        self._closest, self._stalled = np.inf, 0

    @property
    def done(self) -> bool:
        return self.index >= len(self.plan)

    def _advance(self):
        self.index += 1
        self._started = False
        self._elapsed = 0
        self._streak = 0
        self._closest, self._stalled = np.inf, 0

    def _arm_action(self, arm: int, pos: np.ndarray, mat: np.ndarray, speed: float) -> np.ndarray:
        dpos = np.clip((pos - self.env.eef_pos(arm)) / POS_SCALE, -speed, speed)
        drot = np.clip(rotation_delta(self.env.eef_mat(arm), mat) / ROT_SCALE, -0.6, 0.6)
        return np.concatenate([dpos, drot, [self._grip[arm]]])

    def act(self) -> np.ndarray:
        """The action for the current step (call once per env step)."""
        moving_arm, speed = None, 0.6
        while not self.done:
            step = self.plan[self.index]
            if isinstance(step, Move):
                if not self._started:
                    self._started = True
                    self._target = step.target(self.env)
                    self._hold[step.arm] = self._target
                    self._grip[step.arm] = step.grip
                pos, mat = self._target
                err = np.linalg.norm(pos - self.env.eef_pos(step.arm))
                rot_err = np.linalg.norm(rotation_delta(self.env.eef_mat(step.arm), mat))
                reached = err < step.tol and rot_err < step.rot_tol
                if reached:
                    self._streak += 1
                if err < self._closest - STALL_PROGRESS:
                    self._closest, self._stalled = err, 0
                else:
                    self._stalled += 1
                stalled = step.stall and self._stalled >= step.stall
                if self._streak > step.pause or self._elapsed >= step.max_steps or stalled:
                    self._advance()
                    continue
                moving_arm, speed = step.arm, step.speed
            elif isinstance(step, Wait):
                if self._elapsed >= step.steps:
                    self._advance()
                    continue
            elif isinstance(step, Confirm):
                self._streak = self._streak + 1 if step.check(self.env) else 0
                if self._streak >= step.steps:
                    self.subtask += 1
                    self._advance()
                    continue
                if self._elapsed >= step.max_steps:
                    self.failed = True
                    self.index = len(self.plan)
                    break
            break
        self._elapsed += 1
        actions = []
        for arm in (0, 1):
            pos, mat = self._hold[arm]
            actions.append(self._arm_action(arm, pos, mat, speed if arm == moving_arm else 0.6))
        return np.concatenate(actions)
