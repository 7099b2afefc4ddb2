"""The control loop that runs between two policy steps: 50 physics substeps of 2 ms at 10 Hz.

robosuite's stock loop (``RobotEnv.step``) recomputes each arm's operational-space (OSC) torques
through several layers of Python objects at every substep, and walks every observable there too;
on two cores that costs about ten times the physics it drives. The loops here replace it:

* ``"lean"`` (the default) computes the very numbers robosuite computes, with the same functions
  on the same arrays, so the same commands give bit-identical MuJoCo states and observations. What
  it drops is work whose result cannot change within a control step or that nobody reads: the
  gripper commands (a function of the action alone), the arms' base poses (welded to the world),
  name lookups and the per-call copies of robosuite's bindings, and the observables' per-substep
  bookkeeping, which is replayed on one clock and hands over to robosuite only at the substeps
  where robosuite would sample (see :class:`ObservableClock`).
* ``"fast"`` computes both arms' torques in one compiled kernel (numba, which robosuite depends
  on): the same operational-space law with exact inverses where robosuite takes pseudo-inverses.
  Its torques equal robosuite's to rounding, not bit for bit, so trajectories drift apart as
  chaotic contact dynamics amplify the last digits.
* ``"stock"``: robosuite's own loop, the reference the other two are tested against.

Both leaner loops run the first substep of a control step through robosuite's own controllers
(where the action becomes their goals), and refuse controller configurations other than the one
gazegoal's tasks use.
"""

from __future__ import annotations

import mujoco
import numba
import numpy as np
from robosuite.controllers.parts.arm.osc import OperationalSpaceController
from robosuite.utils.control_utils import nullspace_torques, opspace_matrices, orientation_error

from gazegoal.constants import DEFAULT_LOOP, EXACT_LOOPS, LOOPS  # noqa: F401


def check_loop(name: str) -> str:
    if name not in LOOPS:
        raise ValueError(f"control_loop: expected one of {', '.join(LOOPS)}, got {name!r}")
    return name


