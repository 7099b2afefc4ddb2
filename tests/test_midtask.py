"""Mid-task starts (hypotheses.md, R1): an episode resumes a test demo where its true sub-task k
begins, with what the simulator state omits rebuilt, the free hands moved by a seeded offset, the
goal source at that sub-task, and the evaluation named and its rows marked by it."""

import gymnasium as gym
import h5py
import numpy as np
import pytest

from gazegoal import env_id
from gazegoal.envs.gym_env import MidTaskStart, TaskEnv
from gazegoal.goals.schemes import boundaries_from_subtask


def demo(path, key="demo_0") -> dict:
    with h5py.File(path) as f:
        group = f[f"data/{key}"]
        return {name: group[name][()] for name in ("states", "actions", "subtask")}


def resumed(env, recorded, step, hands, seed=5):
    start = MidTaskStart(recorded["states"][step], recorded["actions"][:step], 1, hands)
    return env.reset(seed=seed, options={"state": recorded["states"][0], "resume": start})


def test_a_resumed_demo_replays_its_own_actions_to_its_success(test_set):
    """Without an offset the demo's remaining actions follow its states to rounding and finish the
    task: the gripper commands and the controllers' cache are rebuilt (without them the first step
    is centimetres off and the bottle slips), and success keeps the first state's references."""
    recorded = demo(test_set)
    step = int(boundaries_from_subtask(recorded["subtask"])[1])
    env = TaskEnv("OpenCap")
    _, info = resumed(env, recorded, step, hands=None)
    assert info == {"success": False, "progress": 1, "start_subtask": 1, "start_step": step}
    assert np.array_equal(env.task.get_state(), recorded["states"][step])
    drift = 0.0
    for t, action in enumerate(recorded["actions"][step:], start=step + 1):
        _, _, terminated, _, info = env.step(action)
        if t < len(recorded["states"]):
            drift = max(drift, np.abs(env.task.get_state() - recorded["states"][t]).max())
        if terminated:
            break
    assert info["success"] and info["progress"] == 2, info
    assert drift < 1e-9, drift
    env.close()


def test_the_free_hand_moves_by_a_seeded_offset_and_the_holding_hand_stays(test_set):
    recorded = demo(test_set)
    step = int(boundaries_from_subtask(recorded["subtask"])[1])
    env = TaskEnv("OpenCap")
    resumed(env, recorded, step, hands=None)
    assert env.task.free_arms() == [1], "the right arm holds the bottle when sub-task 1 begins"
    where = [env.task.eef_pos(arm).copy() for arm in (0, 1)]
    states = []
    for seed in (5, 5, 6):
        resumed(env, recorded, step, hands="arms-3cm", seed=seed)
        moved = [np.linalg.norm(env.task.eef_pos(arm) - where[arm]) for arm in (0, 1)]
        assert moved[0] == 0.0 and 0.03 <= moved[1] <= 0.04 + 1e-6, moved
        states.append(env.task.get_state())
    assert np.array_equal(states[0], states[1]) and not np.array_equal(states[0], states[2])
    env.close()


