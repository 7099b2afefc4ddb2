"""Placement regions (envs/placements.py): the training region is today's placements bit for bit,
every other region's draws lie beyond the training ranges by its stated distance, a seed gives one
placement, and a name no task knows is refused in one line. Resets only, no episode is run; and
train/compare.py's --eval-placements, parsed (bc.py's evaluation in regions: tests/test_bc.py)."""

import hashlib
import sys
from pathlib import Path

import gymnasium as gym
import h5py
import numpy as np
import pytest

from gazegoal.cli import main
from gazegoal.data.dataset import DatasetError
from gazegoal.envs.placements import TRAIN, UNITS, region, regions
from gazegoal.envs.recorder import collect
from gazegoal.envs.tasks import TASKS, make_task

# sha256 (first 16 hex digits) of each task's state after reset and start_episode for scene seeds
# 0, 1 and 7, computed with the code before regions existed (commit e22b0e5)
BEFORE_REGIONS = {
    "OpenCap": ["f05f968afde01b5b", "62b2d709248ec72c", "becb8b36c51257be"],
    "MoveFlask": ["5ca06e45f5c1600d", "abdd0d9fc28d0812", "6180189fe9ac9cf5"],
    "WrapCandy": ["392124cdfa0aa437", "55e0e1de52fa81f9", "16bc4edb5a31f741"],
}
SEEDS = (0, 1, 7)


def yaw(mat) -> float:
    return float(np.arctan2(mat[1, 0], mat[0, 0]))


# where each placement draw a region may move can be read back from the scene
READ = {
    "bottle_y": lambda env: env.bottle_pos[1],
    "rack_y": lambda env: env.body_pos(env.rack_id)[1],
    "rack_yaw": lambda env: yaw(env.body_mat(env.rack_id)),
    "sheet_y": lambda env: env.sheet_pos[1],
    "sheet_yaw": lambda env: yaw(env.sheet_mat),
    "candy_yaw": lambda env: yaw(env.candy_mat),
}


@pytest.fixture(scope="module", params=list(TASKS))
def env(request):
    env = make_task(request.param)
    yield env
    env.close()


def reset(env, name: str, seed: int) -> np.ndarray:
    env.region = region(type(env), name)
    env.rng = np.random.default_rng([seed, 0])  # the scene's generator, as the recorder seeds it
    env.reset()
    env.start_episode()
    env.sim.forward()
    return env.get_state()


def digest(state: np.ndarray) -> str:
    return hashlib.sha256(state.tobytes()).hexdigest()[:16]


def test_the_train_region_is_todays_placements_bit_for_bit(env):
    task = type(env).__name__
    assert [digest(reset(env, TRAIN, seed)) for seed in SEEDS] == BEFORE_REGIONS[task]
    default = make_task(task)  # no region given: the training region
    default.rng = np.random.default_rng([SEEDS[0], 0])
    default.reset()
    default.start_episode()
    default.sim.forward()
    assert digest(default.get_state()) == BEFORE_REGIONS[task][0]
    default.close()


def test_outside_regions_lie_beyond_the_training_ranges_by_their_distance(env):
    cls = type(env)
    for name, r in regions(cls).items():
        if name == TRAIN:
            continue
        for seed in SEEDS[:2]:
            train = reset(env, TRAIN, seed)
            home = [env.eef_pos(arm) for arm in range(2)]
            state = reset(env, name, seed)
            moved = [v for v in cls.placement if r.moves(cls, v)]
            assert moved or r.kind == "arms", name
            for variable in moved:
                low, high = cls.placement[variable]
                value = READ[variable](env)
                beyond = max(low - value, value - high) / UNITS[r.unit]
                assert r.distance - 1e-6 <= beyond <= r.distance + r.band + 1e-6, (name, variable, seed, beyond)
            if r.kind == "arms":
                for arm in range(2):
                    off = np.linalg.norm(env.eef_pos(arm) - home[arm]) / UNITS[r.unit]
                    assert r.distance - 1e-6 <= off <= r.distance + r.band + 1e-6, (name, arm, seed, off)
                arms = np.r_[[i for robot in env.robots for i in robot._ref_joint_pos_indexes]]
                objects = np.setdiff1d(np.arange(env.sim.model.nq), arms) + 1  # after the state's time
                np.testing.assert_array_equal(state[objects], train[objects])  # the objects stay the training ones
            assert digest(reset(env, name, seed)) == digest(state), f"{name}: the same seed, another placement"


def test_gym_make_takes_placements_and_an_unknown_name_is_one_line(tmp_path, capsys):
    made = gym.make("GazeGoal-OpenCap", placements="y-4cm")
    made.reset(seed=3)
    low, high = TASKS["OpenCap"].cls.placement["bottle_y"]
    y = made.unwrapped.task.bottle_pos[1]
    assert max(low - y, y - high) >= 0.04 - 1e-6
    made.close()
    with pytest.raises(ValueError, match=r"^--placements: expected one of train, y-2cm, y-4cm, arms-3cm, arms-6cm "
                                         r"\(OpenCap\), got 'yaw-10deg'$"):
        make_task("OpenCap", placements="yaw-10deg")
    assert main(["collect", "--task", "WrapCandy", "--placements", "nowhere", "--out", str(tmp_path / "x.hdf5"),
                 "--no-images"]) == 2
    assert capsys.readouterr().err == ("gazegoal collect: error: --placements: expected one of train, y-2cm, y-4cm, "
                                       "yaw-10deg, arms-3cm, arms-6cm (WrapCandy), got 'nowhere'\n")
    assert not (tmp_path / "x.hdf5").exists()


def test_collect_records_the_region_and_a_resume_in_another_is_refused(tmp_path):
    out = tmp_path / "arms.hdf5"
    collect("OpenCap", demos=1, seed=2, out=out, placements="arms-6cm")
    env = make_task("OpenCap")
    with h5py.File(out) as f:
        assert f["data"].attrs["placements"] == "arms-6cm"
        seed = int(f["data/demo_0"].attrs["seed"])
        first = np.asarray(f["data/demo_0/states"][0])
    assert digest(reset(env, "arms-6cm", seed)) == digest(first), "the demo starts where the region's reset puts it"
    env.close()
    with pytest.raises(DatasetError, match="collected with placements=arms-6cm, not train"):
        collect("OpenCap", demos=2, seed=2, out=out, resume=True)
    with h5py.File(out, "a") as f:  # a file from before regions: its scenes are the training region's
        del f["data"].attrs["placements"]
    with pytest.raises(DatasetError, match="collected with placements=train, not y-2cm"):
        collect("OpenCap", demos=2, seed=2, out=out, resume=True, placements="y-2cm")


def test_compare_evaluates_every_run_in_each_region_named():
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "train"))
    from compare import parse_args

    _, base = parse_args(["--eval-placements", "train,y-2cm", "--results", "docs/results-generalization"])
    assert [at.eval_region for at in base.in_regions()] == ["train", "y-2cm"]
