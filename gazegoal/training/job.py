"""The whole job of one configuration, each stage skipped when its output exists and matches:

1. collect the task's demos (states only) and segment them from gaze (position only);
2. split demos into train/valid (robomimic's ``mask/train`` and ``mask/valid``) and relabel every
   step with its goal under the configuration's scheme;
3. train the policy (:mod:`.policy`), keeping the epoch whose rollouts from the validation demos'
   placements succeed most (:mod:`.selection`) or the one with the best validation NLL;
4. evaluate it by rollouts on unseen initial states (:mod:`.rollouts`, or in chunks on Ray:
   :mod:`.cluster`) in each placement region of ``--eval-placements``: fresh placements from the
   region for learned goals, for demo goals the region's test set (collected apart) when rollouts
   chose the checkpoint or the region is not the training one; into the region's evaluation
   folder: ``metrics.json`` and one row per episode in ``episodes.csv``, both naming the region and
   its distance from the training region.
"""

from __future__ import annotations

import json
import time
from contextlib import nullcontext
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from gazegoal import env_id
from gazegoal.data.files import write_atomic, write_csv, write_json
from gazegoal.envs.placements import region
from gazegoal.envs.tasks import task_class
from gazegoal.goals.episodes import goal_image_embed
from gazegoal.segmentation.features import import_before_rendering

from .actor import Actor
from .config import TrainConfig
from .data import demo_names, ensure_dataset, ensure_images, ensure_segmentation, ensure_test_dataset, relabel, split
from .policy import fit, load_policy, make_policy
from .rollouts import eval_env_kwargs, evaluate, save_recordings, save_videos, start_worker_server
from .runs import data_digest, evaluation_folder, machine, run_folder
from .selection import RolloutSelection, selection_env_kwargs
from .success import wilson


# an evaluation's episodes.csv: the columns as they were added, each after those of older files,
# which their readers know (the region's since 2026-12-23, then the start demo's, then the start sub-task's)
EPISODE_COLUMNS = ("episode", "seed", "success", "progress", "subgoals", "length", "region", "distance",
                   "distance_unit", "demo", "start_subtask")


@dataclass(frozen=True)
class Stages:
    """What :func:`prepare` made ready for a run: its dataset, segmentation, split and folder."""

    path: Path
    segmentation: dict
    train: list[str]
    valid: list[str]
    data: dict
    run_dir: Path


@dataclass(frozen=True)
class Evaluation:
    """What :func:`prepare_evaluation` made ready for one region's evaluation of a run: the
    configuration it is run as (``--eval-placements`` that region; :attr:`TrainConfig.evaluated_as`),
    the fingerprint of the test set it runs on (if it runs on one) and its folder."""

    config: TrainConfig
    test: str | None
    folder: Path

    @property
    def metrics_file(self) -> Path:
        return self.folder / "metrics.json"

    @property
    def videos_missing(self) -> bool:
        return bool(self.config.videos) and not list(self.folder.glob("rollout_*.gif"))

    @property
    def recordings_missing(self) -> list[int]:
        """The first ``--rerun`` episodes without a recording (a larger ``--rerun`` adds the others)."""
        return [i for i in range(self.config.rerun) if not list(self.folder.glob(f"rollout_{i}_*.rrd"))]


def run(config: TrainConfig) -> list[dict]:
    """Train (or load) the configuration's policy and evaluate it in each region of
    ``--eval-placements``; returns each evaluation's metrics in that order (read back where that
    evaluation exists), none with ``eval_episodes=0``."""
    if config.ray:  # an unreachable cluster is named before anything is trained (and before seeding)
        from .cluster import connect

        connect(config.ray)
    elif config.workers > 1:  # the evaluation's and selection's workers, imported while the data stages run
        start_worker_server()
    seed(config)
    stages = prepare(config)
    # every region's test set and folder before training: a test set that is refused stops the run untrained
    evaluations = [prepare_evaluation(at, stages) for at in config.in_regions()]
    if all(e.metrics_file.exists() and not e.videos_missing and not e.recordings_missing for e in evaluations):
        return [json.loads(e.metrics_file.read_text()) for e in evaluations]  # neither env nor policy is needed
    act = train_or_load(config, stages)
    return [metrics for e in evaluations if (metrics := evaluate_in_region(e, stages, act)) is not None]


