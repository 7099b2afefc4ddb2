"""Sub-goal frames, the SubgoalWrapper and the registered gymnasium ids."""

import os
import subprocess
import sys

import gymnasium as gym
import h5py
import numpy as np
import pytest
from conftest import THETA_POS_TWO_DEMOS

import gazegoal  # noqa: F401  (registers the ids)
from gazegoal.data.dataset import DatasetError
from gazegoal.goals.episodes import load_episodes, usable_demos
from gazegoal.goals.schemes import (GoalSpace, GoalSpec, GoalSpecError, boundaries_from_subtask, goal_indices,
                                     segment_ends)
from gazegoal.envs.opencap import OpenCap

SPACE = GoalSpace.from_tolerances(OpenCap.goal_tolerances)


def test_goal_indices_per_scheme():
    b = np.array([0, 4, 10])
    np.testing.assert_array_equal(goal_indices("gaze", 10, b), [3, 3, 3, 3, 9, 9, 9, 9, 9, 9])
    np.testing.assert_array_equal(goal_indices("fixed", 6, horizon=2), [2, 3, 4, 5, 5, 5])
    np.testing.assert_array_equal(goal_indices("final", 3), [2, 2, 2])
    np.testing.assert_array_equal(goal_indices("none", 2), [-1, -1])
    np.testing.assert_array_equal(boundaries_from_subtask([0, 0, 1, 1, 1]), [0, 2, 5])
    np.testing.assert_array_equal(segment_ends("gaze", 10, b), [3, 9])
    np.testing.assert_array_equal(segment_ends("fixed", 25, horizon=10), [10, 20, 24])


@pytest.mark.parametrize("scheme, horizon, message", [("nope", 10, "goal scheme: expected one of"), ("fixed", 0, "expected >= 1")])
def test_bad_scheme(scheme, horizon, message):
    with pytest.raises(ValueError, match=message):
        goal_indices(scheme, 10, horizon=horizon)


@pytest.mark.parametrize("slack, due_after", [(2, [6, 8]), (1000, [1004, 1006])])
def test_demo_goals_pass_an_unreached_subgoal_after_its_segment_plus_slack(slack, due_after):
    from gazegoal.goals.schemes import Episode
    from gazegoal.goals.wrappers import DemoGoals

    episode = Episode("demo_0", np.arange(10, dtype=np.float32)[:, None], np.array([0, 4, 10]))
    source = DemoGoals([episode], "gaze", slack=slack)
    source.start(seed=0)
    for steps, goal in zip(due_after, [3.0, 9.0]):  # segments of 4 and 6 steps end at frames 3 and 9
        np.testing.assert_array_equal(source.goal(None), [goal])
        source.elapsed = steps - 1
        assert not source.due()
        source.elapsed = steps
        assert source.due()
        source.advance(None)


@pytest.fixture(scope="module")
def segmented(dataset, tmp_path_factory):
    from gazegoal.cli import main

    path, _ = dataset
    copy = tmp_path_factory.mktemp("wrap") / "segmented.hdf5"
    copy.write_bytes(path.read_bytes())
    assert main(["segment", str(copy), "--no-feat", "--theta-pos", str(THETA_POS_TWO_DEMOS)]) == 0
    return copy


def test_goals_match_boundaries_and_achieved_goal(segmented):
    episodes, skipped = load_episodes(segmented, SPACE, "gaze", task="OpenCap")
    assert skipped == 0
    with h5py.File(segmented) as f:
        for episode in episodes:
            group = f["data"][episode.name]
            bounds = np.asarray(group["subtask_boundaries"])
            np.testing.assert_array_equal(episode.boundaries, bounds)
            index = goal_indices("gaze", len(episode), bounds)
            for k in range(len(bounds) - 1):
                segment = slice(bounds[k], bounds[k + 1])
                assert np.all(index[segment] == bounds[k + 1] - 1)
            obs = {k: np.asarray(group[f"obs/{k}"][bounds[1] - 1]) for k in SPACE.keys}
            np.testing.assert_array_equal(SPACE.vector(obs), episode.goals[index[0]])


