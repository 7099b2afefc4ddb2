"""The control loops against robosuite's own, on every task: the lean loop bit for bit, the fast
loop's torques to rounding, the expert still succeeding under the fast loop, and the fast loop's
datasets a family of their own that a seed reproduces."""

import h5py
import numpy as np
import pytest

from gazegoal.data.dataset import DatasetError
from gazegoal.envs.control import ControlLoop
from gazegoal.envs.expert import Expert
from gazegoal.envs.oracle import GazeOracle, operator_profile
from gazegoal.envs.recorder import collect, run_episode
from gazegoal.envs.tasks import TASKS, make_task

STEPS = 80  # control steps compared per task: reach, grasp and the first manipulation


def expert_pair(task: str, seed: int, envs=None):
    """Two envs of ``task`` (new, or ``envs`` again) reset to the same scene, the stock loop's and
    the lean loop's, and the expert (with its gaze oracle) planned on the first."""
    envs = envs or [make_task(task, control_loop=loop) for loop in ("stock", "lean")]
    for env in envs:
        env.rng = np.random.default_rng([seed, 0])
        env.reset()
        env.start_episode()
    rng = np.random.default_rng([seed, 1])
    oracle = GazeOracle(envs[0], operator_profile(envs[0].operator), rng)
    return envs, Expert(envs[0], envs[0].expert_plan(rng, oracle.reach_delays()))


def fast_torques_relative_error(task: str, states, actions) -> float:
    """Over recorded (state, action) pairs: max |fast - robosuite| / max |robosuite| torque."""
    env = make_task(task, control_loop="stock")
    env.reset()
    loop = ControlLoop(env, "fast")
    worst = 0.0
    for state, action in zip(states, actions):
        env.set_state(state)
        env._pre_action(action, policy_step=True)  # robosuite's goals and torques on this state
        reference = np.array(env.sim.data.ctrl[loop.kernel.actuators])
        loop.kernel.set_goals(loop.arms)
        loop.kernel.apply(loop.model, loop.data, loop.mass)
        fast = env.sim.data.ctrl[loop.kernel.actuators]
        worst = max(worst, float(np.abs(fast - reference).max() / np.abs(reference).max()))
    return worst


