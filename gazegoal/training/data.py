"""The data of a training run: the dataset stages, each skipped when its output exists (collect,
segment, the test set, render, split), and the demos as tensors (every step relabelled with its goal)."""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from gazegoal.data.dataset import (IMAGE_KEYS, DatasetError, action_labels, demo_keys, open_dataset, require_demos,
                                   split_demos, write_boundaries)
from gazegoal.envs.placements import TRAIN
from gazegoal.goals.episodes import attach_goal_images, load_episodes
from gazegoal.goals.schemes import GoalSpec, boundaries_from_subtask, goal_indices, perturb_boundaries
from gazegoal.segmentation.operators import preset_mismatch
from gazegoal.segmentation.pipeline import segment_dataset
from gazegoal.segmentation.segment import Segmentation, SegmenterConfig

from .config import TEST_SEED, TrainConfig, default_dataset, default_test_dataset, region_test_dataset

log = logging.getLogger(__name__)


def _check_recorded(f, path: Path, task: str, flag: str, placements: str) -> None:
    """A found dataset (``f``, open, read from ``path``) holds ``task`` demos drawn from the region
    ``placements``; a warning when another operator recorded them."""
    found = str(f["data"].attrs.get("task", ""))
    if found != task:
        raise DatasetError(f"{flag} {path} holds {found or 'unknown'} demos, not --task {task}")
    drawn = str(f["data"].attrs.get("placements", TRAIN))  # files from before regions: the training region's
    if drawn != placements:
        raise DatasetError(f"{flag} {path} holds demos from placements {drawn}, expected {placements}")
    mismatch = preset_mismatch(f, path)
    if mismatch:
        log.warning(mismatch)


def _ensure_collected(config: TrainConfig, path: Path, demos: int, seed: int, flag: str, default: str,
                      placements: str) -> None:
    """``path`` holds ``demos`` demos of the run's task drawn from the region ``placements``: found,
    collected from ``seed`` when missing, and resumed from its own first seed and image size when it
    is the run's default file cut short (a killed collection keeps the demos it finished, and the
    seeds run in order, so the resumed file is the one an uninterrupted collection writes). A
    dataset a user named is taken as it is."""
    from gazegoal.envs.recorder import collect

    own = path.resolve() == Path(default).resolve()
    image_size = None  # states only; images are rendered from them when a run needs them
    if path.exists():
        with open_dataset(path) as f:
            _check_recorded(f, path, config.task, flag, placements)
            held = len(demo_keys(f))
            if not own or held >= demos:
                return
            seed = int(f["data"].attrs["seed"])
            image_size = json.loads(f["data"].attrs.get("image_size", "null"))  # set once its demos are rendered
        log.warning("%s holds %d of its %d demos (an interrupted collection): resuming it", path, held, demos)
    elif not path.parent.is_dir() and not own:
        raise DatasetError(f"{flag} {path}: no such dataset, and no folder {path.parent} to collect one into")
    path.parent.mkdir(parents=True, exist_ok=True)
    # the file depends on the seeds alone, never on the workers: as many as there are cores
    collect(config.task, demos=demos, seed=seed, out=path, workers=min(config.workers, os.cpu_count() or 1),
            action_noise=config.action_noise, image_size=tuple(image_size) if image_size else None,
            resume=path.exists(), placements=placements, control_loop=config.control_loop)


def ensure_dataset(config: TrainConfig) -> Path:
    """The run's dataset, collected (seed ``config.seed``) when it does not exist or resumed when the
    default file was cut short; its demos are the training region's, which evaluations measure
    their distance from."""
    path = Path(config.dataset)
    default = default_dataset(config.task, config.demos, config.control_loop)
    _ensure_collected(config, path, config.demos, config.seed, "--dataset", default, TRAIN)
    return path


def segmentation_params(path: Path) -> list[dict | None]:
    """Per demo, the segmenter parameters of its stored boundaries (None where it has none)."""
    with open_dataset(path) as f:
        groups = [f["data"][k] for k in demo_keys(f)]
        return [json.loads(g["subtask_boundaries"].attrs["params"]) if "subtask_boundaries" in g else None
                for g in groups]


def ensure_segmentation(path: Path) -> dict:
    """Segment the demos from gaze unless every demo already has boundaries; returns the
    segmenter's parameters. An existing segmentation is kept whatever its parameters, so one made
    with ``gazegoal segment --window 5`` (or without refinement) is what the policy trains on.
    Position only: CLIP weights need the model hub."""
    stored = segmentation_params(path)
    if None not in stored and all(params == stored[0] for params in stored):
        return stored[0]
    config = SegmenterConfig(use_feat=False)
    print(segment_dataset(path, config, write=True).summary())
    return config.to_dict()


def write_perturbed_oracle(path: Path, shift: int = 0, count: int = 0) -> dict:
    """Store every demo's true sub-task boundaries, perturbed (:func:`~gazegoal.goals.schemes.perturb_boundaries`),
    as its segmentation: the dose-response study's segmentations of known error, which gaze goals
    then train on. Returns the parameters stored with them (and naming the runs)."""
    params = {"oracle": {"shift": shift, "count": count}}
    with open_dataset(path) as f:
        truth = {k: boundaries_from_subtask(np.asarray(f["data"][k]["subtask"])) for k in demo_keys(f)}
    write_boundaries(path, {k: Segmentation(perturb_boundaries(b, shift, count), np.nan, np.nan)
                            for k, b in truth.items()}, params)
    return params