def actuators(robot, part: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A robot part's actuator indices and control range (what robosuite clips commands to)."""
    index = np.asarray(robot._ref_actuators_indexes_dict[part])
    ctrlrange = robot.sim.model.actuator_ctrlrange
    return index, ctrlrange[index, 0], ctrlrange[index, 1]


class ArmController:
    """One arm's OSC_POSE controller, read once: indices, gains and actuator limits.

    Only the configuration gazegoal uses is supported (fixed impedance, delta inputs in the world
    frame, no interpolation, position and orientation uncoupled); anything else is refused, so the
    lean loop can never silently compute another controller's torques.
    """

    def __init__(self, robot, arm: str):
        controller = robot.part_controllers[arm]
        if not isinstance(controller, OperationalSpaceController):
            raise ValueError(f"the lean control loop drives OSC arms, got {type(controller).__name__}")
        config = (controller.impedance_mode, controller.input_ref_frame, controller.uncoupling,
                  controller.interpolator_pos, controller.interpolator_ori, controller.use_ori)
        if config != ("fixed", "world", True, None, None, True):
            raise ValueError("the lean control loop supports OSC_POSE with fixed impedance, world-frame "
                             f"inputs, no interpolation and uncoupled position/orientation; got {config}")
        model = robot.sim.model
        self.controller = controller
        self.qpos_index = np.asarray(controller.qpos_index)
        self.qvel_index = np.asarray(controller.qvel_index)
        # robosuite's arm mass matrix is a column gather of a row gather, which numpy returns in
        # Fortran order; numba compiles (and may round) per memory layout, so the lean loop builds
        # the same Fortran-ordered block: the transpose of a C-ordered take of the transposed block
        nv = model.nv
        self.mass_take = self.qvel_index[None, :] * nv + self.qvel_index[:, None]
        self.site = model.site_name2id(controller.ref_name)
        self.base_site = model.site_name2id(f"{controller.naming_prefix}{controller.part_name}_center")
        self.actuators, self.low, self.high = actuators(robot, arm)
        self.kp_pos, self.kp_ori = np.array(controller.kp[0:3]), np.array(controller.kp[3:6])
        self.kd_pos, self.kd_ori = controller.kd[0:3], controller.kd[3:6]
        # robosuite subtracts the velocity of the arm's base site; welded to the world, it is zero
        if model.body_weldid[model.site_bodyid[self.base_site]] != 0:
            raise ValueError("the lean control loop needs arms on fixed bases")
        self.base_vel = np.zeros(3)


class ObservableClock:
    """robosuite's observable sampling, replayed on one clock.

    robosuite advances every observable's timer at every substep and samples an observable at the
    first substep of each of its periods. When all enabled observables share one period, no delay
    and one timer (true of gazegoal's tasks, checked at every control step), one scalar replays the
    same float additions; robosuite's own update runs only at substeps where something happens,
    with the timers set to what robosuite's would hold. Otherwise the clock is not ``exact`` and
    the loop updates observables at every substep as robosuite does.
    """

    def __init__(self, env):
        self.env = env
        self.dt = env.model_timestep
        self.observables = [o for o in env._observables.values() if o._enabled]
        self.exact = False
        if self.observables:
            first = self.observables[0]
            self.period = first._sampling_timestep
            self.time, self.sampled = first._time_since_last_sample, first._sampled
            self.exact = all(
                (o._sampling_timestep, o._current_delay, o._time_since_last_sample, o._sampled)
                == (self.period, 0, self.time, self.sampled)
                for o in self.observables
            )

    def substep(self) -> None:
        """Advance one substep; run robosuite's update if it would sample or roll a period now."""
        after = self.time + self.dt
        if (not self.sampled and self.period >= after) or after >= self.period:
            self._write()
            self.env._update_observables()
            first = self.observables[0]
            self.time, self.sampled = first._time_since_last_sample, first._sampled
        else:
            self.time = after

    def _write(self) -> None:
        for o in self.observables:
            o._time_since_last_sample, o._sampled = self.time, self.sampled

    def close(self) -> None:
        """Hand the replayed clock back to the observables at the end of a control step."""
        self._write()


class GripperController:
    """One gripper's controller: its command depends on the action alone, so it is set once."""

    def __init__(self, robot, arm: str):
        name = robot.get_gripper_name(arm)
        self.controller = robot.composite_controller.part_controllers[name]
        self.actuators, self.low, self.high = actuators(robot, name)


class ControlLoop:
    """Runs one control step's substeps for a :class:`~envs.base.DualArmTask`."""

    def __init__(self, env, mode: str = DEFAULT_LOOP):
        self.env, self.mode = env, check_loop(mode)
        self.model, self.data = env.sim.model._model, env.sim.data._data
        self.robots = env.robots
        self.action_dim = env.action_dim
        nv = self.model.nv
        self.mass = np.ndarray(shape=(nv, nv), dtype=np.float64, order="C")
        self.jacp, self.jacr = np.zeros((3, nv)), np.zeros((3, nv))
        self.substeps = int(env.control_timestep / env.model_timestep)
        self._bind()

    def _bind(self) -> None:
        """Read the robots' controllers; robosuite builds new ones at every reset."""
        robots = self.robots
        self.arms = [ArmController(robot, arm) for robot in robots for arm in robot.arms]
        self.grippers = [GripperController(robot, arm) for robot in robots for arm in robot.arms
                         if robot.has_gripper[arm]]
        self.kernel = FastOSC(self.arms, self.model.nv) if self.mode == "fast" else None
        self._bound = [robot.composite_controller for robot in robots]

    def run(self, action: np.ndarray) -> None:
        """The substeps of one control step; ``action`` is the policy's command for all robots."""
        action = np.asarray(action)
        if action.shape != (self.action_dim,):
            raise ValueError(f"action: expected shape ({self.action_dim},), got {action.shape}")
        env, model, data = self.env, self.model, self.data
        if any(robot.composite_controller is not bound for robot, bound in zip(self.robots, self._bound)):
            self._bind()
        clock = ObservableClock(env)
        for i in range(self.substeps):
            mujoco.mj_step1(model, data)
            if i == 0:
                self._policy_substep(action)
            elif self.kernel is not None:
                self.kernel.apply(model, data, self.mass)
            else:
                self._lean_torques()
            mujoco.mj_step2(model, data)
            if clock.exact:
                clock.substep()
            else:
                env._update_observables()
        if clock.exact:
            clock.close()

    def _policy_substep(self, action: np.ndarray) -> None:
        """The first substep, through robosuite's own controllers: the action becomes their goals,
        and the torques come from the state they cached while setting them (robosuite refreshes
        that cache only after a substep it controlled, so after a reset or a restored state the
        first torques of an episode are computed from where the robot was at the reset; copying
        this keeps rollouts identical). robosuite's per-robot histories of actions, torques and
        end-effector poses, which no observable or controller reads, are not kept."""
        data, start = self.data, 0
        for robot in self.robots:
            robot.composite_controller.set_goal(action[start : start + robot.action_dim])
            start += robot.action_dim
        for arm in self.arms:
            data.ctrl[arm.actuators] = np.clip(arm.controller.run_controller(), arm.low, arm.high)
        for gripper in self.grippers:
            data.ctrl[gripper.actuators] = np.clip(gripper.controller.run_controller(), gripper.low, gripper.high)
        if self.kernel is not None:
            self.kernel.set_goals(self.arms)

    def _lean_torques(self) -> None:
        """robosuite's OSC.run_controller and FixedBaseRobot.control, term for term."""
        model, data = self.model, self.data
        mujoco.mj_fullM(model, self.mass, data.qM)
        qvel, jacp, jacr = data.qvel, self.jacp, self.jacr
        for arm in self.arms:
            c = arm.controller
            joint_pos = data.qpos.take(arm.qpos_index)
            joint_vel = qvel.take(arm.qvel_index)
            mass_matrix = self.mass.take(arm.mass_take).T
            mujoco.mj_jacSite(model, data, jacp, jacr, arm.site)
            J_pos = jacp.take(arm.qvel_index, axis=1)  # robosuite copies these into C arrays too
            J_ori = jacr.take(arm.qvel_index, axis=1)
            J_full = np.concatenate([J_pos, J_ori])
            ref_ori_mat = data.site_xmat[arm.site].reshape([3, 3])

            ori_error = orientation_error(c.goal_ori, ref_ori_mat)
            position_error = c.goal_pos - data.site_xpos[arm.site]
            desired_force = position_error * arm.kp_pos + -(np.dot(jacp, qvel) - arm.base_vel) * arm.kd_pos
            desired_torque = ori_error * arm.kp_ori + -(np.dot(jacr, qvel) - arm.base_vel) * arm.kd_ori

            _, lambda_pos, lambda_ori, nullspace_matrix = opspace_matrices(mass_matrix, J_full, J_pos, J_ori)
            wrench = np.concatenate([np.dot(lambda_pos, desired_force), np.dot(lambda_ori, desired_torque)])
            torques = np.dot(J_full.T, wrench) + data.qfrc_bias.take(arm.qvel_index)
            torques += nullspace_torques(mass_matrix, nullspace_matrix, c.initial_joint, joint_pos, joint_vel)
            data.ctrl[arm.actuators] = np.minimum(np.maximum(torques, arm.low), arm.high)  # np.clip's values


JOINT_KP = 10.0  # robosuite's nullspace_torques default: the posture the redundant joints hold


@numba.njit(cache=True)
def _osc_kernel(mass, jacs, qpos, qvel, bias, site_xpos, site_xmat, sites, qpos_index, qvel_index,
                goal_pos, goal_ori, kp, kd, initial, low, high, out):
    """Both arms' OSC_POSE torques (robosuite's law, uncoupled, with nullspace posture control)."""
    joint_kv = np.sqrt(JOINT_KP) * 2
    for a in range(len(sites)):
        q, s = qvel_index[a], sites[a]
        n = len(q)
        M = np.empty((n, n))
        J = np.empty((6, n))
        for i in range(n):
            for j in range(n):
                M[i, j] = mass[q[i], q[j]]
            for r in range(6):
                J[r, i] = jacs[a, r, q[i]]
        Minv = np.linalg.inv(M)
        vel = jacs[a] @ qvel
        cur = site_xmat[s].reshape((3, 3))
        des = goal_ori[a]
        err = np.zeros(3)
        for c in range(3):
            err += np.cross(cur[:, c], des[:, c])
        wrench_in = np.empty(6)
        for i in range(3):
            wrench_in[i] = kp[a, i] * (goal_pos[a, i] - site_xpos[s, i]) - kd[a, i] * vel[i]
            wrench_in[3 + i] = kp[a, 3 + i] * 0.5 * err[i] - kd[a, 3 + i] * vel[3 + i]
        JMinv = J @ Minv
        lam_pos = np.linalg.inv(JMinv[:3] @ J[:3].T)
        lam_ori = np.linalg.inv(JMinv[3:] @ J[3:].T)
        lam_full = np.linalg.inv(JMinv @ J.T)
        wrench = np.concatenate((lam_pos @ wrench_in[:3], lam_ori @ wrench_in[3:]))
        nullspace = np.eye(n) - (Minv @ J.T @ lam_full) @ J
        joints = qpos[qpos_index[a]]
        pose = M @ (JOINT_KP * (initial[a] - joints) - joint_kv * qvel[q])
        torques = J.T @ wrench + bias[q] + nullspace.T @ pose
        out[a] = np.minimum(np.maximum(torques, low[a]), high[a])  # as np.clip: NaN stays NaN


class FastOSC:
    """The arms' torques from one compiled call per substep (the ``"fast"`` loop).

    Equal to robosuite's to rounding: the operational-space inertias are exact inverses here, where
    robosuite takes SVD pseudo-inverses (which differ only for singular matrices, where robosuite's
    controller misbehaves too).
    """

    def __init__(self, arms: list[ArmController], nv: int):
        self.sites = np.array([arm.site for arm in arms])
        self.qpos_index = np.stack([arm.qpos_index for arm in arms])
        self.qvel_index = np.stack([arm.qvel_index for arm in arms])
        self.actuators = np.concatenate([arm.actuators for arm in arms])
        self.kp = np.stack([np.r_[arm.kp_pos, arm.kp_ori] for arm in arms])
        self.kd = np.stack([np.r_[arm.kd_pos, arm.kd_ori] for arm in arms])
        self.low, self.high = np.stack([arm.low for arm in arms]), np.stack([arm.high for arm in arms])
        self.jacs = np.zeros((len(arms), 6, nv))
        self.out = np.zeros((len(arms), len(arms[0].qvel_index)))
        self.goal_pos = np.zeros((len(arms), 3))
        self.goal_ori = np.zeros((len(arms), 3, 3))
        self.initial = np.zeros_like(self.out)

    def set_goals(self, arms: list[ArmController]) -> None:
        """Read the goals robosuite's controllers set from this control step's action."""
        for i, arm in enumerate(arms):
            c = arm.controller
            self.goal_pos[i], self.goal_ori[i], self.initial[i] = c.goal_pos, c.goal_ori, c.initial_joint

    def apply(self, model, data, mass) -> None:
        mujoco.mj_fullM(model, mass, data.qM)
        for i, site in enumerate(self.sites):
            mujoco.mj_jacSite(model, data, self.jacs[i, :3], self.jacs[i, 3:], int(site))
        _osc_kernel(mass, self.jacs, data.qpos, data.qvel, data.qfrc_bias, data.site_xpos, data.site_xmat,
                    self.sites, self.qpos_index, self.qvel_index, self.goal_pos, self.goal_ori, self.kp,
                    self.kd, self.initial, self.low, self.high, self.out)
        data.ctrl[self.actuators] = self.out.ravel()
