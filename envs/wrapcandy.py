"""WrapCandy: the right arm sets a candy on a handkerchief, the left arm folds a corner over it.

The handkerchief is a jointed multi-panel sheet, not MuJoCo cloth. A 9 x 9 ``flexcomp`` grid in
this scene ran at 2.7 steps/s against OpenCap's 39 in the same process (mujoco 3.9, 2 cores):
at 300-450 steps a demo, a 100-seed expert benchmark would take hours. The sheet is a 22 cm
square, 2 mm thick, in three bodies:

* the base panel (a free body: the square with its top-left corner cut off), lying on a tablecloth;
* the flap, the cut-off corner: an isosceles right triangle hinged to the base along the fold line,
  perpendicular to the diagonal 9.9 cm from the corner, so that folded flat the corner lands
  4.2 cm past the centre: over the far side of a candy lying at the centre (and, resting on the
  1.4 cm candy, the flap still lies at about 160 deg);
* a small tab standing at the corner, hinged to the flap parallel to the fold line and held upright
  by a weak spring: the corner a hand pinches. The tab turns in its hinge as the flap turns over,
  so a hand that keeps pointing down can carry the corner along the fold's arc, as a pinch would.

Sub-tasks (ground truth): 0 grasp the candy and lift it; 1 place it at the handkerchief's centre
(ends when it lies there released); 2 grasp the corner (ends when the tab is held and the flap
starts to rise); 3 fold the corner over the candy (ends at success: flap folded, corner past the
candy's far side, candy still at the centre, corner released).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from .base import VISUAL, DualArmTask, fmt, yaw_quat
from .expert import Confirm, Move, Wait, gripper_frame

HALF = 0.11  # half the side of the square
THICKNESS = 0.002
FOLD = 0.099  # distance of the fold line from the corner, along the diagonal
TAB_INSET = 0.005  # the tab stands this far from the corner, towards the fold line
TAB_HALF = (0.004, 0.012, 0.012)  # thin along the diagonal (the fingers close across it), 2.4 cm tall
GRIP_HEIGHT = 0.014  # where the fingers pinch the tab, above the flap
CANDY_HALF = (0.013, 0.008, 0.007)
PLACE_TOLERANCE = 0.025
FOLDED = np.deg2rad(150)
U = np.array([1.0, 1.0, 0.0]) / np.sqrt(2)  # from the fold line towards the corner (sheet frame)
V = np.array([1.0, -1.0, 0.0]) / np.sqrt(2)  # along the fold line
# the training ranges of the reset's draws (envs.placements): the sheet's pose, the candy's beside it
PLACEMENT = {
    "sheet_yaw": (-0.3, 0.3),
    "sheet_x": (-0.13, -0.07),
    "sheet_y": (0.06, 0.09),
    # the candy lies this far right of the sheet's centre: clear of the sheet, and left of the right
    # upper arm, which hides the table's right edge from the right eye
    "candy_gap": (0.165, 0.185),
    "candy_x": (-0.05, 0.02),
    "candy_yaw": (-0.6, 0.6),
}


def _prism(points_xy: np.ndarray) -> str:
    """Vertices of a THICKNESS-thick prism under the polygon (its top face at z = 0)."""
    return fmt([(x, y, z) for z in (-THICKNESS, 0.0) for x, y in points_xy])


class WrapCandy(DualArmTask):
    """Place a candy on a handkerchief and fold the corner over it (see the module docstring)."""

    subtasks = ("grasp_candy", "place_candy", "grasp_corner", "fold_corner")
    landmark_names = ("candy", "centre", "corner", "fold")
    policy_object_keys = ("candy_pos", "candy_yaw", "sheet_pos", "sheet_yaw", "flap_angle", "tab_pos",
                          "robot0_to_candy", "candy_to_centre", "robot1_to_tab")
    placement = PLACEMENT
    placement_shift = "sheet_y"  # the candy keeps its gap to the sheet: both move
    placement_yaws = ("sheet_yaw", "candy_yaw")
    goal_tolerances = {
        "robot0_eef_pos": 0.03,
        "robot1_eef_pos": 0.03,
        "robot0_gripper_qpos": 0.01,
        "robot1_gripper_qpos": 0.01,
        "candy_pos": 0.02,
        "tab_pos": 0.03,
    }

    def __init__(self, **kwargs):
        self._sheet_start = np.zeros(3)
        super().__init__(**kwargs)

    def _object_xml(self):
        cut = HALF - FOLD * np.sqrt(2)  # where the fold line meets the two edges
        base = np.array([(-HALF, -HALF), (HALF, -HALF), (HALF, cut), (cut, HALF), (-HALF, HALF)])
        fold_point = np.array([HALF, HALF, 0.0]) - FOLD * U
        flap = np.array([FOLD * U[:2], FOLD * V[:2], -FOLD * V[:2]])
        tab_pos = (FOLD - TAB_INSET) * U
        yaw = np.arctan2(U[1], U[0])
        tab_quat = fmt(yaw_quat(yaw))
        assets = [
            f'<mesh name="wrapcandy_base_mesh" vertex="{_prism(base)}"/>',
            f'<mesh name="wrapcandy_flap_mesh" vertex="{_prism(flap)}"/>',
        ]
        cloth = 'rgba="0.95 0.85 0.3 1"'
        sheet = f"""
        <body name="wrapcandy_sheet" pos="0 0 {0.8 + THICKNESS}">
          <freejoint name="wrapcandy_sheet_joint"/>
          <geom name="wrapcandy_base" type="mesh" mesh="wrapcandy_base_mesh" mass="0.06" friction="1.5 0.005 0.0001"
                {cloth}/>
          <geom name="wrapcandy_base_visual" type="mesh" mesh="wrapcandy_base_mesh" {VISUAL} {cloth}/>
          <site name="wrapcandy_centre" pos="0 0 0" size="0.004" rgba="0 0 0 0"/>
          <body name="wrapcandy_flap" pos="{fmt(fold_point)}">
            <joint name="wrapcandy_fold" type="hinge" axis="{fmt(V)}" limited="true" range="0 3.0"
                   damping="0.002" frictionloss="0.001" armature="0.0005"/>
            <geom name="wrapcandy_flap" type="mesh" mesh="wrapcandy_flap_mesh" mass="0.015" friction="1.2 0.005 0.0001"
                  {cloth}/>
            <geom name="wrapcandy_flap_visual" type="mesh" mesh="wrapcandy_flap_mesh" {VISUAL} rgba="0.9 0.6 0.2 1"/>
            <site name="wrapcandy_corner" pos="{fmt(FOLD * U)}" size="0.004" rgba="0 0 0 0"/>
            <body name="wrapcandy_tab" pos="{fmt(tab_pos)}" quat="{tab_quat}">
              <joint name="wrapcandy_tab_hinge" type="hinge" axis="0 1 0" stiffness="0.004" damping="0.0005"
                     armature="0.0002"/>
              <geom name="wrapcandy_tab" type="box" size="{fmt(TAB_HALF)}" pos="0 0 {TAB_HALF[2]}" mass="0.003"
                    friction="1.5 0.01 0.001" condim="4" rgba="0.8 0.2 0.2 1"/>
              <geom name="wrapcandy_tab_visual" type="box" size="{fmt(TAB_HALF)}" pos="0 0 {TAB_HALF[2]}" {VISUAL}
                    rgba="0.8 0.2 0.2 1"/>
              <site name="wrapcandy_grip" pos="0 0 {GRIP_HEIGHT}" size="0.004" rgba="0 0 0 0"/>
            </body>
          </body>
        </body>"""
        candy = f"""
        <body name="wrapcandy_candy" pos="0 -0.2 {0.8 + CANDY_HALF[2]}">
          <freejoint name="wrapcandy_candy_joint"/>
          <geom name="wrapcandy_candy" type="box" size="{fmt(CANDY_HALF)}" mass="0.01" friction="1.5 0.01 0.001"
                condim="4" rgba="0.85 0.1 0.5 1"/>
          <geom name="wrapcandy_candy_visual" type="box" size="{fmt(CANDY_HALF)}" {VISUAL} rgba="0.85 0.1 0.5 1"/>
          <geom name="wrapcandy_candy_twist" type="box" size="0.004 0.009 0.009" pos="{CANDY_HALF[0] + 0.003} 0 0"
                {VISUAL} rgba="0.95 0.9 0.95 1"/>
        </body>"""
        tablecloth = (f'<geom name="wrapcandy_tablecloth" type="box" size="0.26 0.3 0.0005" pos="-0.03 -0.02 0.8003" '
                      f'{VISUAL} rgba="0.3 0.45 0.35 1"/>')
        excludes = ['<exclude body1="wrapcandy_sheet" body2="wrapcandy_tab"/>']
        return {"asset": assets, "worldbody": [tablecloth, sheet, candy], "contact": excludes}

    def _setup_references(self):
        super()._setup_references()
        model = self.sim.model
        self.sheet_id = self.body_id("wrapcandy_sheet")
        self.flap_id = self.body_id("wrapcandy_flap")
        self.tab_id = self.body_id("wrapcandy_tab")
        self.candy_id = self.body_id("wrapcandy_candy")
        self.centre_site = model.site_name2id("wrapcandy_centre")
        self.corner_site = model.site_name2id("wrapcandy_corner")
        self.grip_site = model.site_name2id("wrapcandy_grip")
        self.fold_qpos = model.get_joint_qpos_addr("wrapcandy_fold")
        self.tab_qpos = model.get_joint_qpos_addr("wrapcandy_tab_hinge")
        self.candy_geoms = ["wrapcandy_candy"]
        self.tab_geoms = ["wrapcandy_tab"]

    # ---------------------------------------------------------------- episode
    def place_objects(self):
        top = self.table_offset[2]
        sheet_yaw = self.draw("sheet_yaw")
        sheet = np.array([self.draw("sheet_x"), self.draw("sheet_y"), top + THICKNESS])
        self.sim.data.set_joint_qpos("wrapcandy_sheet_joint", np.concatenate([sheet, yaw_quat(sheet_yaw)]))
        self.sim.data.qpos[self.fold_qpos] = 0.0
        self.sim.data.qpos[self.tab_qpos] = 0.0
        candy_y = sheet[1] - self.draw("candy_gap")
        candy = np.array([self.draw("candy_x"), candy_y, top + CANDY_HALF[2]])
        candy_yaw = self.draw("candy_yaw")
        self.sim.data.set_joint_qpos("wrapcandy_candy_joint", np.concatenate([candy, yaw_quat(candy_yaw)]))
        self.sim.forward()
        self._sheet_start = sheet.copy()

    def start_episode(self):
        self._sheet_start = self.sheet_pos.copy()

    # ---------------------------------------------------------------- state
    @property
    def candy_pos(self) -> np.ndarray:
        return self.body_pos(self.candy_id)

    @property
    def candy_mat(self) -> np.ndarray:
        return self.body_mat(self.candy_id)

    @property
    def sheet_pos(self) -> np.ndarray:
        return self.body_pos(self.sheet_id)

    @property
    def sheet_mat(self) -> np.ndarray:
        return self.body_mat(self.sheet_id)

    @property
    def centre(self) -> np.ndarray:
        return np.array(self.sim.data.site_xpos[self.centre_site])

    @property
    def corner(self) -> np.ndarray:
        return np.array(self.sim.data.site_xpos[self.corner_site])

    @property
    def tab_grip(self) -> np.ndarray:
        return np.array(self.sim.data.site_xpos[self.grip_site])

    @property
    def flap_angle(self) -> float:
        return float(self.sim.data.qpos[self.fold_qpos])

    def _yaw(self, mat: np.ndarray) -> float:
        return float(np.arctan2(mat[1, 0], mat[0, 0]))

    def _object_sensors(self):
        return {
            "candy_pos": lambda: self.candy_pos,
            "candy_quat": lambda: self.body_quat(self.candy_id),
            # the candy is symmetric under a half turn: (cos 2yaw, sin 2yaw) is continuous where yaw is not
            "candy_yaw": lambda: np.array([np.cos(2 * self._yaw(self.candy_mat)), np.sin(2 * self._yaw(self.candy_mat))]),
            "sheet_pos": lambda: self.sheet_pos,
            "sheet_yaw": lambda: np.array([np.cos(self._yaw(self.sheet_mat)), np.sin(self._yaw(self.sheet_mat))]),
            "flap_angle": lambda: np.array([self.flap_angle]),
            "tab_pos": lambda: self.tab_grip,
            "corner_pos": lambda: self.corner,
            "robot0_to_candy": lambda: self.candy_pos - self.eef_pos(0),
            "candy_to_centre": lambda: self.centre - self.candy_pos,
            "robot1_to_tab": lambda: self.tab_grip - self.eef_pos(1),
        }

    # ---------------------------------------------------------------- task signals
    def fold_target(self) -> np.ndarray:
        """Where the folded corner comes to rest: its mirror image in the fold line."""
        return self.centre + self.sheet_mat @ (np.array([HALF, HALF, 0.0]) - 2 * FOLD * U)

    def landmarks(self):
        return {"candy": self.candy_pos, "centre": self.centre + np.array([0.0, 0.0, 0.005]),
                "corner": self.tab_grip, "fold": self.fold_target()}

    def landmark_bodies(self):
        return {"candy": self.candy_id, "centre": self.sheet_id, "corner": self.tab_id, "fold": self.sheet_id}

    def glance_points(self):
        return {"sheet_edge": self.centre + self.sheet_mat @ np.array([-HALF, 0.0, 0.0]),
                "table": self.table_offset + np.array([0.05, -0.05, 0.0])}

    def candy_held(self) -> bool:
        return self.is_grasping(0, self.candy_geoms)

    def tab_held(self) -> bool:
        return self.is_grasping(1, self.tab_geoms)

    def candy_placed(self) -> bool:
        offset = self.candy_pos - self.centre
        return bool(np.linalg.norm(offset[:2]) < PLACE_TOLERANCE and offset[2] < CANDY_HALF[2] + 0.004
                    and not self.candy_held())

    def grasp_geoms(self) -> list[str]:
        return self.candy_geoms + self.tab_geoms

    def subtask_complete(self, k: int) -> bool:
        if k == 0:
            return self.candy_held() and self.candy_pos[2] > self.table_offset[2] + 0.03
        if k == 1:
            return self.candy_placed()
        if k == 2:
            return self.tab_held() and self.flap_angle > 0.1
        return self._check_success()

    def _check_success(self):
        # the corner must have passed the candy's far side, seen from the corner's starting side
        towards_centre = -(self.sheet_mat @ U)
        past = np.dot(self.corner - self.candy_pos, towards_centre) > CANDY_HALF[0]
        return bool(self.flap_angle > FOLDED and past and self.candy_placed() and not self.tab_held())

    # ---------------------------------------------------------------- the expert's plan
    def expert_plan(self, rng: np.random.Generator, reach_delays: list[int]) -> list:
        """Pick and place the candy with the right hand, then pinch the corner with the left and
        carry it along the fold's arc, the hand pointing down throughout."""
        speed = rng.uniform(0.22, 0.34)
        above = rng.uniform(0.06, 0.09)
        grip_z = rng.uniform(-0.002, 0.002)
        place_dx, place_dy = rng.uniform(-0.004, 0.004, size=2)
        arc_end = np.deg2rad(rng.uniform(166, 172))
        arc_steps = int(rng.integers(7, 10))

        def down(yaw: float, fingers_along_x: bool = False) -> np.ndarray:
            fingers = [1, 0, 0] if fingers_along_x else [0, 1, 0]
            return Rotation.from_euler("z", yaw).as_matrix() @ gripper_frame([0, 0, -1], fingers)

        def candy_pose(env, dz):
            return env.candy_pos + np.array([0, 0, grip_z + dz]), down(env._yaw(env.candy_mat))

        def place_pose(env, dz):
            target = env.centre + env.sheet_mat @ np.array([place_dx, place_dy, 0.0])
            return target + np.array([0, 0, CANDY_HALF[2] + 0.003 + dz]), down(env._yaw(env.sheet_mat) - np.pi / 4)

        def tab_pose(env, dz):
            # fingers close across the tab: along the diagonal
            return env.tab_grip + np.array([0, 0, dz]), down(env._yaw(env.sheet_mat) + np.pi / 4, True)

        def arc_pose(theta):
            def pose(env):
                mat = env.sheet_mat
                hinge = env.centre + mat @ (np.array([HALF, HALF, 0.0]) - FOLD * U)
                radius = FOLD - TAB_INSET
                u, z = mat @ U, np.array([0.0, 0.0, 1.0])
                point = hinge + radius * (np.cos(theta) * u + np.sin(theta) * z) + GRIP_HEIGHT * z
                return point, down(env._yaw(mat) + np.pi / 4, True)
            return pose

        plan = [
            Wait(reach_delays[0]),
            Move(0, lambda env: candy_pose(env, above), grip=-1,
                 speed=self.jitter(rng, speed), tol=0.015, pause=self.pause(rng)),
            Move(0, lambda env: candy_pose(env, 0.0), grip=-1,
                 speed=self.jitter(rng, speed) * 0.5, tol=0.005, pause=self.pause(rng)),
            Move(0, lambda env: candy_pose(env, 0.0), grip=1, pause=12),  # the Panda closes 3 mm a step
            Move(0, lambda env: (env.eef_pos(0) + np.array([0, 0, above]), env.eef_mat(0)), grip=1,
                 speed=self.jitter(rng, speed)),
            Confirm(lambda env: env.subtask_complete(0), steps=2),
            Wait(reach_delays[1]),
            Move(0, lambda env: place_pose(env, above), grip=1,
                 speed=self.jitter(rng, speed) * 0.7, tol=0.006, pause=self.pause(rng)),
            Move(0, lambda env: place_pose(env, 0.0), grip=1,
                 speed=self.jitter(rng, speed) * 0.4, tol=0.004, pause=1),
            Move(0, lambda env: (env.eef_pos(0), env.eef_mat(0)), grip=-1, pause=5),
            Move(0, lambda env: (env.eef_pos(0) + np.array([0, 0, above]), env.eef_mat(0)), grip=-1,
                 speed=self.jitter(rng, speed)),
            Move(0, lambda env: (env.eef_pos(0) + np.array([-0.05, -0.15, 0.05]), env.eef_mat(0)), grip=-1,
                 speed=self.jitter(rng, speed), tol=0.02),
            Confirm(lambda env: env.subtask_complete(1), steps=2),
            Wait(reach_delays[2]),
            Move(1, lambda env: tab_pose(env, above), grip=-1,
                 speed=self.jitter(rng, speed), tol=0.012, pause=self.pause(rng)),
            Move(1, lambda env: tab_pose(env, 0.0), grip=-1,
                 speed=self.jitter(rng, speed) * 0.5, tol=0.004, pause=self.pause(rng)),
            Move(1, lambda env: tab_pose(env, 0.0), grip=1, pause=14),
            Move(1, arc_pose(np.deg2rad(12)), grip=1, speed=0.15, tol=0.006),
            Confirm(lambda env: env.subtask_complete(2), steps=2),
            Wait(reach_delays[3]),
        ]
        for theta in np.linspace(np.deg2rad(12), arc_end, arc_steps)[1:]:
            plan.append(Move(1, arc_pose(theta), grip=1,
                             speed=self.jitter(rng, speed) * 0.6, tol=0.015, max_steps=25, stall=4))
        plan += [
            Move(1, lambda env: (env.eef_pos(1), env.eef_mat(1)), grip=-1, pause=5),
            Move(1, lambda env: (env.eef_pos(1) + np.array([0, 0, 0.06]), env.eef_mat(1)), grip=-1,
                 speed=self.jitter(rng, speed), stall=4),
            Confirm(lambda env: env._check_success(), steps=2),
            Wait(int(rng.integers(3, 8))),
        ]
        return plan