def test_goal_sources_start_at_the_sub_task_the_episode_resumes(test_set):
    recorded = demo(test_set)
    step = int(boundaries_from_subtask(recorded["subtask"])[1])
    oracle = gym.make(env_id("OpenCap"), goals="oracle", goal_source="demo", dataset=str(test_set), start_subtask=1)
    obs, info = oracle.reset(seed=0)
    source = oracle.get_wrapper_attr("source")
    assert (info["start_step"], info["subtask"], source.index, source.elapsed) == (step, 1, 1, 0)
    np.testing.assert_array_equal(obs["desired_goal"], source.targets[1])
    fixed = gym.make(env_id("OpenCap"), goals="fixed", horizon=5, goal_source="demo", dataset=str(test_set),
                     start_subtask=1)
    fixed.reset(seed=0)
    source = fixed.get_wrapper_attr("source")
    assert (source.index, source.elapsed) == (step // 5, step % 5), "the window a source from the start is in"
    learned = gym.make(env_id("OpenCap"), goals="oracle", goal_source="learned", dataset=str(test_set),
                       starts=str(test_set), start_subtask=1)  # a predictor fitted on the one demo: plumbing
    _, info = learned.reset(seed=0)
    assert (info["demo"], info["start_subtask"], learned.get_wrapper_attr("source").index) == ("demo_0", 1, 1)
    none = gym.make(env_id("OpenCap"), goals="none", goal_source="demo", dataset=str(test_set), start_subtask=1)
    _, info = none.reset(seed=0)
    assert info["progress"] == 1 and np.array_equal(none.unwrapped.task.get_state()[:1], recorded["states"][step][:1])
    for env in (oracle, fixed, learned, none):
        env.close()


def test_mid_task_starts_are_refused_where_there_is_no_demo_or_no_such_sub_task(test_set):
    from gazegoal.data.dataset import DatasetError
    from gazegoal.training import TrainConfig

    with pytest.raises(ValueError, match="start_subtask=1: expected 0, or >= 1 for episodes that start from demos"):
        gym.make(env_id("OpenCap"), goals="oracle", goal_source="learned", dataset=str(test_set), start_subtask=1)
    with pytest.raises(DatasetError, match="demo_0 has 2 true sub-tasks; it cannot start at sub-task 2"):
        gym.make(env_id("OpenCap"), goals="none", goal_source="demo", dataset=str(test_set), start_subtask=2)
    with pytest.raises(ValueError, match="--start-subtask 1: expected episodes that start from test demos"):
        TrainConfig(goal_source="learned", start_subtask=1)
    with pytest.raises(ValueError, match=r"--start-subtask: expected 1 to 1 \(OpenCap has 2 sub-tasks\), got 2"):
        TrainConfig(goal_source="demo", start_subtask=2)


def test_a_mid_task_evaluation_is_named_by_its_sub_task_and_its_rows_carry_it(tmp_path):
    from dataclasses import replace

    from gazegoal.training import TrainConfig
    from gazegoal.training.runs import evaluation_folder, evaluation_params

    start = TrainConfig(goal_source="demo")
    mid = replace(start, start_subtask=1)
    assert "start_subtask" not in evaluation_params(start) and evaluation_params(mid)["start_subtask"] == 1
    assert evaluation_folder(mid, tmp_path).name.startswith("eval-demo-subtask1-")
    assert evaluation_folder(start, tmp_path).name.count("-") == 2, "the evaluations made before keep their names"


def test_the_study_files_mid_task_episodes_apart_and_its_page_shows_them_apart_from_g1_to_g4(tmp_path):
    from gazegoal.study.generalization_page import write_generalization_page
    from gazegoal.study.study import episode_file, load_episode_rows, write_run

    run = {"task": "OpenCap", "setting": "gaze", "goal_source": "demo", "seed": 0, "run": "r"}
    rows = lambda start, success: [{"task": "OpenCap", "setting": "gaze", "goal_source": "demo", "seed": 0,  # noqa: E731
                                    "episode": i, "initial_state": i, "success": success, "subtasks_done": 1,
                                    "steps": 9, "distance": "0", "start_subtask": start} for i in range(3)]
    first = write_run(tmp_path, rows(0, True), run)
    mid = write_run(tmp_path, rows(1, False), run, start_subtask=1)
    assert (first.name, mid.name) == ("gaze-demo-s0.csv", "gaze-demo-s0-subtask1.csv")
    assert mid == episode_file(tmp_path, "OpenCap", "gaze", "demo", 0, "train", 1) and first.exists()
    assert sorted(r["start_subtask"] for r in load_episode_rows(tmp_path)) == [0, 0, 0, 1, 1, 1]
    write_generalization_page(tmp_path)
    page = (tmp_path / "README.md").read_text()
    start_section, mid_section = page.split("### OpenCap, demo goals, from mid-task starts")
    assert "3/3" in start_section and "0/3" not in start_section and "0/6" not in start_section, "the start-of-task rows alone"
    assert "| gaze | 0/3 (0.00-0.56), 1 seed |" in mid_section, "and the mid-task rows apart"

