"""Placement regions: where a task's objects and arms start, by name (``placements=`` of a task,
``gym.make`` and ``gazegoal collect --placements``).

Each task states its training ranges as data: ``PLACEMENT`` in its module maps each uniform draw
of its reset to its (low, high), its class names the draw that moves the scene across the table
(``placement_shift``, along y, between the arms) and its bounded yaws (``placement_yaws``; none
where a yaw spans the whole turn). A region says how those draws change:

* ``train``: the ranges as they are, the study's placements bit for bit;
* ``y-2cm``, ``y-4cm``: the shifted draw lies beyond its range, on either side, 2-3 cm / 4-5 cm
  from the range's nearer end (what the task places relative to it moves with it);
* ``yaw-10deg``: every bounded yaw lies 10-15 deg beyond its range, on either side;
* ``arms-3cm``, ``arms-6cm``: the objects as in training; each arm's shoulder and elbow joints
  turned from the home pose along a random direction until its end effector lies 3-4 cm /
  6-7 cm from its home position.

A region's ``distance`` is the least distance of its draws from the training region, in its
``unit``; every draw lies within ``band`` beyond it. Every draw comes from the scene's generator
(``env.rng``, seeded per episode), so a seed gives one placement. A region draws each moved
variable with one uniform, as training does, and the arms' directions after every object: a seed's
draws that a region does not move are those of the training region, so regions are paired by seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TRAIN = "train"
UNITS = {"cm": 0.01, "deg": np.pi / 180}  # in the simulator's metres and radians
ARM_JOINTS = 3  # shoulder pan, shoulder lift, elbow: they move the hand more than they turn it


@dataclass(frozen=True)
class Region:
    kind: str  # "train", or what moves: "y" (the shifted draw), "yaw" (the bounded yaws), "arms"
    distance: float = 0.0  # the least distance of a draw from the training region, in unit
    unit: str = ""
    band: float = 0.0  # every draw lies within distance + band

    @property
    def name(self) -> str:
        return TRAIN if self.kind == TRAIN else f"{self.kind}-{self.distance:g}{self.unit}"

    def moves(self, task, variable: str) -> bool:
        return (self.kind == "y" and variable == task.placement_shift) or (
            self.kind == "yaw" and variable in task.placement_yaws)

    def draw(self, task, variable: str) -> float:
        """One value of ``variable`` (a key of the task's ``placement``) from the task's generator."""
        low, high = task.placement[variable]
        if not self.moves(task, variable):
            return task.rng.uniform(low, high)
        u = 2 * task.rng.uniform(0.0, 1.0)  # one draw: its half picks the side, the rest how far
        beyond = (self.distance + self.band * (u % 1.0)) * UNITS[self.unit]
        return low - beyond if u < 1.0 else high + beyond

    def move_arms(self, task, arms=None) -> None:
        """Turn the first joints of each arm (``arms``: their indices, default every arm) until its end
        effector lies within the region's band of distances from where it was (the home pose after a
        reset; a bisection along one random direction)."""
        if self.kind != "arms":
            return
        qpos = task.sim.data.qpos
        for arm in range(len(task.robots)) if arms is None else arms:
            robot = task.robots[arm]
            joints = np.asarray(robot._ref_joint_pos_indexes[:ARM_JOINTS])
            home, start = qpos[joints].copy(), task.eef_pos(arm)
            direction = task.rng.normal(size=ARM_JOINTS)
            direction /= np.linalg.norm(direction)
            target = (self.distance + self.band * task.rng.uniform()) * UNITS[self.unit]
            low, high = 0.0, 1.0  # radians along the direction; 1 rad moves a hand tens of cm
            for _ in range(40):
                turn = (low + high) / 2
                qpos[joints] = home + turn * direction
                task.sim.forward()
                low, high = (turn, high) if np.linalg.norm(task.eef_pos(arm) - start) < target else (low, turn)
            qpos[joints] = home + high * direction  # the upper end: never short of the distance
            task.sim.forward()
            if np.linalg.norm(task.eef_pos(arm) - start) < target:  # the bisection's bracket did not hold
                raise RuntimeError(f"placements {self.name}: arm {arm}'s hand moves less than {target} m in 1 rad")


REGIONS = (
    Region(TRAIN),
    Region("y", 2.0, "cm", 1.0),
    Region("y", 4.0, "cm", 1.0),
    Region("yaw", 10.0, "deg", 5.0),
    Region("arms", 3.0, "cm", 1.0),
    Region("arms", 6.0, "cm", 1.0),
)


MID_TASK_HANDS = "arms-3cm"  # the offset of the free hands where an episode starts mid-task (hypotheses.md, R1)


def regions(task_cls) -> dict[str, Region]:
    """A task's regions by name, the training region first (a yaw region only where it has a bounded yaw)."""
    return {r.name: r for r in REGIONS if r.kind != "yaw" or task_cls.placement_yaws}


def region(task_cls, name: str) -> Region:
    known = regions(task_cls)
    if name not in known:
        raise ValueError(f"--placements: expected one of {', '.join(known)} ({task_cls.__name__}), got {name!r}")
    return known[name]