def test_replaying_a_demo_reaches_every_subgoal(segmented):
    env = gym.make("GazeGoal-OpenCap", goal=GoalSpec("oracle", source="demo"), dataset=str(segmented), demos=["demo_0"])
    obs, info = env.reset(seed=0)
    with h5py.File(segmented) as f:
        actions = np.asarray(f["data/demo_0/actions"])
        first = np.asarray(f["data/demo_0/obs/robot0_eef_pos"][0])
    np.testing.assert_allclose(obs["achieved_goal"][:3], first, atol=1e-3)
    success, rewarded = False, 0
    for action in actions:
        before = obs
        obs, reward, terminated, truncated, info = env.step(action)
        # HER's convention, on what gym.make returns: the returned achieved goal against the goal
        # the action was taken for
        assert reward == env.compute_reward(obs["achieved_goal"], before["desired_goal"], info)
        assert terminated == env.compute_terminated(obs["achieved_goal"], obs["desired_goal"], info)
        assert truncated == env.compute_truncated(obs["achieved_goal"], obs["desired_goal"], info)
        rewarded += reward == 0.0
        success |= info["success"]
        if terminated:
            break
    assert success and rewarded >= 1
    assert info["subgoals_reached"] == info["subtask"] == 2
    assert info["progress"] == 2, "both ground-truth sub-tasks are physically done"


def test_no_goals_start_from_the_held_out_demos(segmented):
    env = gym.make("GazeGoal-OpenCap", goals="none", goal_source="demo", dataset=str(segmented),
                   demos=["demo_0", "demo_1"])
    with h5py.File(segmented) as f:
        firsts = [np.asarray(f[f"data/demo_{i}/obs/robot0_eef_pos"][0]) for i in (0, 1)]
        bottles = [np.asarray(f[f"data/demo_{i}/obs/bottle_pos"][0]) for i in (0, 1)]
    assert np.linalg.norm(bottles[0] - bottles[1]) > 1e-3, "the two demos start from different placements"
    for seed in (1, 0, 3):
        obs, info = env.reset(seed=seed)
        assert info["demo"] == f"demo_{seed % 2}", "the reset names the demo it started from"
        np.testing.assert_allclose(obs["achieved_goal"][:3], firsts[seed % 2], atol=1e-3)
        np.testing.assert_allclose(env.unwrapped._observe()["bottle_pos"], bottles[seed % 2], atol=1e-3)
        np.testing.assert_array_equal(obs["desired_goal"], 0.0)
    fresh = gym.make("GazeGoal-OpenCap", goals="none")
    obs, info = fresh.reset(seed=1)
    assert np.linalg.norm(fresh.unwrapped._observe()["bottle_pos"] - bottles[1]) > 1e-3
    assert "demo" not in info, "a fresh placement is no demo's"
    demo_goals = gym.make("GazeGoal-OpenCap", goals="oracle", goal_source="demo", dataset=str(segmented),
                          demos=["demo_0", "demo_1"])
    assert [demo_goals.reset(seed=seed)[1]["demo"] for seed in (1, 0)] == ["demo_1", "demo_0"]


def test_gym_make_takes_a_goal_spec_or_its_fields_as_keywords(segmented):
    """One spec, checked when made: its fields as gym.make's keywords make the same env and are
    refused in those keywords' names; a spec and keywords together are refused."""
    spec = GoalSpec("fixed", horizon=5, source="learned", slack=3)
    made = [gym.make("GazeGoal-OpenCap", dataset=str(segmented), **goal)
            for goal in ({"goal": spec}, {"goals": "fixed", "horizon": 5, "goal_source": "learned", "slack": 3})]
    (first, _), (second, _) = (env.reset(seed=2) for env in made)
    assert all(np.array_equal(first[k], second[k]) for k in first)
    assert [(s.horizon, s.slack, s.shared) for s in (env.get_wrapper_attr("source") for env in made)] == [(5, 3, True)] * 2
    with pytest.raises(TypeError, match="expected goal=GoalSpec\\(...\\) or its fields as keywords, got both"):
        gym.make("GazeGoal-OpenCap", goal=spec, goals="gaze")
    with pytest.raises(TypeError, match="expected goal to be a GoalSpec, got 'gaze'"):
        gym.make("GazeGoal-OpenCap", goal="gaze")
    with pytest.raises(TypeError, match="unexpected keyword argument 'goal_slack'"):
        gym.make("GazeGoal-OpenCap", goal_slack=3)
    with pytest.raises(ValueError, match="^slack: expected an integer >= 0, got -1$"):
        gym.make("GazeGoal-OpenCap", slack=-1)
    with pytest.raises(GoalSpecError, match="^source: expected one of demo, learned, learned-windows, got 'oracle'$"):
        GoalSpec("gaze", source="oracle")
    with pytest.raises(GoalSpecError, match="^images: expected None or one of stereo, clip, got 'none'$"):
        GoalSpec("gaze", images="none")
    with pytest.raises(GoalSpecError, match="^clip_pretrained: expected an open_clip tag, a checkpoint file or None"):
        GoalSpec("gaze", images="clip", clip_pretrained="None")


