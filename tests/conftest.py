"""The suite's shared data: a session's OpenCap demos (collected once, with images) and the test set
its runs are evaluated on, both small enough for two cores; MuJoCo renders through EGL."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402

import gazegoal  # noqa: E402, F401  (first: it pins numpy's and torch's numerics before they load)

# Importing open_clip (torchvision -> torch._dynamo -> triton) segfaults once MuJoCo has opened an
# EGL context in the same process (torch 2.14, Mesa llvmpipe); tests that mix both load it first.
import open_clip  # noqa: E402, F401

IMAGE_SIZE = (96, 54)
# The session's two OpenCap demos are segmented at this theta_pos, not the paper's 50: OpenCap's gaze
# change is the small one (the paper's difficulty; about a quarter of demos miss it at 50 without
# refinement), and refinement needs a majority, which two demos do not make.
THETA_POS_TWO_DEMOS = 25


@pytest.fixture(scope="session")
def dataset(tmp_path_factory):
    """Two OpenCap demos with live-rendered images, collected once for the session."""
    from gazegoal.envs.recorder import collect

    out = tmp_path_factory.mktemp("data") / "opencap.hdf5"
    summary = collect("OpenCap", demos=2, seed=3, out=out, image_size=IMAGE_SIZE)
    return out, summary


@pytest.fixture(scope="session")
def test_set(tmp_path_factory):
    """One OpenCap demo from the test seeds: what runs with demo goals are evaluated on after
    rollouts on the validation demos chose their checkpoint."""
    from gazegoal.envs.recorder import collect
    from gazegoal.training.config import TEST_SEED

    out = tmp_path_factory.mktemp("test-set") / "opencap-test.hdf5"
    collect("OpenCap", demos=1, seed=TEST_SEED, out=out, action_noise=0.1)
    return out


def assert_rerendered_images_equal_live(path, copy, eye: str) -> None:
    """Delete one eye's recorded images (and next images) from a copy of ``path``, render them again
    from the stored states, and require the very same pixels.

    The copy keeps the first demo only: rendering is the slow part, and one demo's frames from its
    first state to its last exercise all the replay does."""
    import h5py
    import numpy as np

    from gazegoal.data.dataset import demo_keys
    from gazegoal.envs.recorder import render_dataset

    names = (f"obs/stereo_{eye}_image", f"next_obs/stereo_{eye}_image")
    copy.write_bytes(path.read_bytes())
    with h5py.File(copy, "a") as f:
        first, *rest = demo_keys(f)
        for k in rest:
            del f["data"][k]
        live = {name: np.asarray(f["data"][first][name]) for name in names}
        for name in names:
            del f["data"][first][name]
    render_dataset(copy, IMAGE_SIZE)
    with h5py.File(copy) as f:
        for name, frames in live.items():
            np.testing.assert_array_equal(np.asarray(f["data"][first][name]), frames, err_msg=f"{first} {name}")


def assert_robomimic_layout_and_exact_replay(path) -> None:
    """What robomimic's readers and a replay need of a collected file: float64 actions that, executed
    from each demo's first state in a fresh environment, give back its states bit for bit (and, in
    the Gymnasium view, its observations); every observation's next_obs; the masks of the default
    split; no half-written demo in data/. The layout is checked on every demo, the replay on the
    first (one demo from its first state to its last exercises all a replay does; the physics is
    the slow part)."""
    import h5py
    import numpy as np

    from gazegoal.data.dataset import UNFINISHED, demo_keys, split_demos
    from gazegoal.envs.gym_env import TaskEnv
    from gazegoal.envs.tasks import make_task

    with h5py.File(path) as f:
        assert UNFINISHED not in f
        keys = demo_keys(f)
        assert sorted(k for k in f["data"]) == sorted(keys)
        train, valid = split_demos(keys)
        assert [k.decode() for k in f["mask/train"]] == train and [k.decode() for k in f["mask/valid"]] == valid
        for key in keys:
            group = f["data"][key]
            assert set(group["next_obs"]) == set(group["obs"])
            for name in group["obs"]:
                np.testing.assert_array_equal(group["next_obs"][name][:-1], group["obs"][name][1:])
            assert np.asarray(group["actions"]).dtype == np.float64
        env = make_task(str(f["data"].attrs["task"]))
        for key in keys[:1]:
            group = f["data"][key]
            states, actions = np.asarray(group["states"]), np.asarray(group["actions"])
            env.reset()
            env.set_state(states[0])
            for t, action in enumerate(actions[:-1]):
                env.step(action)
                np.testing.assert_array_equal(env.get_state(), states[t + 1], err_msg=f"{key} step {t}")
            env.step(actions[-1])
            assert all(np.isfinite(group["next_obs"][name][-1]).all() for name in group["obs"] if name != "gaze")
            assert env._check_success()
        env.close()
        # the Gymnasium view a policy is evaluated in sees what the demos recorded, bit for bit
        gym_env = TaskEnv(str(f["data"].attrs["task"]))
        for key in keys[:1]:
            group = f["data"][key]
            obs, _ = gym_env.reset(seed=0, options={"state": np.asarray(group["states"][0])})
            for name, value in obs.items():
                np.testing.assert_array_equal(value, group["obs"][name][0], err_msg=f"{key} reset {name}")
            for t, action in enumerate(np.asarray(group["actions"])):
                obs, *_ = gym_env.step(action)
                for name, value in obs.items():
                    np.testing.assert_array_equal(value, group["next_obs"][name][t], err_msg=f"{key} step {t} {name}")
        gym_env.close()
