import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402

IMAGE_SIZE = (96, 54)


@pytest.fixture(scope="session")
def dataset(tmp_path_factory):
    """Two OpenCap demos with live-rendered images, collected once for the session."""
    from gazegoal.envs.recorder import collect

    out = tmp_path_factory.mktemp("data") / "opencap.hdf5"
    summary = collect("OpenCap", demos=2, seed=3, out=out, image_size=IMAGE_SIZE)
    return out, summary
