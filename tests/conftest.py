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
