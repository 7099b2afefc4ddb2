"""MoveFlask: the right arm lifts a flask out of one slot of a small rack and sets it into another.

The rack is a 13.5 cm x 7 cm plate with three square slots in a row (4.5 cm apart) walled 2 cm
high; it stands free on the table (a heavy free body, so that its pose is part of the recorded
simulator state and replays from states). The flask (a 3 cm cylinder with a neck) starts in a
random slot and must go to a different, random one: the target slot is part of the observation
(``target_pos``).

The difficulty the paper reports is kept on purpose: the motions are a few centimetres, so gaze
moves little between the flask and the target slot. The demos came from another operator
(``PROFILES["second"]`` in :mod:`envs.oracle`), who also, about once in a hundred demos, looks at the destination before
grasping: the paper's one failed segmentation.

Sub-tasks (ground truth): 0 grasp the flask and lift it (ends when the lift is confirmed); 1 move
it over the target slot, lower it in and let go (ends at success: upright, in the target slot,
released).
"""

from __future__ import annotations

import numpy as np
import robosuite.utils.transform_utils as T

from .base import VISUAL, DualArmTask, fmt, yaw_quat
from .expert import Confirm, Move, Wait, gripper_frame

SLOTS = 3
SLOT_PITCH = 0.045
RACK_HALF = (0.035, SLOTS * SLOT_PITCH / 2, 0.005)  # plate half-sizes
WALL_HALF_HEIGHT = 0.01
WALL_HALF_THICKNESS = 0.002
FLASK_RADIUS = 0.015
FLASK_HEIGHT = 0.10  # body; the neck adds 3 cm
NECK_RADIUS = 0.007
GRASP_HEIGHT = 0.06  # above the flask's bottom
LIFT = 0.05  # the flask's bottom clears the walls by 3 cm
SUCCESS_XY = 0.012
MAX_TILT = np.deg2rad(15)
# the training ranges of the reset's draws (envs.placements): the rack's position and yaw, the flask's yaw
PLACEMENT = {
    "rack_x": (-0.1, -0.04),
    "rack_y": (-0.03, 0.02),
    "rack_yaw": (-0.15, 0.15),
    "flask_yaw": (-np.pi, np.pi),
}