@pytest.mark.parametrize("goals, source", [("none", "demo"), ("gaze", "demo"), ("fixed", "learned-windows")])
def test_env_checkers(segmented, goals, source):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    from gazegoal.goals.registration import make_env

    env = make_env("OpenCap", goals=goals, goal_source=source, dataset=str(segmented))
    check_env(env, skip_render_check=True)
    sb3_check_env(env)
    obs, _ = env.reset(seed=1)
    assert obs["observation"].dtype == np.float32
    batch = env.compute_reward(np.stack([obs["achieved_goal"]] * 3), np.stack([obs["desired_goal"]] * 3), {})
    assert batch.shape == (3,)
    assert env.compute_reward(obs["achieved_goal"], obs["achieved_goal"], {}) == 0.0


def _stereo(f, demo, frame):
    left, right = (np.asarray(f[f"data/{demo}/obs/stereo_{side}_image"][frame]) for side in ("left", "right"))
    return left, right


def test_stereo_image_goals_follow_the_subgoals(segmented):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    from gazegoal.goals.registration import make_env

    env = make_env("OpenCap", goals="gaze", goal_source="demo", dataset=str(segmented), demos=["demo_0"],
                   goal_images="stereo")
    check_env(env, skip_render_check=True)
    sb3_check_env(env, warn=False)
    obs, _ = env.reset(seed=0)
    with h5py.File(segmented) as f:
        ends = np.asarray(f["data/demo_0/subtask_boundaries"])[1:] - 1
        actions = np.asarray(f["data/demo_0/actions"])
        expected = [np.concatenate(_stereo(f, "demo_0", e), axis=-1).transpose(2, 0, 1) for e in ends]
    assert obs["desired_goal_image"].shape == (6, 54, 96)
    np.testing.assert_array_equal(obs["desired_goal_image"], expected[0])
    for action in actions:  # the demo's own actions reach the first sub-goal: the image moves on
        obs, _, terminated, _, info = env.step(action)
        if info["subtask"] == 1:
            break
    np.testing.assert_array_equal(obs["desired_goal_image"], expected[1])


def test_clip_image_goals_embed_the_goal_frame(segmented):
    import torch

    from gazegoal.goals.registration import make_env
    from gazegoal.segmentation.features import ClipFeatures

    torch.manual_seed(0)
    env = make_env("OpenCap", goals="oracle", goal_source="demo", dataset=str(segmented), demos=["demo_1"],
                   goal_images="clip", clip_pretrained=None)
    obs, _ = env.reset(seed=0)
    torch.manual_seed(0)
    clip = ClipFeatures(None)  # the same random weights
    with h5py.File(segmented) as f:
        end = boundaries_from_subtask(np.asarray(f["data/demo_1/subtask"]))[1] - 1
        left, right = _stereo(f, "demo_1", end)
    expected = np.concatenate([clip.embed(left[None]), clip.embed(right[None])], axis=-1)[0]
    assert obs["desired_goal_image"].shape == (1024,)
    np.testing.assert_allclose(obs["desired_goal_image"], expected, atol=2e-2)


def test_learned_goals_run_without_demos(segmented):
    env = gym.make("GazeGoal-OpenCap", goals="gaze", goal_source="learned", dataset=str(segmented))
    obs, info = env.reset(seed=5)
    assert np.all(np.isfinite(obs["desired_goal"])) and info["subtask"] == 0
    for _ in range(3):
        obs, *_ = env.step(env.action_space.sample())


def test_a_fixed_horizon_predictor_per_window_learns_where_each_window_goes():
    """A path that bends: the H steps after a window's start move the goal by a different amount in
    each window, which one shared linear map cannot say and one map per window index can."""
    from gazegoal.goals.schemes import Episode
    from gazegoal.goals.wrappers import LearnedGoals

    horizon, path = 5, np.r_[np.arange(10.0), 9 + 3 * np.arange(1.0, 11)]  # slope 1, then 3
    episodes = [Episode(f"demo_{k}", (offset + path)[:, None].astype(np.float32), None)
                for k, offset in enumerate([0.0, 1.0, 2.0, 4.0])]
    unseen = 3.0 + path  # a placement between the training ones

    def predicted(source):
        source.start(seed=0)
        goals = [source.goal(unseen[:1])]
        for start in range(horizon, len(path), horizon):
            goals.append(source.advance(unseen[start:start + 1]))
        return np.concatenate(goals)

    window_ends = unseen[np.minimum(np.arange(0, len(path), horizon) + horizon, len(path) - 1)]
    per_window = LearnedGoals(episodes, "fixed", horizon, per_window=True)
    assert sorted(per_window.models) == [0, 1, 2, 3] and per_window.count == 4, "one map per H-step window"
    odd = [Episode(e.name, e.goals[:16], None) for e in episodes]  # 16 steps: goals at 5, 10, 15, none from 15
    assert len(LearnedGoals(odd, "fixed", horizon, per_window=True).models) == 3
    np.testing.assert_allclose(predicted(per_window), window_ends, atol=1e-2)
    shared = LearnedGoals(episodes, "fixed", horizon)
    assert len(shared.models) == 1 and np.abs(predicted(shared) - window_ends).max() > 1.0

    gaze = [Episode(e.name, e.goals, np.array([0, 10, 20])) for e in episodes]  # sub-tasks: one map per index already
    indexed = LearnedGoals(gaze, "gaze", per_window=True).models
    for k, model in LearnedGoals(gaze, "gaze").models.items():
        np.testing.assert_array_equal(model, indexed[k])