def demo_names(path: Path) -> list[str]:
    with open_dataset(path) as f:
        return demo_keys(f)


def demo_seeds(path: Path) -> dict[str, int]:
    """The collection seed of each of a dataset's demos, in the file's order: one seed, one placement."""
    with open_dataset(path) as f:
        return {k: int(f["data"][k].attrs["seed"]) for k in demo_keys(f)}


def ensure_test_dataset(config: TrainConfig, segmentation: dict) -> Path:
    """The test set of the evaluation's region (:attr:`~.config.TrainConfig.eval_test_dataset`) that
    demo goals are evaluated on: ``--test-demos`` demos drawn from the region, collected from seed
    :data:`~.config.TEST_SEED` when missing (resumed when the default file was cut short), never
    sharing a seed with the training set, and segmented with the training set's segmenter
    parameters. Outside the training region a shared seed would still be a shared placement in
    part: a region draws what it does not move as the training region does from the same seed."""
    path = Path(config.eval_test_dataset)
    default = region_test_dataset(default_test_dataset(config.task, config.test_demos, config.control_loop),
                                  config.eval_region)
    _ensure_collected(config, path, config.test_demos, TEST_SEED, "--test-dataset", default, config.eval_region)
    shared = set(demo_seeds(path).values()) & set(demo_seeds(Path(config.dataset)).values())
    if shared:
        raise DatasetError(f"--test-dataset {path} shares demo seeds with --dataset {config.dataset} (seed "
                           f"{min(shared)}, {len(shared)} in all): a test set must start from placements training never saw")
    if any(params != segmentation for params in segmentation_params(path)):
        if "oracle" in segmentation:  # a dose-response run's: the test demos' own true boundaries, perturbed alike
            write_perturbed_oracle(path, **segmentation["oracle"])
        else:
            print(segment_dataset(path, SegmenterConfig.from_dict(segmentation), write=True).summary())
    return path


def ensure_images(path: Path, size: str) -> None:
    from gazegoal.constants import parse_size
    from gazegoal.envs.recorder import render_dataset

    with open_dataset(path) as f:
        if all(IMAGE_KEYS[0] in f["data"][k] for k in demo_keys(f)):
            return
    render_dataset(path, parse_size(size))


def split(path: Path, fraction: float) -> tuple[list[str], list[str]]:
    """The train and validation demos of a run: the dataset's split of ``fraction``
    (:func:`~gazegoal.data.dataset.split_demos`, seeded by the dataset rather than the run, so every run
    on a dataset shares one split). It is computed, never written: other runs may be reading the file."""
    with open_dataset(path) as f:
        train, valid = split_demos(require_demos(f, path), fraction)
    if not train:  # the split holds at least one demo out
        raise DatasetError(f"{path} holds {len(valid)} demo(s), all held out for validation at --valid-fraction "
                           f"{fraction}: training needs at least one more (collect more demos)")
    return train, valid


def relabel(path: Path, names: list[str], goal: GoalSpec, obs_space: gym.spaces.Dict, space, embed=None,
            chunk: int = 1) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
    """Dict observations (observation, achieved_goal, desired_goal[, desired_goal_image]) of every
    step under ``goal``'s scheme, and its next ``chunk`` actions flattened (the last action repeated
    past a demo's end); ``embed`` maps goal frames to image goals
    (:func:`~gazegoal.goals.episodes.goal_image_embed`)."""
    scheme, horizon = goal.goals, goal.horizon
    episodes, skipped = load_episodes(path, space, scheme if scheme != "none" else "final", names=names)
    if skipped:
        log.warning("%s: skipped %d demos with an invalid segmentation", path, skipped)
    if goal.images is not None:
        attach_goal_images(path, episodes, scheme, goal.images, horizon, embed)
    obs, achieved, desired, images, actions = [], [], [], [], []
    with open_dataset(path) as f:
        for episode in episodes:
            group = f["data"][episode.name]
            missing = [k for k in obs_space.spaces if f"obs/{k}" not in group]
            if missing:
                raise DatasetError(f"{path}: data/{episode.name} has no obs/{missing[0]} of the policy's "
                                   f"observation; it was recorded by an older version: collect it again")
            raw = {k: np.asarray(group[f"obs/{k}"], dtype=np.float32) for k in obs_space.spaces}
            flat = np.stack([gym.spaces.flatten(obs_space, {k: v[t] for k, v in raw.items()}) for t in range(len(episode))])
            obs.append(flat)
            achieved.append(episode.goals)
            if scheme == "none":
                desired.append(np.zeros_like(episode.goals))
            else:
                index = goal_indices(scheme, len(episode), episode.boundaries, horizon)
                desired.append(episode.goals[index])
                if episode.images is not None:
                    images.append(np.stack([episode.images[i] for i in index.tolist()]))
            demo_actions = np.asarray(group[action_labels(group)], dtype=np.float32)
            ahead = np.minimum(np.arange(len(demo_actions))[:, None] + np.arange(chunk), len(demo_actions) - 1)
            actions.append(demo_actions[ahead].reshape(len(demo_actions), -1))
    cat = lambda xs: torch.as_tensor(np.concatenate(xs))  # noqa: E731
    inputs = {"observation": cat(obs), "achieved_goal": cat(achieved), "desired_goal": cat(desired)}
    if images:
        inputs["desired_goal_image"] = cat(images)
    return inputs, cat(actions)