@pytest.mark.parametrize("task", list(TASKS))
def test_lean_loop_is_robosuites_bit_for_bit_and_fast_torques_round_alike(task):
    (stock, lean), expert = expert_pair(task, seed=2)
    states, actions = [], []
    for _ in range(STEPS):
        action = expert.act()
        states.append(stock.get_state())
        actions.append(action)
        obs_stock = stock.step(action)[0]
        obs_lean = lean.step(action)[0]
        np.testing.assert_array_equal(lean.get_state(), stock.get_state())
        np.testing.assert_array_equal(lean.sim.data.ctrl, stock.sim.data.ctrl)
        assert obs_lean.keys() == obs_stock.keys()
        for key in obs_stock:  # robosuite's sampling instant included: the recorder stores these
            np.testing.assert_array_equal(obs_lean[key], obs_stock[key], err_msg=key)
    forced = [env._get_observations(force_update=True) for env in (stock, lean)]
    for key in forced[0]:
        np.testing.assert_array_equal(forced[1][key], forced[0][key], err_msg=key)
    assert fast_torques_relative_error(task, states, actions) < 1e-10

    # robosuite builds new controllers at every reset: a second episode in the same envs
    (stock, lean), expert = expert_pair(task, seed=7, envs=[stock, lean])
    for _ in range(STEPS // 2):
        action = expert.act()
        stock.step(action)
        lean.step(action)
        np.testing.assert_array_equal(lean.get_state(), stock.get_state())


def test_lean_loop_falls_back_to_robosuites_observable_updates():
    """Observables that do not share one clock (here: one sampled at 20 Hz) are updated at every
    substep as robosuite does; the observations still match robosuite's."""
    (stock, lean), expert = expert_pair("OpenCap", seed=4)
    for env in (stock, lean):
        env.modify_observable("robot0_eef_pos", "sampling_rate", 20)
    for _ in range(5):
        action = expert.act()
        obs = [env.step(action)[0] for env in (stock, lean)]
        for key in obs[0]:
            np.testing.assert_array_equal(obs[1][key], obs[0][key], err_msg=key)


@pytest.mark.parametrize("task", list(TASKS))
def test_expert_succeeds_under_the_fast_loop(task):
    env = make_task(task, control_loop="fast")
    attempt = run_episode(env, 1, operator_profile(env.operator), images=False)
    assert attempt.success, attempt.reason


def test_bad_loop_and_action_are_refused(tmp_path):
    with pytest.raises(ValueError, match="control_loop: expected one of lean, fast, stock, got 'quick'"):
        make_task("OpenCap", control_loop="quick")
    env = make_task("OpenCap")
    env.reset()
    with pytest.raises(ValueError, match=r"action: expected shape \(14,\), got \(13,\)"):
        env.step(np.zeros(13))


def arrays(path) -> dict:
    with h5py.File(path) as f:
        out = {}
        f["data"].visititems(lambda name, obj: out.__setitem__(name, obj[()]) if isinstance(obj, h5py.Dataset) else None)
        return out


def test_fast_loop_datasets_are_their_own_family_and_a_seed_reproduces_them(tmp_path):
    paths = {name: tmp_path / f"{name}.hdf5" for name in ("fast", "again", "lean")}
    collect("OpenCap", demos=1, seed=0, out=paths["fast"], control_loop="fast")
    collect("OpenCap", demos=1, seed=0, out=paths["again"], control_loop="fast", workers=2)  # in a spawned worker
    collect("OpenCap", demos=1, seed=0, out=paths["lean"])
    fast, again, lean = (arrays(p) for p in paths.values())
    assert fast.keys() == again.keys()
    for key in fast:
        np.testing.assert_array_equal(fast[key], again[key], err_msg=key)
    with h5py.File(paths["fast"]) as f, h5py.File(paths["lean"]) as g:
        assert f["data"].attrs["control_loop"] == "fast" and "control_loop" not in g["data"].attrs
    assert not np.array_equal(fast["demo_0/states"], lean["demo_0/states"]), "the fast loop's demos are other demos"
    with pytest.raises(DatasetError, match="collected under the fast control loop, not lean or stock"):
        collect("OpenCap", demos=2, seed=0, out=paths["fast"], resume=True)
    with pytest.raises(DatasetError, match="collected under the lean or stock control loop, not fast"):
        collect("OpenCap", demos=2, seed=0, out=paths["lean"], resume=True, control_loop="fast")


def test_unsupported_controller_is_refused():
    from gazegoal.envs.base import controller_config

    config = controller_config()
    config["body_parts"]["right"]["interpolation"] = "linear"
    env = make_task("OpenCap", controller_configs=config)
    env.reset()
    with pytest.raises(ValueError, match="supports OSC_POSE with fixed impedance"):
        env.step(np.zeros(env.action_dim))


def test_lean_loop_matches_robosuite_under_a_policy_after_resets_and_restored_states():
    """What a policy sees: TaskEnv with arbitrary commands (rotations, out-of-range values,
    continuous grippers), after a seeded reset and after a restored demo state, where robosuite's
    controllers compute the first torques from the state they cached at the reset."""
    from gazegoal.envs.gym_env import TaskEnv

    stock, lean = TaskEnv("OpenCap", control_loop="stock"), TaskEnv("OpenCap", control_loop="lean")
    rng = np.random.default_rng(0)
    stock.reset(seed=3)
    for _ in range(5):
        stock.step(rng.uniform(-1, 1, 14))
    restored = stock.task.get_state()
    for options in (None, {"state": restored}):
        observations = [env.reset(seed=1, options=options)[0] for env in (stock, lean)]
        for _ in range(15):
            action = rng.uniform(-1.5, 1.5, 14).astype(np.float32)
            observations = [env.step(action)[0] for env in (stock, lean)]
            np.testing.assert_array_equal(lean.task.get_state(), stock.task.get_state())
        for key in observations[0]:
            np.testing.assert_array_equal(observations[1][key], observations[0][key], err_msg=key)
