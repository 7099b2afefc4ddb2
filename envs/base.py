"""The scene every gazegoal task shares: two UR5e arms, a table and a stereo head camera pair.

A task subclasses :class:`DualArmTask` and adds only what is its own: the objects (as raw MJCF,
so that joints and equality constraints between objects are possible), its landmarks, success and
sub-task signals. Everything else lives here:

* robots: two UR5e in robosuite's "parallel" configuration (robot 0 is the right arm at -y, robot 1
  the left arm at +y), default Robotiq grippers, OSC_POSE arms under the BASIC composite controller;
* stepping at 10 Hz (``control_freq=10``), the recording rate of the paper;
* ``head_left`` / ``head_right``: cameras 6.5 cm apart, above and behind the table between the arms,
  looking at the workspace like the teleoperator's head-mounted display;
* rendering: upright RGB images (robosuite renders OpenGL's bottom-up convention) at a small default
  size, with the costly effects (MSAA, shadows, reflections) switched off for software rendering;
* projection of world points into either camera, in float pixels of any frame size.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import robosuite.utils.transform_utils as T
from robosuite.controllers import load_composite_controller_config
from robosuite.environments.manipulation.two_arm_env import TwoArmEnv
from robosuite.models.arenas import TableArena
from robosuite.models.tasks import ManipulationTask
from robosuite.utils.observables import Observable

from gazegoal.constants import IMAGE_SIZE, NOMINAL_FRAME, check_image_size  # gaze is stored in pixels of NOMINAL_FRAME

from .control import DEFAULT_LOOP, ControlLoop, check_loop
from .placements import TRAIN, Region, region

CAMERAS = ("head_left", "head_right")
CONTROL_FREQ = 10
HEAD_POS = np.array([-0.85, 0.0, 1.55])
HEAD_TARGET = np.array([0.0, 0.0, 0.85])
HEAD_FOVY = 32.0
EYE_BASELINE = 0.065
# The UR5e's default Robotiq85 cannot grasp a 3 cm cap in robosuite 1.5.2: self-contacts between its
# finger links stop it at about 6 cm between the pads. The Panda parallel-jaw gripper closes fully
# and opens to 8 cm, enough for the bottle.
GRIPPER = "PandaGripper"
# per arm the action is 3 position deltas, 3 axis-angle deltas, 1 gripper; the arms in robot order
ARM_ACTION = 7
GRIPPER_DIMS = (ARM_ACTION - 1, 2 * ARM_ACTION - 1)
POSITION_DIMS = np.r_[0:3, ARM_ACTION:ARM_ACTION + 3]
# attributes of a geom drawn but not simulated (no contacts, no mass): a task's objects look finer
# than the plain shapes that collide
VISUAL = 'contype="0" conaffinity="0" group="1" mass="0"'


def look_at_xyaxes(pos: np.ndarray, target: np.ndarray) -> np.ndarray:
    """MuJoCo ``xyaxes`` of a camera at ``pos`` looking at ``target`` with the world's z up."""
    forward = (target - pos) / np.linalg.norm(target - pos)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    return np.concatenate([right, up])


def controller_config() -> dict:
    """BASIC composite controller, OSC_POSE arms taking deltas in the world frame.

    robosuite's default reference frame is the robot base, which for the UR5e mount is turned
    against the world; world-frame deltas let one plan serve both arms.
    """
    config = load_composite_controller_config(controller="BASIC")
    for part in config["body_parts"].values():
        if part.get("type") == "OSC_POSE":
            part["input_ref_frame"] = "world"
    return config


def fmt(values) -> str:
    """Numbers as an MJCF attribute value ("0.1 0 0.8")."""
    return " ".join(f"{v:.6g}" for v in np.ravel(values))


def yaw_quat(yaw: float) -> np.ndarray:
    """MuJoCo (w, x, y, z) quaternion of a turn about the vertical."""
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


