"""A gazegoal dataset as robomimic reads it: its SequenceDataset, its dataset-info script and its
environment metadata, on a collected file (robomimic 0.3.0, the registry's release)."""

import subprocess
import sys
import types

import h5py
import numpy as np
import pytest

pytest.importorskip("robomimic")

import robomimic.utils.obs_utils as ObsUtils  # noqa: E402
from robomimic.utils.dataset import SequenceDataset  # noqa: E402

from gazegoal.data.dataset import demo_keys, split_demos  # noqa: E402

LOW_DIM = ["robot0_eef_pos", "robot1_eef_pos", "bottle_pos", "gaze"]


@pytest.fixture(scope="module")
def low_dim():
    ObsUtils.initialize_obs_utils_with_obs_specs({"obs": {"low_dim": LOW_DIM, "rgb": []}})


def sequence_dataset(path, **kwargs):
    return SequenceDataset(hdf5_path=str(path), obs_keys=LOW_DIM, dataset_keys=("actions", "rewards", "dones"),
                           **kwargs)


def test_sequence_dataset_with_its_defaults(dataset, low_dim):
    path, _ = dataset
    data = sequence_dataset(path, seq_length=10)
    with h5py.File(path) as f:
        keys = demo_keys(f)
        total = sum(f["data"][k].attrs["num_samples"] for k in keys)
        first = f["data"][keys[0]]
        expected_next = np.asarray(first["obs/robot0_eef_pos"][1:11])
        actions = np.asarray(first["actions"][:10])
    assert len(data) == total  # one sample per step, across the demos
    sample = data[0]
    assert sample["actions"].shape == (10, 14)
    np.testing.assert_array_equal(sample["next_obs"]["robot0_eef_pos"], expected_next)
    np.testing.assert_array_equal(sample["actions"], actions)


def test_goal_mode_last_and_filter_by_attribute(dataset, low_dim):
    path, _ = dataset
    with h5py.File(path) as f:
        train, valid = split_demos(demo_keys(f))
        last = np.asarray(f["data"][valid[0]]["next_obs/bottle_pos"][-1])  # robomimic: the final observation
    assert [k.decode() for k in h5py.File(path)["mask/valid"]] == valid
    held_out = sequence_dataset(path, goal_mode="last", filter_by_attribute="valid")
    assert held_out.demos == valid
    np.testing.assert_array_equal(held_out[0]["goal_obs"]["bottle_pos"], last)
    assert sequence_dataset(path, filter_by_attribute="train").demos == train


def test_get_dataset_info_script(dataset):
    path, _ = dataset
    result = subprocess.run([sys.executable, "-m", "robomimic.scripts.get_dataset_info", "--dataset", str(path)],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert "total transitions" in result.stdout and "env_name" in result.stdout and "OpenCap" in result.stdout


def test_env_metadata_rebuilds_the_task_and_replays_a_demo(dataset, low_dim, monkeypatch):
    # robomimic 0.3.0 imports mujoco_py for one exception type only; robosuite 1.5 runs on MuJoCo's
    # own bindings, so a stand-in module carries that type
    stand_in = types.ModuleType("mujoco_py")
    stand_in.builder = types.SimpleNamespace(MujocoException=RuntimeError)
    monkeypatch.setitem(sys.modules, "mujoco_py", stand_in)
    import robomimic.utils.env_utils as EnvUtils
    import robomimic.utils.file_utils as FileUtils

    import gazegoal.envs  # noqa: F401  (registers the tasks with robosuite)

    path, _ = dataset
    meta = FileUtils.get_env_metadata_from_dataset(str(path))
    assert meta["env_name"] == "OpenCap" and meta["env_version"]
    env = EnvUtils.create_env_from_metadata(meta, render=False, render_offscreen=False)
    with h5py.File(path) as f:
        group = f["data"][demo_keys(f)[0]]
        states, actions = np.asarray(group["states"]), np.asarray(group["actions"])
        model = group.attrs["model_file"]
    env.reset()
    env.reset_to({"states": states[0]})
    for t, action in enumerate(actions):
        env.step(action)
        if t + 1 < len(states):
            np.testing.assert_array_equal(env.get_state()["states"], states[t + 1], err_msg=f"step {t}")
    assert env.is_success()["task"]
    # playback_dataset.py also reloads the demo's model XML: the same task, though not bit for bit
    env.reset_to({"model": model, "states": states[0]})
    for action in actions:
        env.step(action)
    assert env.is_success()["task"]
