"""Evaluating a cloned policy by rollouts through ``gym.make("GazeGoal-<Task>")`` on initial states
it never saw: held-out demos for ``goal_source="demo"`` (with or without goals), fresh seeds for
the learned sources, one reset seed per episode; GIFs and Rerun recordings of the first episodes.

Episodes run on independent workers (:class:`Rollouts`): each runs whole episodes in its own env
with its own copy of the policy, one observation at a time, and takes the next episode index as
it becomes free; the results come back ordered by episode. An episode then depends on its index
and its policy alone, not on the number of workers nor on the episodes a worker ran before it (a
batched forward pass rounds otherwise than a single one, and contact can turn that rounding into
another outcome).
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.forkserver
import pickle
import queue
import threading
import traceback
from contextlib import suppress
from multiprocessing.connection import wait
from pathlib import Path

import gymnasium as gym
from tqdm import tqdm

from gazegoal import env_id
from gazegoal.envs.base import CONTROL_FREQ

from .actor import Actor
from .config import TrainConfig


def start_worker_server() -> None:
    """Start the forkserver that evaluation workers fork from, importing torch, robosuite and this
    module before any worker asks for it, so that a worker forks with them loaded (its env still
    builds on its own): a cold worker imports them itself, 5-7 s that one core spends while the
    other already runs episodes. Call it early (a run does, before its data stages); it returns at
    once, the imports run beside the caller, and later calls do nothing."""
    multiprocessing.set_forkserver_preload(["gazegoal", __name__])
    multiprocessing.forkserver.ensure_running()


def episode_seed(seed: int, episode: int) -> int:
    """The reset seed of evaluation episode ``episode`` (videos show the first episodes)."""
    return 10_000 + seed * 1000 + episode


def rollout_kwargs(config: TrainConfig, **where) -> dict:
    """``gym.make`` keywords of a run's rollouts: its goals (:attr:`TrainConfig.goal_spec`), physics
    loop and step limit (None: the task's registered one), and ``where`` they start (dataset, demos,
    placements), or another ``goal``."""
    return dict(goal=config.goal_spec, control_loop=config.control_loop, max_episode_steps=config.max_steps or None) | where


def eval_env_kwargs(config: TrainConfig, train: list[str], valid: list[str]) -> dict:
    """``gym.make`` keywords of the evaluation env in the configuration's region: goals of held-out
    demos (the region's test set when the validation demos chose the checkpoint or lie in another
    region, :attr:`TrainConfig.uses_test_set`), or a predictor fitted on the training demos, from
    fresh placements drawn in the region, from the region's test-set states or from the validation
    demos' (``--learned-starts``).
    A sub-goal not reached within its demo segment's length plus ``goal_slack`` steps is passed over
    (the fixed scheme moves on every H steps)."""
    mid = {"start_subtask": config.start_subtask} if config.start_subtask else {}
    if config.goal_source == "demo":
        if config.uses_test_set:
            return rollout_kwargs(config, dataset=config.eval_test_dataset, demos=None, **mid)
        return rollout_kwargs(config, dataset=config.dataset, demos=valid, **mid)
    if config.uses_test_set:
        return rollout_kwargs(config, dataset=config.dataset, demos=train, starts=config.eval_test_dataset, **mid)
    if config.learned_starts == "validation":
        return rollout_kwargs(config, dataset=config.dataset, demos=train, starts=config.dataset, start_demos=valid)
    return rollout_kwargs(config, dataset=config.dataset, demos=train, placements=config.eval_region)


def play(env: gym.Env, act: Actor, seed: int, episode: int, frames: list | None = None,
         steps: list | None = None) -> dict:
    """Episode ``episode`` of ``act`` in ``env``, the policy seeing one observation at a time: its
    index, reset seed, success, sub-tasks done in the physics (``progress``), sub-goals reached and
    length; the demo it started from (``demo``, empty for fresh placements) and the sub-task it started
    at (``start_subtask``, 0 but for mid-task starts); the rendered frames
    appended to ``frames`` and the ``(obs, info)`` of the reset and of every step to ``steps``, when given."""
    obs, info = env.reset(seed=episode_seed(seed, episode))
    demo, start_subtask = info.get("demo", ""), info.get("start_subtask", 0)
    act.reset()
    if frames is not None:
        frames.append(env.render())
    if steps is not None:
        steps.append((obs, info))
    length, done = 0, False
    while not done:
        obs, _, terminated, truncated, info = env.step(act({k: v[None] for k, v in obs.items()})[0])
        if frames is not None:
            frames.append(env.render())
        if steps is not None:
            steps.append((obs, info))
        length, done = length + 1, terminated or truncated
    return {"episode": episode, "seed": episode_seed(seed, episode), "success": bool(info["success"]),
            "progress": int(info["progress"]), "subgoals": int(info["subgoals_reached"]), "length": length,
            "demo": demo, "start_subtask": start_subtask}


def evaluate(task: str, env_kwargs: dict, act: Actor, episodes: int, workers: int, seed: int = 0,
             start: int = 0) -> list[dict]:
    """:func:`play` of episodes ``start`` .. ``start + episodes - 1`` on ``min(workers, episodes)``
    workers (one per core): the same episodes whatever the number of workers, and a range
    evaluated alone gives the very episodes of the whole (how evaluation chunks on Ray match a
    local evaluation)."""
    with Rollouts(task, env_kwargs, min(workers, episodes)) as rollouts:
        return rollouts(act, episodes, seed, start)


class Rollouts:
    """``workers`` envs of ``gym.make("GazeGoal-<task>", **env_kwargs)``: this process's own and one
    in each of ``workers - 1`` processes, which keep theirs from one call to the next (rollout
    selection starts them once per training); ``rollouts(act, episodes, seed, start)`` is
    :func:`evaluate` on them. Close it (or use ``with``) when done.

    The processes start by forkserver (an EGL context does not survive a fork, nor may an HDF5
    file open here be inherited) and build their env while this process already runs episodes.
    Each call sends every worker its own copy of ``act``; the episode indices are taken from one
    shared counter, so no worker holds an episode another could run, and a call ends with its
    last episode, not with the start-up of a worker that had none left to take."""

    def __init__(self, task: str, env_kwargs: dict, workers: int):
        if workers < 1:
            raise ValueError(f"workers: expected an integer >= 1, got {workers}")
        if workers > 1:
            start_worker_server()
        self.env = gym.make(env_id(task), **env_kwargs)
        context = multiprocessing.get_context("forkserver")
        self.shared = context.Array("q", 2)  # the current call's number and its next episode index
        self.conns, self.processes, self.outboxes, self.posters, self.waiting = [], [], [], [], set()
        for _ in range(workers - 1):
            conn, theirs = context.Pipe()
            process = context.Process(target=_serve, args=(theirs, self.shared, task, env_kwargs), daemon=True)
            process.start()
            theirs.close()  # theirs alone, so that a worker's death reads as the end of its pipe
            outbox = queue.SimpleQueue()
            poster = threading.Thread(target=_post, args=(conn, outbox), daemon=True)
            poster.start()
            self.conns.append(conn)
            self.processes.append(process)
            self.outboxes.append(outbox)
            self.posters.append(poster)

    def __call__(self, act: Actor, episodes: int, seed: int = 0, start: int = 0, desc: str = "evaluate") -> list[dict]:
        with self.shared.get_lock():
            self.shared[0] += 1
            self.shared[1] = start
        call, end = self.shared[0], start + episodes
        self.waiting = set(self.conns)  # until the call ends: then those still starting, which close() stops
        # pickled here, not by multiprocessing, whose torch reducers would move the policy's tensors into
        # shared memory (training goes on in them) and refuse a trained policy's cached activations
        message = pickle.dumps((call, act, seed, end)) if self.outboxes else b""
        for outbox in self.outboxes:
            outbox.put(message)
        results = {}
        bar = tqdm(total=episodes, desc=desc, unit="episode", leave=desc == "evaluate")
        while (episode := _take(self.shared, call, end)) is not None:
            results[episode] = play(self.env, act, seed, episode)
            bar.update(1)
            self._receive(call, results, bar, timeout=0)
        while len(results) < episodes:
            self._receive(call, results, bar, timeout=None)
        bar.close()
        return [results[i] for i in range(start, end)]

    def _receive(self, call: int, results: dict, bar: tqdm, timeout: float | None) -> None:
        """The episodes the workers sent of call ``call``; a worker that has none left to take is
        no longer waited for."""
        for conn in wait(self.conns, timeout):
            try:
                message = conn.recv()
            except (EOFError, ConnectionError):  # its end of the pipe closed: the process is gone
                process = self.processes[self.conns.index(conn)]
                process.join()
                raise RuntimeError(f"an evaluation worker died (exit code {process.exitcode})") from None
            if isinstance(message, str):
                raise RuntimeError(f"an evaluation worker failed:\n{message}")
            sent, result = message
            if sent == call and result is None:
                self.waiting.discard(conn)
            elif sent == call:
                results[result["episode"]] = result
                bar.update(1)

    def close(self) -> None:
        for conn, process, outbox, poster in zip(self.conns, self.processes, self.outboxes, self.posters):
            if conn in self.waiting:  # still starting, or a call failed: what it would do is wanted by nobody
                process.terminate()
            outbox.put(pickle.dumps(None))  # between calls a worker waits for the next: None ends it
            outbox.put(None)
            process.join()
            poster.join()
            conn.close()
        self.env.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _post(conn, outbox: queue.SimpleQueue) -> None:
    """Sends a worker what is put in ``outbox``, in order, until None: a call's policy is more than
    a pipe holds, and the worker reads it only once its env is up, which this process does not wait for."""
    while (message := outbox.get()) is not None:
        with suppress(OSError):  # a worker that is gone has said why, or is stopped: read in _receive
            conn.send_bytes(message)


def _take(shared, call: int, end: int) -> int | None:
    """The next episode index of call ``call``; None once every one is taken, or the call is over."""
    with shared.get_lock():
        episode = shared[1]
        if shared[0] != call or episode >= end:
            return None
        shared[1] = episode + 1
        return episode


def _serve(conn, shared, task: str, env_kwargs: dict) -> None:
    """A worker process: per call ``(call, act, seed, end)``, :func:`play` of the indices it takes,
    each result sent as ``(call, result)`` as it ends, then ``(call, None)``; its error's traceback
    (a str) instead if one fails."""
    import torch

    torch.set_num_threads(1)  # one core per worker; run() holds this process's policy to one thread too
    try:
        env = gym.make(env_id(task), **env_kwargs)
        while (message := pickle.loads(conn.recv_bytes())) is not None:
            call, act, seed, end = message
            while (episode := _take(shared, call, end)) is not None:
                conn.send((call, play(env, act, seed, episode)))
            conn.send((call, None))
        env.close()
    except EOFError:
        pass  # the evaluating process is gone: nobody to answer
    except Exception:
        conn.send(traceback.format_exc())


def save_videos(folder: Path, config: TrainConfig, env_kwargs: dict, act: Actor) -> None:
    """GIFs of the first ``config.videos`` evaluation episodes from the left head camera."""
    from PIL import Image

    env = gym.make(env_id(config.task), render_mode="rgb_array", image_size=(240, 135), **env_kwargs)
    for i in tqdm(range(config.videos), desc="videos", unit="episode"):
        frames = []
        outcome = "success" if play(env, act, config.seed, i, frames)["success"] else "failure"
        Image.fromarray(frames[0]).save(folder / f"rollout_{i}_{outcome}.gif", save_all=True, loop=0,
                                        duration=1000 // CONTROL_FREQ,
                                        append_images=[Image.fromarray(f) for f in frames[1:]])
    env.close()


def save_recordings(folder: Path, config: TrainConfig, env_kwargs: dict, act: Actor, episodes: list[int]) -> None:
    """Rerun recordings (:func:`gazegoal.view.write_rollout`) of evaluation episodes ``episodes``,
    named as their GIFs (``rollout_<i>_<outcome>.rrd``)."""
    from gazegoal.view import RolloutView, goal_names, write_rollout

    env = gym.make(env_id(config.task), **env_kwargs)
    inner = env.unwrapped.observation_space  # the task's own keys, which the goal vector concatenates
    keys = env.get_wrapper_attr("space").keys
    names = goal_names(keys, [inner[k].shape[-1] for k in keys])
    for i in tqdm(episodes, desc="recordings", unit="episode"):
        steps = []
        play(env, act, config.seed, i, steps=steps)
        view = RolloutView.from_steps(f"rollout_{i}", CONTROL_FREQ, names, steps)
        write_rollout(folder / f"rollout_{i}_{'success' if view.success else 'failure'}.rrd", view,
                      f"{folder.parent.name}/{folder.name}: episode {i}")
    env.close()
