"""Where do a bc.py policy's OpenCap rollouts fail? Replays a run's evaluation episodes and sorts each.

    python train/opencap_failures.py runs/compare-opencap/gaze/OpenCap-gaze-s0-<hash>/eval-demo-<hash>

The episodes are the run's own (same seeds, same held-out demos, same thresholded gripper, the
policy seeing one observation at a time as in an evaluation), except for evaluations made before
2026-12-22 with ``--workers`` 2, whose policy saw a batch from a vector env; float rounding that
contact amplifies can turn an episode the other way (fixed H=20 seed 1: 11 successes here, 12 in
its metrics.json). Each failure gets the first of these that applies:

* ``no hold``: the right hand never held the bottle;
* ``bottle down``: the bottle fell (tilt past 60 deg) before the cap was released, which is what
  a left hand closing beside the cap does to it;
* ``cap missed``: the left hand closed but never held the cap;
* ``not unscrewed``: the cap was held but its thread never reached the end of its half turn;
* ``not lifted``: the cap came free but was not lifted 5 cm with the bottle upright in place.

For every episode it also records where the left hand first closed: its horizontal distance
from the cap's centre (a grasp the expert makes within a few millimetres). Writes
``failures.json`` next to the evaluation's metrics.
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from tqdm import tqdm

from gazegoal import env_id
from gazegoal.data.files import write_json
from gazegoal.training import TrainConfig
from gazegoal.training.actor import Actor
from gazegoal.training.data import split
from gazegoal.training.policy import load_policy
from gazegoal.training.rollouts import episode_seed, eval_env_kwargs

FALLEN = np.deg2rad(60)


def classify(trace: list[dict], success: bool) -> str:
    if success:
        return "success"
    if not any(t["held"] for t in trace):
        return "no hold"
    if any(t["tilt"] > FALLEN and not t["released"] for t in trace):
        return "bottle down"
    if not any(t["cap_grasped"] for t in trace):
        return "cap missed"
    if not trace[-1]["released"]:
        return "not unscrewed"
    return "not lifted"


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("evaluation", type=Path,
                        help="a bc.py evaluation folder (its metrics.json, and policy.zip in the run above it)")
    parser.add_argument("--episodes", type=int, default=0, help="how many of its episodes (0: all it evaluated)")
    options = parser.parse_args()
    evaluation = options.evaluation
    if not (evaluation / "metrics.json").exists() or not (evaluation.parent / "policy.zip").exists():
        parser.error(f"{evaluation} is not a finished bc.py evaluation (needs metrics.json, and policy.zip "
                     f"in {evaluation.parent})")
    metrics = json.loads((evaluation / "metrics.json").read_text())
    config = TrainConfig(**metrics["args"])
    if config.task != "OpenCap":
        parser.error(f"{evaluation} is a {config.task} run; this script reads OpenCap's bottle and cap")
    torch.set_num_threads(1)
    episodes = options.episodes or metrics["episodes"]

    policy = load_policy(evaluation.parent / "policy.zip")
    train, valid = split(Path(config.dataset), config.valid_fraction)
    env = gym.make(env_id("OpenCap"), **eval_env_kwargs(config, train, valid))
    task = env.unwrapped.task
    gripper_dims = list(env.unwrapped.gripper_dims)
    left_gripper = gripper_dims[1]
    act = Actor(policy, env.action_space.shape[0], gripper_dims, config.binary_gripper)
    rows = []
    for i in tqdm(range(episodes), desc="replay", unit="episode"):
        obs, _ = env.reset(seed=episode_seed(config.seed, i))
        act.reset()
        trace, done, close = [], False, None
        while not done:
            action = act({k: v[None] for k, v in obs.items()})[0]
            if close is None and action[left_gripper] > 0 and task.bottle_held():
                close = float(np.linalg.norm((task.cap_pos - task.eef_pos(1))[:2]))
            obs, _, terminated, truncated, info = env.step(action)
            trace.append({"held": task.bottle_held(), "tilt": task.bottle_tilt(), "released": task.released,
                          "cap_grasped": task.cap_grasped()})
            done = terminated or truncated
        rows.append({"episode": i, "outcome": classify(trace, bool(info["success"])), "length": len(trace),
                     "left_close_offset_cm": None if close is None else round(100 * close, 2)})
    env.close()

    outcomes = Counter(row["outcome"] for row in rows)
    offsets = {o: [r["left_close_offset_cm"] for r in rows if r["outcome"] == o and r["left_close_offset_cm"] is not None]
               for o in outcomes}
    summary = {o: {"episodes": n, "median_left_close_offset_cm": round(float(np.median(offsets[o])), 1) if offsets[o] else None}
               for o, n in outcomes.most_common()}
    write_json(evaluation / "failures.json", {"summary": summary, "episodes": rows})
    for outcome, entry in summary.items():
        print(f"{outcome:>14}: {entry['episodes']:3d}  left hand closed {entry['median_left_close_offset_cm']} cm "
              f"from the cap (median)")


if __name__ == "__main__":
    main()