def test_bad_wrapper_input(dataset, segmented, tmp_path):
    path, _ = dataset
    with pytest.raises(DatasetError, match="run `gazegoal segment"):
        gym.make("GazeGoal-OpenCap", goals="gaze", dataset=str(path))
    with pytest.raises(ValueError, match="goal scheme: expected one of"):
        gym.make("GazeGoal-OpenCap", goals="subgoals")
    with pytest.raises(ValueError, match="needs a dataset"):
        gym.make("GazeGoal-OpenCap", goals="gaze")
    with pytest.raises(ValueError, match="goal_source: expected one of demo, learned, learned-windows, got 'oracle'"):
        gym.make("GazeGoal-OpenCap", goals="gaze", goal_source="oracle", dataset=str(segmented))
    with pytest.raises(ValueError, match="goal_images: expected goal source demo and a goal scheme"):
        gym.make("GazeGoal-OpenCap", goals="gaze", goal_source="learned", dataset=str(segmented), goal_images="stereo")
    with pytest.raises(DatasetError, match=r"data/demo_0 has no obs/stereo_left_image.*gazegoal render"):
        unrendered = tmp_path / "unrendered.hdf5"
        unrendered.write_bytes(segmented.read_bytes())
        with h5py.File(unrendered, "a") as f:
            del f["data/demo_0/obs/stereo_left_image"]
        gym.make("GazeGoal-OpenCap", goals="gaze", goal_source="demo", dataset=str(unrendered), goal_images="stereo")
    with pytest.raises(DatasetError, match="holds OpenCap demos, not MoveFlask"):
        load_episodes(segmented, SPACE, "gaze", task="MoveFlask")
    broken = tmp_path / "invalid.hdf5"
    broken.write_bytes(segmented.read_bytes())
    with h5py.File(broken, "a") as f:
        f["data/demo_0/subtask_boundaries"].attrs["status"] = "invalid"
    episodes, skipped = load_episodes(broken, SPACE, "gaze")
    assert skipped == 1 and [e.name for e in episodes] == ["demo_1"]
    with pytest.raises(DatasetError, match=rf"{broken}: the gaze segmentation of all 1 demos used here \(demo_0; "
                                           r"1 of the file's 2 have a valid one\) is invalid; segment it again"):
        usable_demos(broken, "gaze", names=["demo_0"])
    with pytest.raises(ValueError, match="goal source learned-windows: no effect with goal scheme none"):
        gym.make("GazeGoal-OpenCap", goals="none", goal_source="learned-windows")
    empty = tmp_path / "empty-demo.hdf5"
    empty.write_bytes(segmented.read_bytes())
    with h5py.File(empty, "a") as f:
        for name in ("states", "subtask"):
            del f[f"data/demo_1/{name}"]
            f[f"data/demo_1/{name}"] = np.zeros((0, 3)) if name == "states" else np.zeros(0, np.int64)
    with pytest.raises(DatasetError, match=rf"{empty}: data/demo_1 has 0 steps"):
        gym.make("GazeGoal-OpenCap", goals="oracle", dataset=str(empty))
    assert usable_demos(broken, "gaze") == (["demo_1"], 1)
    assert usable_demos(broken, "oracle") == (["demo_0", "demo_1"], 0)
    # the study names each episode's initial state from usable_demos: the env must start where it says
    env = gym.make("GazeGoal-OpenCap", goals="gaze", goal_source="demo", dataset=str(broken))
    env.reset(seed=0)
    with h5py.File(broken) as f:
        assert np.array_equal(env.unwrapped.task.get_state(), f["data/demo_1/states"][0])
    env.close()


