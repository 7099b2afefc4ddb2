"""The whole job of one configuration, each stage skipped when its output exists and matches:

1. collect the task's demos (states only) and segment them from gaze (position only);
2. split demos into train/valid (robomimic's ``mask/train`` and ``mask/valid``) and relabel every
   step with its goal under the configuration's scheme;
3. train the policy (:mod:`.policy`), keeping the epoch whose rollouts from the validation demos'
   placements succeed most (:mod:`.selection`) or the one with the best validation NLL;
4. evaluate it by rollouts on unseen initial states (:mod:`.rollouts`, or in chunks on Ray:
   :mod:`.cluster`): fresh placements for learned goals, for demo goals the test set's demos
   (collected apart) when rollouts chose the checkpoint; into its evaluation folder: ``metrics.json``
   and one row per episode in ``episodes.csv``.
"""

from __future__ import annotations

import importlib
import json
import time
from contextlib import nullcontext
from dataclasses import asdict

import gymnasium as gym
import numpy as np
import torch

from gazegoal import env_id
from gazegoal.files import write_atomic, write_csv, write_json
from gazegoal.metrics import wilson

from .actor import Actor
from .config import TrainConfig
from .data import demo_names, ensure_dataset, ensure_images, ensure_segmentation, ensure_test_dataset, relabel, split
from .policy import fit, load_policy, make_policy
from .rollouts import eval_env_kwargs, evaluate, save_videos
from .runs import data_digest, evaluation_folder, machine, run_folder
from .selection import RolloutSelection, selection_env_kwargs


def run(config: TrainConfig) -> dict | None:
    """Train (or load) the configuration's policy and evaluate it; returns its evaluation's metrics
    (read back when that evaluation exists), or None with ``eval_episodes=0``."""
    if config.ray:  # an unreachable cluster is named before anything is trained (and before seeding)
        from .cluster import connect

        connect(config.ray)
    torch.manual_seed(config.seed)
    # a 256x256 MLP gains little from a second thread, and torch's spinning threads slow ~100x
    # when the evaluation workers or another job hold the cores
    torch.set_num_threads(1)
    np.random.seed(config.seed)
    if config.goal_images != "none":
        # before any EGL context (rendering a dataset opens one): importing torch._dynamo, as Adam
        # does, or open_clip segfaults after (tests/conftest.py)
        importlib.import_module("torch._dynamo")
    if config.goal_images == "clip":
        import open_clip  # noqa: F401

        from gazegoal.features import ClipFeatures
    path = ensure_dataset(config)
    segmentation = ensure_segmentation(path)
    if config.goal_images != "none":
        ensure_images(path, config.image_size)
    test = None
    if config.uses_test_set and config.eval_episodes:
        test_path = ensure_test_dataset(config, segmentation)
        if config.goal_images != "none":
            ensure_images(test_path, config.image_size)
        test = data_digest(test_path, demo_names(test_path), [])
    train, valid = split(path, config.valid_fraction)
    data = data_digest(path, train, valid)
    run_dir = run_folder(config, data, segmentation)
    evaluation = evaluation_folder(config, run_dir, test)
    evaluation.mkdir(parents=True, exist_ok=True)
    metrics_file = evaluation / "metrics.json"
    if metrics_file.exists() and not (config.videos and not list(evaluation.glob("rollout_*.gif"))):
        return json.loads(metrics_file.read_text())  # evaluated: neither env nor policy is needed

    env_kwargs = eval_env_kwargs(config, train, valid)
    # the spaces, from the training set's demos (a test set is collected only for an evaluation)
    probe = gym.make(env_id(config.task), **selection_env_kwargs(config, valid))
    gripper_dims = list(probe.unwrapped.gripper_dims)
    action_dim = probe.action_space.shape[0]
    policy_file = run_dir / "policy.zip"
    if policy_file.exists():
        policy = load_policy(policy_file)
    else:
        embed = ClipFeatures(config.clip_pretrained).embed if config.goal_images == "clip" else None
        scheme = (config.goals, config.horizon, probe.unwrapped.observation_space, probe.get_wrapper_attr("space"),
                  config.goal_images, embed, config.chunk)
        x_train, y_train = relabel(path, train, *scheme)
        x_valid, y_valid = relabel(path, valid, *scheme)
        policy = make_policy(probe.observation_space, probe.action_space, config.chunk, config.lr, x_train)
        writer = None
        if config.tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            writer = SummaryWriter(run_dir / "tb")
        rollouts = config.select == "rollouts"
        with RolloutSelection(config, valid, action_dim, gripper_dims) if rollouts else nullcontext() as select:
            log, kept = fit(policy, (x_train, y_train), (x_valid, y_valid), epochs=config.epochs,
                            batch_size=config.batch_size, lr=config.lr, goal_noise=config.goal_noise, seed=config.seed,
                            writer=writer, select=select, select_every=config.select_every,
                            lr_schedule=config.lr_schedule, ema=config.ema)
        if writer:
            writer.close()
        write_json(run_dir / "train_log.json", log)
        write_json(run_dir / "machine.json", machine())
        write_atomic(policy_file, policy.save)  # last: a run with a policy.zip is a finished one
        chosen = (f"selection success {log[kept]['select_success']:.0%}, sub-tasks {log[kept]['select_progress']:.2f}, "
                  if rollouts else "")
        print(f"train NLL {log[0]['train_nll']:.3f} -> {log[-1]['train_nll']:.3f}, valid NLL {log[-1]['valid_nll']:.3f}; "
              f"kept epoch {kept} ({chosen}valid NLL {log[kept]['valid_nll']:.3f})")
    probe.close()

    act = Actor(policy, action_dim, gripper_dims, config.binary_gripper)
    if config.videos and not list(evaluation.glob("rollout_*.gif")):
        save_videos(evaluation, config, env_kwargs, act)
    if metrics_file.exists():
        return json.loads(metrics_file.read_text())
    if config.eval_episodes == 0:
        return None
    started = time.time()
    if config.ray:
        from .cluster import evaluate_all

        results = evaluate_all(config, act, env_kwargs, config.ray)
    else:
        results = evaluate(config.task, env_kwargs, act, config.eval_episodes, config.workers, config.seed)
    write_csv(evaluation / "episodes.csv", results)
    successes = sum(r["success"] for r in results)
    low, high = wilson(successes, len(results))
    metrics = {
        "args": asdict(config),
        "segmentation": segmentation,
        "data": data,
        "test": test,  # the test set's fingerprint, when the evaluation ran on it
        "machine": machine(),
        "episodes": len(results),
        "success_rate": successes / len(results),
        "success_ci95": [low, high],
        "mean_subgoals_reached": float(np.mean([r["subgoals"] for r in results])),
        "mean_subtasks_done": float(np.mean([r["progress"] for r in results])),
        "mean_length": float(np.mean([r["length"] for r in results])),
        "episodes_per_min": len(results) / (time.time() - started) * 60,
    }
    write_json(metrics_file, metrics)
    print(f"{config.goals}: success {successes}/{len(results)} ({metrics['success_rate']:.0%}, "
          f"95% CI {low:.2f}-{high:.2f}), sub-goals reached {metrics['mean_subgoals_reached']:.2f}, "
          f"sub-tasks done {metrics['mean_subtasks_done']:.2f}; {evaluation}")
    return metrics