class DualArmTask(TwoArmEnv):
    """Base class of the gazegoal tasks.

    Args:
        image_size: (width, height) of the rendered stereo images.
        render_images: create the offscreen renderer (needed for :meth:`render_stereo`).
        horizon: maximum number of 10 Hz control steps per episode.
        seed: seed of the environment's random generator (object placement).
        control_loop: what runs the physics substeps of a control step (:mod:`envs.control`):
            ``"lean"`` (bit-identical to robosuite's, several times faster), ``"fast"`` (compiled
            torques, equal to rounding) or ``"stock"`` (robosuite's own loop).
        placements: the region objects and arms start in (:mod:`envs.placements`); ``"train"``,
            the default, is the task's training ranges.
        use_object_obs: accepted for robomimic, which passes it to every robosuite task; only True.
        **kwargs: robosuite's own (``has_renderer``, ``use_camera_obs``, ...), as ``robosuite.make``
            and robomimic's ``EnvUtils.create_env_from_metadata`` pass them.
    """

    table_full_size = (0.8, 1.0, 0.05)
    table_offset = np.array([0.0, 0.0, 0.8])

    def __init__(
        self,
        image_size: tuple[int, int] = IMAGE_SIZE,
        render_images: bool = False,
        horizon: int = 600,
        seed: int | None = None,
        control_loop: str = DEFAULT_LOOP,
        placements: str = TRAIN,
        use_object_obs: bool = True,
        **kwargs,
    ):
        self.region = region(type(self), placements)  # before robosuite's first reset
        if use_object_obs is not True:  # robomimic's EnvRobosuite passes it, as for robosuite's own tasks
            raise ValueError(f"use_object_obs: expected True (a gazegoal task always observes its objects), "
                             f"got {use_object_obs!r}")
        self.control_loop = check_loop(control_loop)
        self._loop: ControlLoop | None = None
        self.image_size = check_image_size(*image_size)
        kwargs.setdefault("robots", ["UR5e", "UR5e"])
        kwargs.setdefault("env_configuration", "parallel")
        kwargs.setdefault("controller_configs", controller_config())
        kwargs.setdefault("gripper_types", GRIPPER)
        # robosuite draws joint noise from an unseeded generator; variation comes from the expert
        kwargs.setdefault("initialization_noise", None)
        # robosuite.make("OpenCap", ...) passes robosuite's usual keywords: they override these
        kwargs.setdefault("has_renderer", False)
        kwargs.setdefault("has_offscreen_renderer", render_images)
        kwargs.setdefault("use_camera_obs", False)
        kwargs.setdefault("camera_names", list(CAMERAS))  # robosuite's image observations, when asked for
        kwargs.setdefault("camera_widths", self.image_size[0])
        kwargs.setdefault("camera_heights", self.image_size[1])
        kwargs.setdefault("control_freq", CONTROL_FREQ)
        kwargs.setdefault("ignore_done", True)
        kwargs.setdefault("hard_reset", False)
        super().__init__(horizon=horizon, seed=seed, **kwargs)

    # ---------------------------------------------------------------- what a task provides
    def _object_xml(self) -> dict[str, list[str]]:
        """MJCF snippets of the task's objects keyed by section: worldbody, equality, contact, asset."""
        raise NotImplementedError

    def _object_sensors(self) -> dict:
        """Name -> callable returning the task's low-dimensional object state.

        Include each hand's offset to what it must reach: a cloned policy generalises over
        object placements far better from relative vectors than from absolute positions alone.
        """
        return {}

    policy_object_keys: tuple[str, ...] = ()  # the object sensors a policy sees
    placement: dict[str, tuple[float, float]] = {}  # the training ranges of the reset's draws (envs.placements)
    placement_shift = ""  # the draw a "y" region moves beyond its range
    placement_yaws: tuple[str, ...] = ()  # the bounded yaws a "yaw" region moves beyond their ranges
    operator = "literature"  # the name of the operator whose demos the task records (envs.oracle.PROFILES)

    def policy_keys(self) -> list[str]:
        """The observation a policy sees, robomimic's low-dim convention: both hands' pose, gripper
        and joint velocities (which way an arm is already moving: without them a cloned policy
        stalls where demos pause for different times), and the task's ``policy_object_keys``.
        Joint accelerations are left out (noise a policy cloned from tens of demos overfits to),
        and so are quaternions of symmetric objects, whose sign flips across demos for the same
        physical pose."""
        hands = [f"robot{arm}_{key}" for arm in range(2)
                 for key in ("eef_pos", "eef_quat", "gripper_qpos", "joint_vel")]
        return hands + list(self.policy_object_keys)

    def landmarks(self) -> dict[str, np.ndarray]:
        """The gaze landmarks' current 3D points, in the task's landmark order."""
        raise NotImplementedError

    def landmark_bodies(self) -> dict[str, int]:
        """The body each landmark lies on (what a fixation on it should hit in a render)."""
        raise NotImplementedError

    def glance_points(self) -> dict[str, np.ndarray]:
        """Other scene points an operator may glance at."""
        return {}

    def place_objects(self) -> None:
        """Put the objects where this episode's draws say (:meth:`draw`), the arms at home."""
        raise NotImplementedError

    def draw(self, variable: str) -> float:
        """This episode's value of ``variable``, a key of :attr:`placement`, in the task's region."""
        return self.region.draw(self, variable)

    def start_episode(self) -> None:
        """Called after every reset (or restored initial state): record what success compares to."""

    def reward(self, action=None):
        """Sparse: 1 on success, else 0."""
        return float(self._check_success())

    # ---------------------------------------------------------------- the expert's variation
    @staticmethod
    def jitter(rng: np.random.Generator, speed: float) -> float:
        """A human operator's speed, varied per reach around the demo's ``speed``."""
        return speed * rng.uniform(0.85, 1.15)

    @staticmethod
    def pause(rng: np.random.Generator) -> int:
        """An occasional hesitation: extra steps held at a waypoint, none half of the time."""
        return int(rng.integers(0, 4)) if rng.random() < 0.5 else 0

    # ---------------------------------------------------------------- stepping
    def step(self, action):
        """robosuite's ``step``, with the substeps run by this task's control loop.

        The first step of an episode settles what a restored state implies (derived state, the
        references success compares to): a caller that sets MuJoCo's state directly, as robomimic's
        ``reset_to`` does, then steps the same physics as one that calls :meth:`set_state`.
        """
        if self.timestep == 0:
            self._restore_derived_state()
            self.start_episode()
        if self.control_loop == "stock" or self.has_renderer:
            return super().step(action)
        if self.done:
            raise ValueError("executing action in terminated episode")
        if self._loop is None or self._loop.data is not self.sim.data._data:
            self._loop = ControlLoop(self, self.control_loop)  # a hard reset makes a new simulation
        self.timestep += 1
        self._loop.run(action)
        self.cur_time += self.control_timestep
        reward, done, info = self._post_action(action)
        return self._get_observations(), reward, done, info

    def _reset_internal(self):
        super()._reset_internal()  # the arms at home
        self.place_objects()
        self.region.move_arms(self)  # after every object's draws: those stay the training region's

    # ---------------------------------------------------------------- scene
    def _load_model(self):
        super()._load_model()
        for robot, offset in zip(self.robots, (-0.25, 0.25)):
            xpos = np.array(robot.robot_model.base_xpos_offset["table"](self.table_full_size[0]))
            robot.robot_model.set_base_xpos(xpos + np.array([0.0, offset, 0.0]))

        arena = TableArena(
            table_full_size=self.table_full_size,
            table_friction=(1.0, 5e-3, 1e-4),
            table_offset=self.table_offset,
        )
        arena.set_origin([0, 0, 0])
        for name, side in zip(CAMERAS, (1.0, -1.0)):
            pos = HEAD_POS + np.array([0.0, side * EYE_BASELINE / 2, 0.0])
            target = HEAD_TARGET + np.array([0.0, side * EYE_BASELINE / 2, 0.0])
            arena.worldbody.append(
                ET.Element(
                    "camera",
                    name=name,
                    mode="fixed",
                    pos=fmt(pos),
                    xyaxes=fmt(look_at_xyaxes(pos, target)),
                    fovy=f"{HEAD_FOVY}",
                )
            )

        self.model = ManipulationTask(
            mujoco_arena=arena,
            mujoco_robots=[robot.robot_model for robot in self.robots],
            mujoco_objects=[],
        )
        for section, snippets in self._object_xml().items():
            parent = getattr(self.model, section)
            for snippet in snippets:
                parent.append(ET.fromstring(snippet))
        self._cheap_rendering()

    def _cheap_rendering(self):
        """Software rendering is slow: no multisampling, shadows, reflections or skybox."""
        root = self.model.root
        visual = root.find("visual")
        if visual is None:
            visual = ET.SubElement(root, "visual")
        quality = visual.find("quality")
        if quality is None:
            quality = ET.SubElement(visual, "quality")
        quality.set("offsamples", "0")
        quality.set("shadowsize", "0")
        for material in self.model.asset.findall("material"):
            material.set("reflectance", "0")
        for texture in self.model.asset.findall("texture"):
            if texture.get("type") == "skybox":
                self.model.asset.remove(texture)

    def _setup_observables(self):
        observables = super()._setup_observables()
        for name, fn in self._object_sensors().items():
            def sensor(obs_cache, fn=fn):
                return np.asarray(fn(), dtype=np.float64)

            sensor.__modality__ = "object"
            observables[name] = Observable(name=name, sensor=sensor, sampling_rate=self.control_freq)
        return observables

    # ---------------------------------------------------------------- handy state
    def body_id(self, name: str) -> int:
        return self.sim.model.body_name2id(name)

    def body_pos(self, body_id: int) -> np.ndarray:
        return np.array(self.sim.data.body_xpos[body_id])

    def body_mat(self, body_id: int) -> np.ndarray:
        return np.array(self.sim.data.body_xmat[body_id]).reshape(3, 3)

    def body_quat(self, body_id: int) -> np.ndarray:
        """(x, y, z, w), robosuite's convention for observations."""
        return T.convert_quat(self.sim.data.body_xquat[body_id], to="xyzw")

    def eef_pos(self, arm: int) -> np.ndarray:
        return np.array(self.sim.data.site_xpos[self.robots[arm].eef_site_id["right"]])

    def eef_mat(self, arm: int) -> np.ndarray:
        robot = self.robots[arm]
        site = robot.eef_site_id["right"]
        return np.array(self.sim.data.site_xmat[site]).reshape(3, 3)

    def gripper(self, arm: int):
        return self.robots[arm].gripper["right"]

    def is_grasping(self, arm: int, geoms: list[str]) -> bool:
        return bool(self._check_grasp(gripper=self.gripper(arm), object_geoms=geoms))

    def grasp_geoms(self) -> list[str]:
        """The geoms of every object a hand may grasp."""
        raise NotImplementedError

    def free_arms(self) -> list[int]:
        """The arms whose grippers hold none of the task's objects."""
        return [arm for arm in range(len(self.robots)) if not self.is_grasping(arm, self.grasp_geoms())]

    def resume(self, state: np.ndarray, actions: np.ndarray, hands: Region | None = None) -> None:
        """Continue the episode just reset from its first state at a later state of it, reached by
        ``actions``, the free hands then moved by ``hands`` (an ``arms`` region's offset, from where
        they are). The references success compares to stay the first state's: the step counter says
        the episode is under way, so its next step does not take them again.

        What the flattened state omits is rebuilt: robosuite's gripper commands integrate the signs
        of the commands so far (``format_action``, replayed here), and its arm controllers compute a
        step's first torques from the state they cached, refreshed here from the resumed one. Only
        MuJoCo's solver warm start is not in a recorded state: given it, the demo's own actions from
        here give its states bit for bit; without it they follow them to about 1e-13, until a
        contact turns that into another trajectory (measured 2026-12-24: an OpenCap demo stays
        within 1e-9 to its success, a MoveFlask demo within 1e-10; a WrapCandy demo drifts apart
        after a contact a few steps in and still succeeds from each of its three sub-task starts)."""
        self.set_state(state)
        self.timestep = len(actions)
        for arm, dim in enumerate(GRIPPER_DIMS):
            gripper = self.gripper(arm)
            gripper.current_action = np.zeros(gripper.dof)
            for command in np.asarray(actions)[:, dim]:
                gripper.format_action(np.array([command]))
        if hands is not None:
            hands.move_arms(self, self.free_arms())
        for robot in self.robots:
            for controller in robot.composite_controller.part_controllers.values():
                controller.update(force=True)

    def get_state(self) -> np.ndarray:
        """MuJoCo's flattened state (time, qpos, qvel): what the recorder stores per step."""
        return np.array(self.sim.get_state().flatten())

    def set_state(self, state: np.ndarray) -> None:
        """Restore a recorded state, including whatever a task derives from it."""
        state = np.asarray(state, dtype=np.float64)
        size = len(self.sim.get_state().flatten())
        if state.shape != (size,) or not np.isfinite(state).all():
            raise ValueError(f"state: expected {size} finite values (a flattened MuJoCo state of this task), "
                             f"got shape {state.shape}" + ("" if np.isfinite(state).all() else " with non-finite values"))
        self.sim.set_state_from_flattened(state)
        self._restore_derived_state()
        self.sim.forward()

    def _restore_derived_state(self) -> None:
        """Hook for state that MuJoCo's flattened state omits (for example equality activations)."""

    def is_unstable(self) -> bool:
        data = self.sim.data
        return not (np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))) or np.abs(
            data.qvel
        ).max() > 1e3

    # ---------------------------------------------------------------- cameras
    def camera_pose(self, camera: str) -> tuple[np.ndarray, np.ndarray]:
        cam_id = self.sim.model.camera_name2id(camera)
        return (
            np.array(self.sim.data.cam_xpos[cam_id]),
            np.array(self.sim.data.cam_xmat[cam_id]).reshape(3, 3),
        )

    def project(self, points: np.ndarray, frame: tuple[int, int] = NOMINAL_FRAME) -> np.ndarray:
        """Project world points (..., 3) into both head cameras.

        Returns (..., 4) float pixels [lx, ly, rx, ry] of an upright ``frame`` = (width, height)
        image: x to the right, y down, (0, 0) the top-left corner of the top-left pixel.
        """
        width, height = frame
        points = np.asarray(points, dtype=np.float64)
        out = []
        for camera in CAMERAS:
            pos, mat = self.camera_pose(camera)
            fovy = np.deg2rad(self.sim.model.cam_fovy[self.sim.model.camera_name2id(camera)])
            focal = 0.5 * height / np.tan(fovy / 2)
            local = (points - pos) @ mat  # camera frame: x right, y up, looking along -z
            depth = -local[..., 2]
            out.append(width / 2 + focal * local[..., 0] / depth)
            out.append(height / 2 - focal * local[..., 1] / depth)
        return np.stack(out, axis=-1)

    def pixels_per_degree(self, frame: tuple[int, int] = NOMINAL_FRAME) -> float:
        fovy = self.sim.model.cam_fovy[self.sim.model.camera_name2id(CAMERAS[0])]
        return frame[1] / fovy

    def render_stereo(self, size: tuple[int, int] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Upright RGB images (H, W, 3) uint8 of the left and right head cameras."""
        if self.sim._render_context_offscreen is None:
            raise RuntimeError("this environment was made with render_images=False; it cannot render")
        width, height = size or self.image_size
        left, right = (
            np.ascontiguousarray(self.sim.render(camera_name=c, width=width, height=height)[::-1])
            for c in CAMERAS
        )
        return left, right

    def render_segmentation(self, camera: str, size: tuple[int, int] | None = None) -> np.ndarray:
        """Upright (H, W) map of geom ids seen by ``camera`` (-1 where nothing is hit)."""
        width, height = size or self.image_size
        seg = self.sim.render(camera_name=camera, width=width, height=height, segmentation=True)[::-1]
        return np.where(seg[..., 0] == mujoco.mjtObj.mjOBJ_GEOM, seg[..., 1], -1).astype(np.int64)