class MoveFlask(DualArmTask):
    """Single-arm pick and place between the slots of a rack (see the module docstring)."""

    subtasks = ("pick_flask", "place_flask")
    landmark_names = ("flask", "target")
    operator = "second"
    policy_object_keys = ("flask_pos", "flask_up", "rack_pos", "target_pos", "robot0_to_flask", "flask_to_target")
    placement = PLACEMENT
    placement_shift = "rack_y"  # the flask stands in the rack: it moves with it
    placement_yaws = ("rack_yaw",)
    goal_tolerances = {
        "robot0_eef_pos": 0.02,
        "robot1_eef_pos": 0.03,
        "robot0_gripper_qpos": 0.01,
        "robot1_gripper_qpos": 0.01,
        "flask_pos": 0.015,
    }

    def __init__(self, **kwargs):
        self.start_slot, self.target_slot = 0, 1
        super().__init__(**kwargs)

    def _object_xml(self):
        px, py, pz = RACK_HALF
        top = 2 * pz
        geoms = [f'<geom name="moveflask_plate" type="box" size="{fmt(RACK_HALF)}" pos="0 0 {pz}" '
                 f'rgba="0.45 0.3 0.2 1" friction="1 0.005 0.0001"/>']
        walls = [((0, y), (px, WALL_HALF_THICKNESS)) for y in np.linspace(-py, py, SLOTS + 1)]
        walls += [((x, 0), (WALL_HALF_THICKNESS, py)) for x in (-px, px)]
        for i, ((x, y), (hx, hy)) in enumerate(walls):
            geoms.append(f'<geom name="moveflask_wall{i}" type="box" size="{hx} {hy} {WALL_HALF_HEIGHT}" '
                         f'pos="{x} {y} {top + WALL_HALF_HEIGHT}" rgba="0.5 0.35 0.22 1"/>')
        visuals = [g.replace("<geom ", f"<geom {VISUAL} ").replace('name="moveflask_', 'name="moveflask_vis_')
                   for g in geoms]
        sites = [f'<site name="moveflask_slot{k}" pos="0 {(k - (SLOTS - 1) / 2) * SLOT_PITCH} {top}" size="0.004" '
                 f'rgba="0 0 0 0"/>' for k in range(SLOTS)]
        rack = f"""
        <body name="moveflask_rack" pos="0 0 0.8">
          <freejoint name="moveflask_rack_joint"/>
          <inertial pos="0 0 0.005" mass="3" diaginertia="0.005 0.002 0.006"/>
          {''.join(geoms + visuals + sites)}
        </body>"""
        r, h = FLASK_RADIUS, FLASK_HEIGHT
        flask = f"""
        <body name="moveflask_flask" pos="0 0 1.0">
          <freejoint name="moveflask_flask_joint"/>
          <geom name="moveflask_flask_body" type="cylinder" size="{r} {h / 2}" pos="0 0 {h / 2}" mass="0.08"
                friction="1.0 0.005 0.0001" condim="4" rgba="0.85 0.85 0.9 1"/>
          <geom name="moveflask_flask_neck" type="cylinder" size="{NECK_RADIUS} 0.015" pos="0 0 {h + 0.015}"
                mass="0.005" rgba="0.85 0.85 0.9 1"/>
          <geom name="moveflask_flask_visual" type="cylinder" size="{r} {h / 2}" pos="0 0 {h / 2}" {VISUAL}
                rgba="0.85 0.85 0.9 1"/>
          <geom name="moveflask_neck_visual" type="cylinder" size="{NECK_RADIUS} 0.015" pos="0 0 {h + 0.015}"
                {VISUAL} rgba="0.85 0.85 0.9 1"/>
          <geom name="moveflask_liquid" type="cylinder" size="{r + 0.0005} 0.025" pos="0 0 0.03" {VISUAL}
                rgba="0.2 0.6 0.9 1"/>
          <site name="moveflask_grasp_site" pos="0 0 {GRASP_HEIGHT}" size="0.004" rgba="0 0 0 0"/>
        </body>"""
        return {"worldbody": [rack, flask]}

    def _setup_references(self):
        super()._setup_references()
        model = self.sim.model
        self.rack_id = self.body_id("moveflask_rack")
        self.flask_id = self.body_id("moveflask_flask")
        self.grasp_site = model.site_name2id("moveflask_grasp_site")
        self.slot_sites = [model.site_name2id(f"moveflask_slot{k}") for k in range(SLOTS)]
        self.flask_geoms = ["moveflask_flask_body"]

    # ---------------------------------------------------------------- episode
    def place_objects(self):
        x = self.draw("rack_x")
        y = self.draw("rack_y")
        yaw = self.draw("rack_yaw")
        rack_quat = yaw_quat(yaw)
        rack_pos = np.array([x, y, self.table_offset[2]])
        self.sim.data.set_joint_qpos("moveflask_rack_joint", np.concatenate([rack_pos, rack_quat]))
        self.start_slot = int(self.rng.integers(SLOTS))
        self.target_slot = int((self.start_slot + self.rng.integers(1, SLOTS)) % SLOTS)
        offset = np.array([0.0, (self.start_slot - (SLOTS - 1) / 2) * SLOT_PITCH, 2 * RACK_HALF[2] + 0.001])
        flask_yaw = self.draw("flask_yaw")
        flask_quat = yaw_quat(flask_yaw)
        flask_pos = rack_pos + T.quat2mat(T.convert_quat(rack_quat, to="xyzw")) @ offset
        self.sim.data.set_joint_qpos("moveflask_flask_joint", np.concatenate([flask_pos, flask_quat]))
        self.sim.forward()

    def get_state(self) -> np.ndarray:
        """MuJoCo's flattened state plus the target slot (the task's one non-physical variable)."""
        return np.append(super().get_state(), float(self.target_slot))

    def set_state(self, state: np.ndarray) -> None:
        state = np.asarray(state, dtype=np.float64)
        self.target_slot = int(round(state[-1]))
        super().set_state(state[:-1])

    # ---------------------------------------------------------------- state
    @property
    def flask_pos(self) -> np.ndarray:
        return self.body_pos(self.flask_id)

    @property
    def flask_mat(self) -> np.ndarray:
        return self.body_mat(self.flask_id)

    def slot_pos(self, k: int) -> np.ndarray:
        return np.array(self.sim.data.site_xpos[self.slot_sites[k]])

    @property
    def target_pos(self) -> np.ndarray:
        return self.slot_pos(self.target_slot)

    def flask_tilt(self) -> float:
        return float(np.arccos(np.clip(self.flask_mat[2, 2], -1.0, 1.0)))

    def _object_sensors(self):
        return {
            "flask_pos": lambda: self.flask_pos,
            "flask_quat": lambda: self.body_quat(self.flask_id),
            "flask_up": lambda: self.flask_mat[:, 2],
            "rack_pos": lambda: self.body_pos(self.rack_id),
            "target_pos": lambda: self.target_pos,
            "robot0_to_flask": lambda: self.sim.data.site_xpos[self.grasp_site] - self.eef_pos(0),
            "flask_to_target": lambda: self.target_pos - self.flask_pos,
        }

    # ---------------------------------------------------------------- task signals
    def landmarks(self):
        return {
            "flask": np.array(self.sim.data.site_xpos[self.grasp_site]),
            "target": self.target_pos + np.array([0.0, 0.0, 0.02]),
        }

    def landmark_bodies(self):
        return {"flask": self.flask_id, "target": self.rack_id}

    def glance_points(self):
        others = [k for k in range(SLOTS) if k not in (self.start_slot, self.target_slot)]
        points = {f"slot{k}": self.slot_pos(k) for k in others}
        points["rack"] = self.body_pos(self.rack_id) + np.array([RACK_HALF[0], 0.0, 0.0])
        return points

    def flask_held(self) -> bool:
        return self.is_grasping(0, self.flask_geoms)

    def flask_lifted(self) -> bool:
        return self.flask_held() and self.flask_pos[2] - self.table_offset[2] > 2 * RACK_HALF[2] + 0.03

    def grasp_geoms(self) -> list[str]:
        return list(self.flask_geoms)

    def subtask_complete(self, k: int) -> bool:
        return self.flask_lifted() if k == 0 else self._check_success()

    def _check_success(self):
        offset = self.flask_pos - self.target_pos
        seated = np.linalg.norm(offset[:2]) < SUCCESS_XY and abs(offset[2]) < 0.01
        return bool(seated and self.flask_tilt() < MAX_TILT and not self.flask_held())

    # ---------------------------------------------------------------- the expert's plan
    def expert_plan(self, rng: np.random.Generator, reach_delays: list[int]) -> list:
        """Side grasp from the right, lift, carry over the target slot, lower, let go, back off."""
        side = gripper_frame(approach=[0, 1, 0], fingers=[1, 0, 0])
        speed = rng.uniform(0.18, 0.3)
        back = rng.uniform(0.08, 0.12)
        hold_z = rng.uniform(-0.008, 0.008)
        lift = LIFT + rng.uniform(0.0, 0.02)

        def grasp_point(env, dy=0.0, dz=0.0):
            return env.sim.data.site_xpos[env.grasp_site] + np.array([0.0, -dy, hold_z + dz]), side

        def over_target(env, dz):
            # the hand holds the flask GRASP_HEIGHT + hold_z above its bottom
            return env.target_pos + np.array([0.0, 0.0, GRASP_HEIGHT + hold_z + 0.002 + dz]), side

        return [
            Wait(reach_delays[0]),
            Move(0, lambda env: grasp_point(env, back), grip=-1,
                 speed=self.jitter(rng, speed), tol=0.015, pause=self.pause(rng)),
            Move(0, lambda env: grasp_point(env), grip=-1,
                 speed=self.jitter(rng, speed) * 0.6, tol=0.005, pause=self.pause(rng)),
            Move(0, lambda env: grasp_point(env), grip=1, pause=6),
            Move(0, lambda env: (env.eef_pos(0) + np.array([0.0, 0.0, lift]), side), grip=1,
                 speed=self.jitter(rng, speed) * 0.6),
            Confirm(lambda env: env.flask_lifted(), steps=2),
            Wait(reach_delays[1]),
            Move(0, lambda env: over_target(env, lift), grip=1,
                 speed=self.jitter(rng, speed) * 0.6, tol=0.004, pause=self.pause(rng)),
            Move(0, lambda env: over_target(env, 0.0), grip=1,
                 speed=self.jitter(rng, speed) * 0.4, tol=0.006, pause=2),
            Move(0, lambda env: (env.eef_pos(0), side), grip=-1, pause=6),
            Move(0, lambda env: (env.eef_pos(0) + np.array([0.0, -back, 0.02]), side), grip=-1,
                 speed=self.jitter(rng, speed)),
            Confirm(lambda env: env._check_success(), steps=2),
            Wait(int(rng.integers(3, 8))),
        ]
