"""OpenCap: the right arm holds a labelled bottle, the left arm unscrews its cap and lifts it off.

The thread, in MuJoCo terms. The cap is a free body. A massless-looking "thread" body is a child of
the bottle at the top of its neck, free to turn about the bottle's axis on a hinge joint with
Coulomb friction (``frictionloss``) and a range of half a turn. A weld equality constraint binds
the cap to the thread body. So, while the weld is active:

* turning the cap turns the hinge, against its friction; the reaction torque acts on the bottle,
  which turns or topples unless something holds it (the table's friction alone is weaker);
* lifting the cap lifts the whole bottle: it cannot come off.

When the hinge reaches the end of its range (``RELEASE_ANGLE``, half a turn, the cap "unscrewed")
the weld is deactivated for the rest of the episode and the cap is a free body that can be lifted
off. MuJoCo's flattened state does not hold equality activations, so the release is re-derived
from the hinge angle whenever a recorded state is restored (the hinge cannot turn back once the weld
is gone: nothing drives it).

robosuite's renderer hides collision geoms (group 0), so every object also has visual geoms (group 1).

The right hand holds the bottle's upper body, a little higher or lower in each demo, and the eyes
rest where it grasps (Johansson et al. 2001), so the gaze changes little between the bottle and its
cap: the paper's OpenCap difficulty (its Fig. 5: a threshold of 75 px misses most changes; Table I:
a fifth of its demos miss it at 50 px without refinement).

Sub-tasks (ground truth, as the paper found them): 0 the right arm reaches, grasps and holds the
bottle (ends when the hold is confirmed); 1 the left arm reaches the cap, grasps, unscrews and lifts
it (ends at success).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from .base import VISUAL, DualArmTask, yaw_quat
from .expert import Confirm, Move, Wait, gripper_frame

RELEASE_ANGLE = np.pi  # half a turn
RELEASE_SLACK = 0.05  # the joint limit is soft: the hinge settles just short of it
BOTTLE_RADIUS = 0.030
BOTTLE_HEIGHT = 0.18  # body; the neck adds 2.4 cm
NECK_TOP = 0.204
CAP_RADIUS = 0.016
CAP_HALF_HEIGHT = 0.012
CAP_OFFSET = 0.004  # cap centre above the neck top: it covers the neck by 8 mm
HOLD_HEIGHT = 0.15  # the right hand holds the bottle's upper body, below its shoulder ...
HOLD_BAND = 0.025  # ... this much higher or lower in each demo
THREAD_FRICTION = 0.08  # N m of thread friction torque
SUCCESS_LIFT = 0.05
MAX_TILT = np.deg2rad(15)
MAX_SHIFT = 0.05
# the training ranges of the reset's draws (envs.placements): the bottle's position on the table and yaw
PLACEMENT = {
    "bottle_x": (-0.12, -0.03),
    "bottle_y": (0.0, 0.06),  # further right, the left forearm meets the right upper arm
    "bottle_yaw": (-np.pi, np.pi),
}


class OpenCap(DualArmTask):
    """Dual-arm cap removal (see the module docstring for the thread model)."""

    subtasks = ("hold_bottle", "remove_cap")
    landmark_names = ("bottle", "cap")
    policy_object_keys = ("bottle_pos", "bottle_up", "cap_pos", "cap_turn", "robot0_to_hold", "robot1_to_cap")
    placement = PLACEMENT
    placement_shift = "bottle_y"  # the bottle's yaw spans the whole turn: no yaw region
    # goal space: observation key -> tolerance (max abs difference) for "reached"
    goal_tolerances = {
        "robot0_eef_pos": 0.03,
        "robot1_eef_pos": 0.03,
        "robot0_gripper_qpos": 0.01,
        "robot1_gripper_qpos": 0.01,
        "bottle_pos": 0.02,
        "cap_pos": 0.02,
    }

    def __init__(self, **kwargs):
        self._released = False
        self._bottle_start = np.zeros(3)
        self.hold_z = 0.0  # this demo's grasp height above the hold site (set by the plan)
        super().__init__(**kwargs)

    def _object_xml(self):
        r, h = BOTTLE_RADIUS, BOTTLE_HEIGHT
        bottle = f"""
        <body name="opencap_bottle" pos="0 0 0.8">
          <freejoint name="opencap_bottle_joint"/>
          <geom name="opencap_bottle_body" type="cylinder" size="{r} {h / 2}" pos="0 0 {h / 2}"
                mass="0.15" friction="0.6 0.005 0.0001" rgba="0.55 0.75 0.85 1" condim="4"/>
          <geom name="opencap_bottle_neck" type="cylinder" size="0.013 0.012" pos="0 0 {NECK_TOP - 0.012}"
                mass="0.01" rgba="0.55 0.75 0.85 1"/>
          <geom name="opencap_bottle_visual" type="cylinder" size="{r} {h / 2}" pos="0 0 {h / 2}" {VISUAL}
                rgba="0.55 0.75 0.85 1"/>
          <geom name="opencap_neck_visual" type="cylinder" size="0.013 0.012" pos="0 0 {NECK_TOP - 0.012}" {VISUAL}
                rgba="0.55 0.75 0.85 1"/>
          <geom name="opencap_bottle_label" type="box" size="0.004 0.022 0.035" pos="{r - 0.002} 0 0.09"
                contype="0" conaffinity="0" group="1" mass="0" rgba="0.9 0.15 0.1 1"/>
          <geom name="opencap_bottle_label_band" type="cylinder" size="{r + 0.0005} 0.006" pos="0 0 0.05"
                contype="0" conaffinity="0" group="1" mass="0" rgba="0.1 0.3 0.8 1"/>
          <site name="opencap_hold_site" pos="0 0 {HOLD_HEIGHT}" size="0.004" rgba="0 0 0 0"/>
          <body name="opencap_thread" pos="0 0 {NECK_TOP}">
            <joint name="opencap_thread_hinge" type="hinge" axis="0 0 1" limited="true"
                   range="0 {RELEASE_ANGLE}" frictionloss="{THREAD_FRICTION}" damping="0.005" armature="0.001"/>
            <inertial pos="0 0 0" mass="0.005" diaginertia="1e-6 1e-6 1e-6"/>
          </body>
        </body>"""
        cap = f"""
        <body name="opencap_cap" pos="0 0 {0.8 + NECK_TOP + CAP_OFFSET}">
          <freejoint name="opencap_cap_joint"/>
          <geom name="opencap_cap_geom" type="cylinder" size="{CAP_RADIUS} {CAP_HALF_HEIGHT}" mass="0.01"
                friction="1.5 0.02 0.001" condim="4" rgba="0.1 0.55 0.2 1"/>
          <geom name="opencap_cap_visual" type="cylinder" size="{CAP_RADIUS} {CAP_HALF_HEIGHT}" {VISUAL}
                rgba="0.1 0.55 0.2 1"/>
          <geom name="opencap_cap_mark" type="box" size="0.003 0.003 0.008" pos="{CAP_RADIUS} 0 0"
                contype="0" conaffinity="0" group="1" mass="0" rgba="1 1 1 1"/>
        </body>"""
        weld = (
            f'<weld name="opencap_cap_weld" body1="opencap_thread" body2="opencap_cap" '
            f'relpose="0 0 {CAP_OFFSET} 1 0 0 0" solref="0.005 1"/>'
        )
        exclude = '<exclude body1="opencap_bottle" body2="opencap_cap"/>'
        return {"worldbody": [bottle, cap], "equality": [weld], "contact": [exclude]}

    def _setup_references(self):
        super()._setup_references()
        model = self.sim.model
        self.bottle_id = self.body_id("opencap_bottle")
        self.cap_id = self.body_id("opencap_cap")
        self.thread_id = self.body_id("opencap_thread")
        self.hold_site = model.site_name2id("opencap_hold_site")
        self.hinge_qpos = model.get_joint_qpos_addr("opencap_thread_hinge")
        self.weld_id = model._model.equality("opencap_cap_weld").id
        self.bottle_geoms = ["opencap_bottle_body"]
        self.cap_geoms = ["opencap_cap_geom"]

    # ---------------------------------------------------------------- episode
    def place_objects(self):
        self.hold_z = 0.0
        x = self.draw("bottle_x")
        y = self.draw("bottle_y")
        yaw = self.draw("bottle_yaw")
        quat_wxyz = yaw_quat(yaw)
        bottle_pos = np.array([x, y, self.table_offset[2]])
        self.sim.data.set_joint_qpos("opencap_bottle_joint", np.concatenate([bottle_pos, quat_wxyz]))
        self.sim.data.qpos[self.hinge_qpos] = 0.0
        cap_pos = bottle_pos + np.array([0.0, 0.0, NECK_TOP + CAP_OFFSET])
        self.sim.data.set_joint_qpos("opencap_cap_joint", np.concatenate([cap_pos, quat_wxyz]))
        self._set_released(False)
        self.sim.forward()
        self._bottle_start = bottle_pos.copy()

    def _set_released(self, released: bool):
        self._released = released
        self.sim.data._data.eq_active[self.weld_id] = 0 if released else 1

    def _restore_derived_state(self):
        self._set_released(self.cap_turn >= RELEASE_ANGLE - RELEASE_SLACK)

    def start_episode(self):
        """Remember where the bottle started (success needs it); call after any reset."""
        self._bottle_start = self.bottle_pos.copy()

    def _post_action(self, action):
        if not self._released and self.cap_turn >= RELEASE_ANGLE - RELEASE_SLACK:
            self._set_released(True)
        return super()._post_action(action)

    # ---------------------------------------------------------------- state
    @property
    def bottle_pos(self) -> np.ndarray:
        return self.body_pos(self.bottle_id)

    @property
    def bottle_mat(self) -> np.ndarray:
        return self.body_mat(self.bottle_id)

    @property
    def cap_pos(self) -> np.ndarray:
        return self.body_pos(self.cap_id)

    @property
    def neck_pos(self) -> np.ndarray:
        return self.body_pos(self.thread_id)

    @property
    def cap_turn(self) -> float:
        return float(self.sim.data.qpos[self.hinge_qpos])

    @property
    def released(self) -> bool:
        return self._released

    def bottle_tilt(self) -> float:
        return float(np.arccos(np.clip(self.bottle_mat[2, 2], -1.0, 1.0)))

    def _object_sensors(self):
        return {
            "bottle_pos": lambda: self.bottle_pos,
            "bottle_quat": lambda: self.body_quat(self.bottle_id),
            "cap_pos": lambda: self.cap_pos,
            "cap_quat": lambda: self.body_quat(self.cap_id),
            "cap_turn": lambda: np.array([self.cap_turn / RELEASE_ANGLE]),
            "bottle_up": lambda: self.bottle_mat[:, 2],
            "robot0_to_hold": lambda: self.sim.data.site_xpos[self.hold_site] - self.eef_pos(0),
            "robot1_to_cap": lambda: self.cap_pos - self.eef_pos(1),
        }

    # ---------------------------------------------------------------- task signals
    def landmarks(self):
        return {
            "bottle": self.sim.data.site_xpos[self.hold_site] + np.array([0.0, 0.0, self.hold_z]),
            "cap": self.cap_pos,
        }

    def landmark_bodies(self):
        return {"bottle": self.bottle_id, "cap": self.cap_id}

    def glance_points(self):
        return {
            "label": self.bottle_pos + self.bottle_mat @ np.array([BOTTLE_RADIUS, 0.0, 0.09]),
            "table": self.table_offset + np.array([0.05, 0.15, 0.0]),
        }

    def bottle_held(self) -> bool:
        return self.is_grasping(0, self.bottle_geoms)

    def cap_grasped(self) -> bool:
        return self.is_grasping(1, self.cap_geoms)

    def grasp_geoms(self) -> list[str]:
        return self.bottle_geoms + self.cap_geoms

    def subtask_complete(self, k: int) -> bool:
        """Physical confirmation that sub-task ``k`` is done."""
        if k == 0:
            return self.bottle_held()
        return self._check_success()

    def _check_success(self):
        lifted = np.linalg.norm(self.cap_pos - self.neck_pos) >= SUCCESS_LIFT
        upright = self.bottle_tilt() < MAX_TILT
        in_place = np.linalg.norm(self.bottle_pos[:2] - self._bottle_start[:2]) < MAX_SHIFT
        return bool(self._released and lifted and upright and in_place)

    # ---------------------------------------------------------------- the expert's plan
    def expert_plan(self, rng: np.random.Generator, reach_delays: list[int]) -> list:
        """Waypoints of one demonstration, varied like a human operator's.

        ``reach_delays[k]`` is how long the hands wait before the first reach of sub-task ``k``:
        the operator's eyes go to the next landmark first.
        """
        down = gripper_frame(approach=[0, 0, -1], fingers=[0, 1, 0])
        side = gripper_frame(approach=[0, 1, 0], fingers=[1, 0, 0])  # the right hand comes from the right
        speed = rng.uniform(0.22, 0.36)
        hold_z = rng.uniform(-HOLD_BAND, HOLD_BAND)
        self.hold_z = hold_z  # the eyes go where the hand will grasp
        back = rng.uniform(0.09, 0.14)
        lateral = rng.uniform(-0.003, 0.003)
        cap_yaw = rng.uniform(-0.9, -0.4)  # leaves the wrist room for half a turn
        approach = rng.uniform(0.05, 0.09)
        twist = rng.uniform(0.28, 0.4)
        lift = rng.uniform(0.07, 0.1)

        def hold_point(env, dx=0.0):
            p = np.array(env.sim.data.site_xpos[env.hold_site])
            return p + np.array([lateral, -dx, hold_z]), side

        def above_cap(env, dz):
            yaw = Rotation.from_euler("z", cap_yaw).as_matrix()
            return env.cap_pos + np.array([0.0, 0.0, dz]), yaw @ down

        plan = [
            Wait(reach_delays[0]),
            Move(0, lambda env: hold_point(env, back), grip=-1,
                 speed=self.jitter(rng, speed), tol=0.015, pause=self.pause(rng)),
            Move(0, lambda env: hold_point(env), grip=-1, speed=self.jitter(rng, speed) * 0.6, pause=self.pause(rng)),
            Move(0, lambda env: hold_point(env), grip=1, pause=6),
            Confirm(lambda env: env.bottle_held(), steps=3),
            Wait(reach_delays[1]),
            Move(1, lambda env: above_cap(env, approach), grip=-1,
                 speed=self.jitter(rng, speed), tol=0.015, pause=self.pause(rng)),
            Move(1, lambda env: above_cap(env, -0.002), grip=-1,
                 speed=self.jitter(rng, speed) * 0.5, pause=self.pause(rng)),
            Move(1, lambda env: above_cap(env, -0.002), grip=1, pause=6),
            Wait(4),
        ]
        n_twists = int(np.ceil((RELEASE_ANGLE + 0.45) / twist))  # overshoot: the grasp and weld lag
        for i in range(1, n_twists + 1):
            angle = cap_yaw + i * twist

            def twisted(env, angle=angle):
                pos = env.eef_pos(1)
                return pos, Rotation.from_euler("z", angle).as_matrix() @ down

            plan.append(Move(1, twisted, grip=1, rot_tol=0.1, max_steps=12))
        plan += [
            Move(1, lambda env: (env.eef_pos(1) + np.array([0.0, 0.0, lift]), env.eef_mat(1)), grip=1,
                 speed=self.jitter(rng, speed) * 0.6, pause=self.pause(rng)),
            Confirm(lambda env: env.subtask_complete(1), steps=2),
            Wait(int(rng.integers(3, 8))),
        ]
        return plan