def seed(config: TrainConfig) -> None:
    """Seed torch and numpy; one torch thread, and the imports that must come before rendering."""
    torch.manual_seed(config.seed)
    # a 256x256 MLP gains little from a second thread, and torch's spinning threads slow ~100x
    # when the evaluation workers or another job hold the cores
    torch.set_num_threads(1)
    np.random.seed(config.seed)
    if config.goal_images != "none":  # rendering a dataset opens an EGL context
        import_before_rendering(clip=config.goal_images == "clip")


def prepare(config: TrainConfig) -> Stages:
    """The dataset stages (collect, segment, images, the split) and the run's folder."""
    path = ensure_dataset(config)
    segmentation = ensure_segmentation(path)
    if config.goal_images != "none":
        ensure_images(path, config.image_size)
    train, valid = split(path, config.valid_fraction)
    data = data_digest(path, train, valid)
    return Stages(path, segmentation, train, valid, data, run_folder(config, data, segmentation))


def prepare_evaluation(config: TrainConfig, stages: Stages) -> Evaluation:
    """The test set of the evaluation in ``config``'s one region (when it runs on one) and its folder,
    both of the configuration it is evaluated as (:attr:`TrainConfig.evaluated_as`)."""
    config = config.evaluated_as
    if config.learned_starts == "validation" and config.eval_episodes > len(stages.valid):
        # an episode starts from validation demo (reset seed mod n), the seeds consecutive: n episodes
        # start from each once, more would count some twice
        raise ValueError(f"--eval-episodes: expected at most {len(stages.valid)} with --learned-starts validation "
                         f"(one episode per validation demo of {stages.path}), got {config.eval_episodes}")
    test = None
    if config.uses_test_set and config.eval_episodes:
        test_path = ensure_test_dataset(config, stages.segmentation)
        if config.goal_images != "none" and config.goal_source == "demo":  # learned goals take its states alone
            ensure_images(test_path, config.image_size)
        test = data_digest(test_path, demo_names(test_path), [])
    folder = evaluation_folder(config, stages.run_dir, test)
    folder.mkdir(parents=True, exist_ok=True)
    return Evaluation(config, test, folder)


def train_or_load(config: TrainConfig, stages: Stages) -> Actor:
    """The run's policy as an actor: loaded where ``policy.zip`` exists, otherwise trained on the
    relabelled training demos with its checkpoint chosen on the validation demos, then saved."""
    # the spaces, from the training set's demos (a test set is collected only for an evaluation)
    probe = gym.make(env_id(config.task), **selection_env_kwargs(config, stages.valid))
    gripper_dims = list(probe.unwrapped.gripper_dims)
    action_dim = probe.action_space.shape[0]
    policy_file = stages.run_dir / "policy.zip"
    if policy_file.exists():
        policy = load_policy(policy_file)
    else:
        policy = train(config, stages, probe, action_dim, gripper_dims)
        write_atomic(policy_file, policy.save)  # last: a run with a policy.zip is a finished one
    probe.close()
    return Actor(policy, action_dim, gripper_dims, config.binary_gripper)


def train(config: TrainConfig, stages: Stages, probe: gym.Env, action_dim: int, gripper_dims: list[int]):
    """Fit a new policy (:func:`.policy.fit`), writing its log and machine beside it."""
    goal = config.goal_spec
    labels = (goal, probe.unwrapped.observation_space, probe.get_wrapper_attr("space"), goal_image_embed(goal),
              config.chunk)
    x_train, y_train = relabel(stages.path, stages.train, *labels)
    x_valid, y_valid = relabel(stages.path, stages.valid, *labels)
    policy = make_policy(probe.observation_space, probe.action_space, config.chunk, config.lr, x_train,
                         relative=config.relative_goal)
    writer = None
    if config.tensorboard:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(stages.run_dir / "tb")
    rollouts = config.select == "rollouts"
    with RolloutSelection(config, stages.valid, action_dim, gripper_dims) if rollouts else nullcontext() as select:
        log, kept = fit(policy, (x_train, y_train), (x_valid, y_valid), epochs=config.epochs,
                        batch_size=config.batch_size, lr=config.lr, goal_noise=config.goal_noise, seed=config.seed,
                        writer=writer, select=select, select_every=config.select_every,
                        lr_schedule=config.lr_schedule, ema=config.ema)
    if writer:
        writer.close()
    write_json(stages.run_dir / "train_log.json", log)
    write_json(stages.run_dir / "machine.json", machine())
    chosen = (f"selection success {log[kept]['select_success']:.0%}, sub-tasks {log[kept]['select_progress']:.2f}, "
              if rollouts else "")
    print(f"train NLL {log[0]['train_nll']:.3f} -> {log[-1]['train_nll']:.3f}, valid NLL {log[-1]['valid_nll']:.3f}; "
          f"kept epoch {kept} ({chosen}valid NLL {log[kept]['valid_nll']:.3f})")
    return policy


