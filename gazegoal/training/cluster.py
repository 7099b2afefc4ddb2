"""Runs and evaluation chunks as Ray tasks, for studies that outgrow one machine.

A study started here can be finished on a cluster and the other way round: a task runs the very
code a local call runs (:func:`~gazegoal.training.job.run` for a whole run, through
:func:`~gazegoal.training.job.run_all`; :func:`evaluate` for a range of evaluation episodes), writes into the same run folders under the same names, and skips
what is already there. A run asks Ray for ``workers`` CPUs (its selection and evaluation workers),
an evaluation chunk for one (its episodes run in the task's own process); no GPU, since the policy
is a 256x256 MLP trained on the CPU. Every node needs the package installed and the datasets and
run folders on a shared filesystem (docs/cluster.md).

``address`` is ``"local"`` (start Ray on this machine's cores) or what ``ray.init`` joins: ``"auto"``
(the cluster this node belongs to), ``"HOST:6379"`` or ``"ray://HOST:10001"``.
"""

from __future__ import annotations

import os
import socket
from pathlib import Path

from tqdm import tqdm

from .actor import Actor
from .config import RAY_ADDRESSES, TrainConfig

# episodes per evaluation task: long enough that starting a task's env (a few seconds) is a small
# part of it, short enough that a 50-episode evaluation spreads over a few CPUs
EPISODES_PER_TASK = 10
# seconds a cluster's address has to answer: where nothing does, ray.init retries for minutes
CONNECT_TIMEOUT = 5


def connect(address: str):
    """Join (or start) the Ray cluster ``address``; returns the ``ray`` module."""
    try:
        import ray
    except ImportError:
        raise ValueError("--ray: needs the ray package: pip install -e '.[ray]'") from None
    if not ray.is_initialized():
        # the workers render with the backend robosuite settled on here at import (egl, unless osmesa or glx was asked)
        runtime_env = {"env_vars": {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}}
        try:
            if address == "local":
                ray.init(runtime_env=runtime_env, include_dashboard=False, log_to_driver=False)
            else:
                _answers(address)
                ray.init(address=address, runtime_env=runtime_env, log_to_driver=False)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise ValueError(f"--ray {address}: cannot join a Ray cluster there ({str(exc).splitlines()[0]}); "
                             f"expected local or a cluster's address ({', '.join(RAY_ADDRESSES)})") from None
    return ray


def _answers(address: str) -> None:
    """A ``HOST:PORT`` (or ``ray://HOST:PORT``) address takes a TCP connection within
    :data:`CONNECT_TIMEOUT`; other addresses (``auto``) are left to Ray."""
    host, colon, port = address.removeprefix("ray://").rpartition(":")
    if not colon or not port.isdigit():
        return
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=CONNECT_TIMEOUT).close()
    except OSError as exc:
        raise ConnectionError(f"nothing answers at {host}:{port} within {CONNECT_TIMEOUT} s: {exc}") from None


def gather(ray, futures: list, desc: str, unit: str) -> list:
    """The futures' results in order, with a progress bar as they finish."""
    pending, bar = list(futures), tqdm(total=len(futures), desc=desc, unit=unit)
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        bar.update(len(done))
    bar.close()
    try:
        return ray.get(futures)
    except ray.exceptions.RayTaskError as exc:  # the task's own error, not the remote traceback around it
        raise exc.cause from None


def _evaluate_range(config: TrainConfig, act: Actor, env_kwargs: dict, start: int, episodes: int) -> list[dict]:
    import torch

    from .rollouts import evaluate

    torch.set_num_threads(1)  # as run() and the evaluation workers do: the task holds one CPU
    return evaluate(config.task, env_kwargs, act, episodes, 1, config.seed, start=start)


def evaluate_all(config: TrainConfig, act: Actor, env_kwargs: dict, address: str) -> list[dict]:
    """The configuration's evaluation episodes of ``act`` in chunks of :data:`EPISODES_PER_TASK`, one
    Ray task of one CPU each (the actor travels through Ray's object store): the episodes of a
    local evaluation, which do not depend on the workers that run them."""
    ray = connect(address)
    remote = ray.remote(_evaluate_range)
    # a worker's working directory is not the driver's
    env_kwargs = {**env_kwargs, **{k: str(Path(v).resolve()) for k, v in env_kwargs.items() if k in ("dataset", "starts")}}
    shared = ray.put(act)
    starts = range(0, config.eval_episodes, EPISODES_PER_TASK)
    futures = [remote.options(num_cpus=1).remote(
        config, shared, env_kwargs, start, min(EPISODES_PER_TASK, config.eval_episodes - start)) for start in starts]
    return [episode for chunk in gather(ray, futures, "evaluate", "chunk") for episode in chunk]
