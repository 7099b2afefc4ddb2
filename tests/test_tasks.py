"""The tasks beyond OpenCap, in the physics: experts, gaze landmarks, recorder features, registration.

OpenCap has its own, longer file (tests/test_opencap.py); every task added to ``TASKS`` below gets
the same checks through the recorder, the oracle and the gymnasium wrapper.
"""

import dataclasses

import gymnasium as gym
import h5py
import numpy as np
import pytest

import gazegoal  # noqa: F401  (registers the ids)
from gazegoal.data.dataset import demo_keys
from gazegoal.envs.oracle import GazeOracle, operator_profile
from gazegoal.envs.recorder import collect, run_episode
from gazegoal.envs.tasks import make_task, task_class
from gazegoal.segmentation.metrics import true_transitions

from conftest import IMAGE_SIZE, assert_rerendered_images_equal_live, assert_robomimic_layout_and_exact_replay

TASKS = ["MoveFlask", "WrapCandy"]


@pytest.fixture(scope="module", params=TASKS)
def recorded(request, tmp_path_factory):
    out = tmp_path_factory.mktemp(request.param) / "demos.hdf5"
    summary = collect(request.param, demos=2, seed=5, out=out, image_size=IMAGE_SIZE, workers=2)
    return request.param, out, summary


def test_experts_succeed_with_monotone_subtasks_and_leading_gaze(recorded):
    task, path, summary = recorded
    assert summary["demos"] == 2
    n_subtasks = len(task_class(task).subtasks)
    latency = operator_profile(task_class(task).operator).latency_steps
    with h5py.File(path) as f:
        assert f["data"].attrs["task"] == task
        for key in demo_keys(f):
            g = f["data"][key]
            subtask = np.asarray(g["subtask"])
            assert np.all(np.diff(subtask) >= 0) and set(subtask) == set(range(n_subtasks))
            expert_switches = np.flatnonzero(np.diff(subtask)) + 1
            np.testing.assert_array_equal(true_transitions(np.asarray(g["gaze_phase"])), expert_switches + latency)
            assert np.asarray(g["rewards"])[-1] == 1.0 and g.attrs["num_samples"] == len(subtask)


def test_stored_actions_replay_the_demo_exactly(recorded):
    _, path, _ = recorded
    assert_robomimic_layout_and_exact_replay(path)


def test_render_from_states_equals_live_images(recorded, tmp_path):
    _, path, _ = recorded
    assert_rerendered_images_equal_live(path, tmp_path / "copy.hdf5", "right")


@pytest.mark.parametrize("task", TASKS)
def test_gaze_lands_on_the_landmark_in_both_eyes(task):
    env = make_task(task, image_size=(320, 180), render_images=True)
    env.rng = np.random.default_rng([2, 0])
    env.reset()
    env.start_episode()
    env.sim.forward()
    quiet = operator_profile(env.operator).clean()
    gaze, landmark, phase = GazeOracle(env, quiet, np.random.default_rng(0)).step(subtask=0)
    assert landmark == phase == 0
    np.testing.assert_allclose(gaze, env.project(env.landmarks()[env.landmark_names[0]]), atol=1e-3)
    for name, point in env.landmarks().items():
        pixels = env.project(point, frame=env.image_size)
        for eye, camera in enumerate(("head_left", "head_right")):
            geom = env.render_segmentation(camera)[int(pixels[2 * eye + 1]), int(pixels[2 * eye])]
            assert geom >= 0 and env.sim.model.geom_bodyid[geom] == env.landmark_bodies()[name], (name, camera)


def test_same_seed_same_data(recorded, tmp_path):
    """A seed's first demo collected alone, on one worker and without images, is the one the fixture
    collected beside another on two workers with images: neither the workers nor rendering touch
    the physics."""
    task, path, _ = recorded
    alone = tmp_path / "alone.hdf5"
    collect(task, demos=1, seed=5, out=alone)
    with h5py.File(path) as fa, h5py.File(alone) as fb:
        for name in ("states", "actions", "obs/gaze", "subtask"):
            assert np.asarray(fa[f"data/demo_0/{name}"]).tobytes() == np.asarray(fb[f"data/demo_0/{name}"]).tobytes()


def test_gymnasium_and_sb3_checkers(recorded):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    from gazegoal.goals.registration import make_env

    task, path, _ = recorded
    env = make_env(task, goals="oracle", goal_source="demo", dataset=str(path))
    check_env(env, skip_render_check=True)
    sb3_check_env(env)
    made = gym.make(f"GazeGoal-{task}", goals="oracle", goal_source="demo", dataset=str(path))
    assert made.unwrapped.task_name == task


def test_moveflask_demos_replay_and_the_target_slot_travels_in_the_state(tmp_path):
    env = make_task("MoveFlask")
    attempt = run_episode(env, 3, operator_profile(env.operator), images=False)
    assert attempt.success
    states, actions = attempt.data["states"], attempt.data["actions"]
    target = env.target_slot
    other = make_task("MoveFlask")
    other.rng = np.random.default_rng([99, 0])
    other.reset()
    other.set_state(states[0])
    other.start_episode()
    assert other.target_slot == target
    for action in actions:
        other.step(action)
    assert other._check_success(), "the demo's actions replayed from its first state place the flask"


def test_moveflask_operator_sometimes_looks_at_the_destination_first():
    env = make_task("MoveFlask")
    always = dataclasses.replace(operator_profile(env.operator), early_destination_prob=1.0, blink_per_s=0)
    attempt = run_episode(env, 4, always, images=False)
    landmark, subtask = attempt.data["gaze_landmark"], attempt.data["subtask"]
    before_grasp = landmark[: np.flatnonzero(subtask)[0]]
    assert np.sum(before_grasp == 1) >= always.early_destination_steps[0]


def test_wrapcandy_sheet_folds_but_success_needs_the_candy_under_it():
    from gazegoal.envs.expert import Confirm, Expert

    env = make_task("WrapCandy")
    env.rng = np.random.default_rng([6, 0])
    env.reset()
    env.start_episode()
    plan = env.expert_plan(np.random.default_rng(0), [3, 3, 3, 3])
    confirms = [i for i, step in enumerate(plan) if isinstance(step, Confirm)]
    expert = Expert(env, plan[confirms[1] + 1 :])  # straight to the corner: the candy stays aside
    for _ in range(400):
        if expert.done:
            break
        env.step(expert.act())
    assert env.flap_angle > np.deg2rad(150), "carrying the corner along the arc folds the flap over"
    assert np.linalg.norm(env.sheet_pos[:2] - env._sheet_start[:2]) < 0.02, "the base panel stays (nearly) put"
    assert not env._check_success() and expert.failed


@pytest.mark.parametrize("task", TASKS)
def test_registered_with_robosuite(task):
    import robosuite

    env = robosuite.make(task, has_renderer=False, has_offscreen_renderer=False)
    obs = env.reset()
    assert env.action_dim == 14 and set(env.policy_keys()) <= set(obs)
