import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402

# Importing open_clip (torchvision -> torch._dynamo -> triton) segfaults once MuJoCo has opened an
# EGL context in the same process (torch 2.14, Mesa llvmpipe); tests that mix both load it first.
import open_clip  # noqa: E402, F401

IMAGE_SIZE = (96, 54)


@pytest.fixture(scope="session")
def dataset(tmp_path_factory):
    """Two OpenCap demos with live-rendered images, collected once for the session."""
    from gazegoal.envs.recorder import collect

    out = tmp_path_factory.mktemp("data") / "opencap.hdf5"
    summary = collect("OpenCap", demos=2, seed=3, out=out, image_size=IMAGE_SIZE)
    return out, summary


def assert_rerendered_images_equal_live(path, copy, eye: str) -> None:
    """Delete one eye's recorded images from a copy of ``path``, render them again from the stored
    states, and require the very same pixels."""
    import h5py
    import numpy as np

    from gazegoal.dataset import demo_keys
    from gazegoal.envs.recorder import render_dataset

    key = f"obs/stereo_{eye}_image"
    copy.write_bytes(path.read_bytes())
    with h5py.File(copy, "a") as f:
        live = {k: np.asarray(f["data"][k][key]) for k in demo_keys(f)}
        for k in demo_keys(f):
            del f["data"][k][key]
    render_dataset(copy, IMAGE_SIZE)
    with h5py.File(copy) as f:
        for k in demo_keys(f):
            np.testing.assert_array_equal(np.asarray(f["data"][k][key]), live[k])