def evaluate_in_region(evaluation: Evaluation, stages: Stages, act: Actor) -> dict | None:
    """The videos, recordings and metrics of one region's evaluation of ``act``, each made where
    missing; the metrics (read back where they exist), or None with ``eval_episodes=0``."""
    config = evaluation.config
    env_kwargs = eval_env_kwargs(config, stages.train, stages.valid)
    if evaluation.videos_missing:
        save_videos(evaluation.folder, config, env_kwargs, act)
    if missing := evaluation.recordings_missing:
        save_recordings(evaluation.folder, config, env_kwargs, act, missing)
    if evaluation.metrics_file.exists():
        return json.loads(evaluation.metrics_file.read_text())
    if config.eval_episodes == 0:
        return None
    return evaluate_run(evaluation, stages, act, env_kwargs)


def evaluate_run(evaluation: Evaluation, stages: Stages, act: Actor, env_kwargs: dict) -> dict:
    """Roll out ``act`` on the evaluation's episodes (locally or in chunks on Ray) and write its
    ``episodes.csv`` and ``metrics.json``, each episode and the metrics naming the region and its
    distance from the training region (0 there)."""
    config = evaluation.config
    started = time.time()
    if config.ray:
        from .cluster import evaluate_all

        results = evaluate_all(config, act, env_kwargs, config.ray)
    else:
        results = evaluate(config.task, env_kwargs, act, config.eval_episodes, config.workers, config.seed)
    where = region(task_class(config.task), config.eval_region)
    located = {"region": where.name, "distance": where.distance, "distance_unit": where.unit}
    results = [r | located for r in results]
    write_csv(evaluation.folder / "episodes.csv", results, EPISODE_COLUMNS)
    successes = sum(r["success"] for r in results)
    low, high = wilson(successes, len(results))
    metrics = {
        "args": asdict(config),
        "segmentation": stages.segmentation,
        "data": stages.data,
        "test": evaluation.test,  # the test set's fingerprint, when the evaluation ran on it
        "machine": machine(),
        "episodes": len(results),
        "success_rate": successes / len(results),
        "success_ci95": [low, high],
        "mean_subgoals_reached": float(np.mean([r["subgoals"] for r in results])),
        "mean_subtasks_done": float(np.mean([r["progress"] for r in results])),
        "mean_length": float(np.mean([r["length"] for r in results])),
        "episodes_per_min": len(results) / (time.time() - started) * 60,
        **located,
    }
    write_json(evaluation.metrics_file, metrics)
    print(f"{config.goals}: success {successes}/{len(results)} ({metrics['success_rate']:.0%}, "
          f"95% CI {low:.2f}-{high:.2f}), sub-goals reached {metrics['mean_subgoals_reached']:.2f}, "
          f"sub-tasks done {metrics['mean_subtasks_done']:.2f}; {evaluation.folder}")
    return metrics


def run_all(configs: list[TrainConfig], address: str) -> list[list[dict]]:
    """:func:`run` of every configuration, one Ray task each (:mod:`.cluster`); their metrics."""
    from .cluster import connect, gather

    ray = connect(address)
    remote = ray.remote(run)
    # a worker's working directory is not the driver's: paths travel absolute; a run is one task,
    # its evaluation is not split again (nested tasks would wait for the CPUs their parents hold)
    configs = [replace(c, dataset=str(Path(c.dataset).resolve()), test_dataset=str(Path(c.test_dataset).resolve()),
                       out=str(Path(c.out).resolve()), ray="") for c in configs]
    futures = [remote.options(num_cpus=config.workers).remote(config) for config in configs]
    return gather(ray, futures, "runs", "run")
