"""Same seed, same dataset on every x86-64 machine with AVX2 (gazegoal.data.machine): a collection's
arrays do not depend on the BLAS kernel or the SIMD paths the process that starts it loaded, a
dataset records the numerics it was made under, and a collection under others refuses to resume
into it."""

import json
import os
import subprocess
import sys

import h5py
import numpy as np
import pytest

from gazegoal.data.dataset import DatasetError
from gazegoal.data.machine import PINNED, numerics, numerics_path, pinnable
from gazegoal.envs.recorder import collect
from gazegoal.envs.tasks import TASKS

pytestmark = pytest.mark.skipif(not pinnable(), reason="the pinned path needs an x86-64 CPU with AVX2 and FMA")

SEED = 3
# numerics another machine's process may have loaded: the kernel that moves WrapCandy's actions from
# the first step on, and numpy's SIMD dispatch down to SSE
OTHER = {"OPENBLAS_CORETYPE": "Sandybridge", "NPY_DISABLE_CPU_FEATURES": "AVX2 FMA3 F16C AVX"}
# a process that loaded numpy before gazegoal: its own numerics, its workers' pinned
COLLECT = ("import sys, numpy; from gazegoal.envs.recorder import collect\n"
           "for task in sys.argv[2:]: collect(task, demos=1, seed={seed}, out=f'{{sys.argv[1]}}/{{task}}.hdf5')")


def arrays(path) -> dict:
    out = {}
    with h5py.File(path) as f:
        f.visititems(lambda name, obj: out.__setitem__(name, obj[()]) if isinstance(obj, h5py.Dataset) else None)
        return out | {"numerics": f["data"].attrs["numerics"]}


def collect_elsewhere(folder, tasks, **env) -> None:
    folder.mkdir()
    result = subprocess.run([sys.executable, "-c", COLLECT.format(seed=SEED), str(folder), *tasks],
                            env={**os.environ, **OTHER, **env}, capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stderr[-2000:]


@pytest.fixture(scope="module")
def here(tmp_path_factory):
    """One demo of each task collected in this (pinned) process."""
    folder = tmp_path_factory.mktemp("here")
    for task in TASKS:
        collect(task, demos=1, seed=SEED, out=folder / f"{task}.hdf5")
    return folder


def test_a_seed_collects_the_same_arrays_whatever_numerics_the_starting_process_loaded(here, tmp_path):
    collect_elsewhere(tmp_path / "other", TASKS)
    pinned = json.dumps(numerics_path(numerics()))
    assert json.loads(pinned)["blas"] == f"openblas {PINNED['OPENBLAS_CORETYPE']}", "this process runs the pin"
    for task in TASKS:
        ours, theirs = arrays(here / f"{task}.hdf5"), arrays(tmp_path / "other" / f"{task}.hdf5")
        assert ours["numerics"] == theirs["numerics"] == pinned, task
        assert ours.keys() == theirs.keys()
        different = [key for key in ours if not np.array_equal(ours[key], theirs[key],
                                                               equal_nan=np.asarray(ours[key]).dtype.kind == "f")]
        assert not different, f"{task}: {len(different)} arrays differ, e.g. {different[:3]}"

    collect_elsewhere(tmp_path / "native", ["WrapCandy"], GAZEGOAL_NUMERICS="native")
    native = arrays(tmp_path / "native" / "WrapCandy.hdf5")
    assert json.loads(native["numerics"])["blas"] == "openblas Sandybridge", "the opt-out keeps the machine's own"
    assert not np.array_equal(native["data/demo_0/actions"], arrays(here / "WrapCandy.hdf5")["data/demo_0/actions"]), \
        "unpinned, another BLAS kernel collects other demos from the same seed (what the pin is for)"


def test_a_collection_under_other_numerics_refuses_to_resume(here, tmp_path):
    copy = tmp_path / "opencap.hdf5"
    copy.write_bytes((here / "OpenCap.hdf5").read_bytes())
    elsewhere = json.dumps({**numerics_path(numerics()), "blas": "openblas SkylakeX"})
    with h5py.File(copy, "a") as f:
        f["data"].attrs["numerics"] = elsewhere
    before = copy.read_bytes()
    with pytest.raises(DatasetError, match=r"cannot resume: it was collected under numerics .*SkylakeX.*, this "
                                           r"machine's workers run .*Haswell"):
        collect("OpenCap", demos=2, seed=SEED, out=copy, resume=True)
    assert copy.read_bytes() == before, "refused before anything is written"


def test_importing_gazegoal_first_pins_numpy_blas_and_torch():
    probe = ("import gazegoal, torch; from gazegoal.data.machine import numerics; "
             "print(numerics()['blas'], torch.backends.cpu.get_cpu_capability())")
    run = lambda **env: subprocess.run([sys.executable, "-c", probe], env={**os.environ, **env}, text=True,  # noqa: E731
                                       capture_output=True, check=True).stdout.split()
    assert run(OPENBLAS_CORETYPE="Sandybridge", ATEN_CPU_CAPABILITY="default") == ["openblas", "Haswell", "AVX2"]
    assert run(OPENBLAS_CORETYPE="Sandybridge", ATEN_CPU_CAPABILITY="default", GAZEGOAL_NUMERICS="native") == \
        ["openblas", "Sandybridge", "DEFAULT"]