def test_registration_from_plain_gymnasium():
    code = (
        "import sys, gymnasium as gym\n"
        "env = gym.make('gazegoal:GazeGoal-OpenCap')\n"
        "obs, info = env.reset(seed=0)\n"
        "print(sorted(obs))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert "achieved_goal" in out and "desired_goal" in out


def test_import_does_not_load_robosuite():
    code = "import sys, gazegoal, gymnasium as gym; gym.spec('GazeGoal-OpenCap'); print('robosuite' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


def test_a_step_mujoco_refuses_truncates_the_episode(monkeypatch):
    import mujoco

    env = gym.make("GazeGoal-OpenCap")
    obs, _ = env.reset(seed=0)

    def refuse(action):
        raise mujoco.FatalError("mj_narrowphase: collision function returned 9 contacts for geom pair (90, 93)")

    monkeypatch.setattr(env.unwrapped.task, "step", refuse)
    after, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert truncated and not terminated and reward == 0.0
    assert info["unstable"] and not info["success"] and "mj_narrowphase" in info["error"]
    np.testing.assert_array_equal(after["observation"], obs["observation"])
    env.reset(seed=0)  # the next episode starts as usual


def test_wrapper_refuses_an_env_without_dict_observations():
    env = gym.make("CartPole-v1")
    with pytest.raises(TypeError, match="expected an env with a Dict observation space, got Box"):
        gazegoal.SubgoalWrapper(env, SPACE)
    env.close()


@pytest.mark.parametrize("level, verbose, shown", [(None, False, False), ("WARNING", False, True), (None, True, True)])
def test_robosuite_warnings_are_held_back_unless_asked_for(level, verbose, shown):
    env = {k: v for k, v in os.environ.items() if k != "GAZEGOAL_ROBOSUITE_LOG"} | {"MUJOCO_GL": "egl"}
    if level:
        env["GAZEGOAL_ROBOSUITE_LOG"] = level
    code = (f"from gazegoal import logs; logs.configure(verbose={verbose}); "
            "import gymnasium as gym; gym.make('GazeGoal-OpenCap').close()")  # as a command's --verbose does
    made = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=False)
    assert made.returncode == 0, made.stderr[-2000:]
    assert ("[robosuite WARNING]" in made.stderr) == shown


def test_a_non_finite_action_ends_the_episode_and_a_bad_state_is_refused():
    from gazegoal.envs.gym_env import TaskEnv

    env = TaskEnv("OpenCap")
    obs, _ = env.reset(seed=0)
    state = env.task.get_state()
    action = np.zeros(env.action_space.shape)
    action[3] = np.nan
    after, reward, terminated, truncated, info = env.step(action)
    assert truncated and not terminated and reward == 0 and "expected finite values" in info["error"]
    assert np.array_equal(env.task.get_state(), state), "nothing was simulated"
    with pytest.raises(ValueError, match=r"action: expected shape \(14,\), got \(13,\)"):
        env.step(np.zeros(13))
    with pytest.raises(ValueError, match="state: expected .* finite values .* got shape"):
        env.reset(options={"state": state[:-1]})
    with pytest.raises(ValueError, match="with non-finite values"):
        env.reset(options={"state": np.where(np.arange(len(state)) == 5, np.nan, state)})
    env.close()


def test_compute_reward_refuses_goals_of_other_shapes():
    env = gym.make("GazeGoal-OpenCap")
    size = env.observation_space["desired_goal"].shape[0]
    compute = env.get_wrapper_attr("compute_reward")
    assert compute(np.zeros((3, size)), np.zeros((3, size)), {}).tolist() == [0.0, 0.0, 0.0]
    with pytest.raises(ValueError, match="expected achieved_goal and desired_goal of one shape"):
        compute(np.zeros((3, size)), np.zeros((1, size)), {})
    env.close()


def test_sb3_her_trains_on_the_registered_env(segmented, tmp_path, monkeypatch):
    from stable_baselines3 import SAC, HerReplayBuffer

    monkeypatch.setenv("SB3_LOGDIR", str(tmp_path))  # SB3's logger otherwise leaves an empty folder in /tmp per run

    env = gym.make("GazeGoal-OpenCap", goals="gaze", goal_source="demo", dataset=str(segmented),
                   max_episode_steps=40)
    # HER samples only from finished episodes: learning starts after the first, at the step limit
    model = SAC("MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer, learning_starts=80,
                replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future"},
                batch_size=32, policy_kwargs={"net_arch": [32, 32]}, seed=0, device="cpu")
    model.learn(total_timesteps=200)
    assert model.replay_buffer.size() == 200 and model._n_updates > 0
    sampled = model.replay_buffer.sample(16)
    assert set(sampled.rewards.flatten().tolist()) <= {0.0, -1.0}
