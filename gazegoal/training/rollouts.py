"""Evaluating a cloned policy by rollouts through ``gym.make("GazeGoal-<Task>")`` on initial states
it never saw: held-out demos for ``goal_source="demo"`` (with or without goals), fresh seeds for
the learned sources, in a vector env with one reset seed per episode; GIFs of the first episodes."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
from tqdm import tqdm

from gazegoal import env_id
from gazegoal.envs.base import CONTROL_FREQ

from .actor import Actor
from .config import TrainConfig


def episode_seed(seed: int, episode: int) -> int:
    """The reset seed of evaluation episode ``episode`` (videos show the first episodes)."""
    return 10_000 + seed * 1000 + episode


def rollout_kwargs(config: TrainConfig, **where) -> dict:
    """``gym.make`` keywords of a run's rollouts: its scheme, goal source, slack, physics loop, step
    limit and image goals, and ``where`` they take their demos from (dataset, demos; or another goal source)."""
    kwargs = dict(goals=config.goals, goal_source=config.goal_source, horizon=config.horizon, slack=config.goal_slack,
                  control_loop=config.control_loop) | where
    if config.max_steps:
        kwargs["max_episode_steps"] = config.max_steps
    if config.goal_images != "none":
        kwargs.update(goal_images=config.goal_images, clip_pretrained=config.clip_pretrained)
    return kwargs


def eval_env_kwargs(config: TrainConfig, train: list[str], valid: list[str]) -> dict:
    """``gym.make`` keywords of the evaluation env: goals of held-out demos (the test set's when the
    validation demos chose the checkpoint, :attr:`TrainConfig.uses_test_set`), or a predictor
    fitted on the training demos. A sub-goal not reached within its demo segment's length plus
    ``goal_slack`` steps is passed over (the fixed scheme moves on every H steps)."""
    if config.uses_test_set:
        return rollout_kwargs(config, dataset=config.test_dataset, demos=None)
    return rollout_kwargs(config, dataset=config.dataset, demos=valid if config.goal_source == "demo" else train)


def vector_env(task: str, env_kwargs: dict, n_envs: int) -> gym.vector.VectorEnv:
    """``n_envs`` copies of ``gym.make("GazeGoal-<task>", **env_kwargs)``, one process each when
    more than one, without autoreset: each episode is reset with its own seed, so episode i always
    starts from the same initial state (held-out demo i % n for demo goals) whatever the number of
    workers."""
    make = lambda: gym.make(env_id(task), **env_kwargs)  # noqa: E731
    manual = gym.vector.AutoresetMode.DISABLED
    if n_envs > 1:
        return gym.vector.AsyncVectorEnv([make] * n_envs, context="forkserver", autoreset_mode=manual)
    return gym.vector.SyncVectorEnv([make], autoreset_mode=manual)


def evaluate(task: str, env_kwargs: dict, act: Actor, episodes: int, workers: int, seed: int = 0, start: int = 0,
             n_envs: int | None = None) -> list[dict]:
    """Roll out ``act`` for episodes ``start`` .. ``start + episodes - 1`` in a vector env of
    ``n_envs`` envs (default ``min(workers, episodes)``, one per core): per episode its index,
    reset seed, success, sub-tasks done in the physics (``progress``), sub-goals reached and length.

    An episode's outcome depends on its seed and on the batch size the policy sees (float rounding
    of a batched forward pass), not on which episodes share the batch: a range evaluated alone with
    the same ``n_envs`` gives the same episodes as the whole (how evaluation chunks on Ray match
    a local evaluation)."""
    vec = vector_env(task, env_kwargs, n_envs or min(workers, episodes))
    try:
        return roll_out(vec, act, episodes, seed, start)
    finally:
        vec.close()


def roll_out(vec: gym.vector.VectorEnv, act: Actor, episodes: int, seed: int = 0, start: int = 0,
             desc: str = "evaluate") -> list[dict]:
    """:func:`evaluate` on an open vector env (which stays open for the next call)."""
    n_envs = vec.num_envs
    end = start + episodes
    episode_of = list(range(start, start + n_envs))
    obs, _ = vec.reset(seed=[episode_seed(seed, i) for i in episode_of])
    act.reset()
    results, lengths = {}, np.zeros(n_envs, dtype=int)
    bar = tqdm(total=episodes, desc=desc, unit="episode", leave=desc == "evaluate")
    while len(results) < episodes:
        action = act(obs)
        obs, _, terminated, truncated, info = vec.step(action)
        lengths += 1
        done = np.flatnonzero(terminated | truncated)
        for i in done:
            if episode_of[i] < end and episode_of[i] not in results:
                results[episode_of[i]] = {"episode": episode_of[i], "seed": episode_seed(seed, episode_of[i]),
                                          "success": bool(info["success"][i]), "progress": int(info["progress"][i]),
                                          "subgoals": int(info["subgoals_reached"][i]), "length": int(lengths[i])}
                bar.update(1)
            episode_of[i] = max(episode_of) + 1  # past the last episode, an env idles until the others finish
            lengths[i] = 0
        if len(done) and len(results) < episodes:
            mask = np.zeros(n_envs, dtype=bool)
            mask[done] = True
            obs, _ = vec.reset(seed=[episode_seed(seed, i) for i in episode_of], options={"reset_mask": mask})
            act.reset(mask)
    bar.close()
    return [results[i] for i in range(start, end)]


def save_videos(folder: Path, config: TrainConfig, env_kwargs: dict, act: Actor) -> None:
    """GIFs of the first ``config.videos`` evaluation episodes from the left head camera."""
    from PIL import Image

    env = gym.make(env_id(config.task), render_mode="rgb_array", image_size=(240, 135), **env_kwargs)
    for i in tqdm(range(config.videos), desc="videos", unit="episode"):
        obs, _ = env.reset(seed=episode_seed(config.seed, i))
        act.reset()
        frames, done = [env.render()], False
        while not done:
            obs, _, terminated, truncated, info = env.step(act({k: v[None] for k, v in obs.items()})[0])
            frames.append(env.render())
            done = terminated or truncated
        outcome = "success" if info["success"] else "failure"
        Image.fromarray(frames[0]).save(folder / f"rollout_{i}_{outcome}.gif", save_all=True, loop=0,
                                        duration=1000 // CONTROL_FREQ,
                                        append_images=[Image.fromarray(f) for f in frames[1:]])
    env.close()
