"""Collecting demonstrations: expert hands + oracle eyes, written to the gazegoal HDF5 layout.

Demo ``i`` of a collection with seed ``S`` is attempted with seeds ``S, S+1, ...``; an attempt that
fails the task's success check, or whose simulation goes unstable, is counted and the next seed is
tried. Attempts run in worker processes, but demos are written by the main process in seed order,
so the file depends only on ``--seed`` and ``--demos``, never on ``--workers``.

``action_noise`` (DART, Laskey et al. 2017) perturbs the executed position commands with Gaussian
noise of that std (action units; 1 = 5 cm a step) while the expert, which re-reads the scene every
step, corrects for it. ``actions`` holds what was executed (replaying them from the first state
reproduces the demo); ``expert_actions`` the expert's clean commands, the labels to clone: the
demos then show how to recover from the small errors a cloned policy makes.

``control_loop`` is the loop the physics ran under (:mod:`envs.control`). The lean and stock loops
give robosuite's trajectories bit for bit, so their files are one family and record no loop; the
fast loop's torques equal robosuite's to rounding only, so its demos are other demos (the same for a
seed on one machine, tested) and its file says so (``data`` attribute ``control_loop``).
"""

from __future__ import annotations

import json
import logging
import math
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
import robosuite
from tqdm import tqdm

from gazegoal.data.dataset import (IMAGE_KEYS, IMAGE_SIZE, DatasetError, DatasetInUse, demo_keys, open_dataset,
                                   require_demos, write_demo, writing)
from gazegoal.data.files import no_room, set_aside
from gazegoal.data.machine import numerics, numerics_path, on_pinned_path

from .base import CONTROL_FREQ, NOMINAL_FRAME, POSITION_DIMS
from .control import DEFAULT_LOOP, EXACT_LOOPS, check_loop
from .expert import Expert
from .oracle import GazeOracle, OperatorProfile, operator_profile
from .placements import TRAIN, region
from .tasks import make_task, task_class

log = logging.getLogger(__name__)

MAX_STEPS = 600
DATASET_HEADER = 4096  # bytes of HDF5 metadata per dataset, at most (about 1.1 KB measured)
HEADROOM = 65536  # bytes a demo's write adds besides its datasets: masks, attributes, what closing writes


@dataclass
class Attempt:
    seed: int
    success: bool
    reason: str = ""
    data: dict | None = None
    model_file: str = ""


def start_demo(env, seed: int, profile: OperatorProfile) -> tuple[GazeOracle, list]:
    """The scene of demo ``seed`` reset, its operator's eyes and the hands' plan.

    The plan draws everything it needs from the operator's generator here; the eyes draw from it
    only afterwards, step by step, so gaze noise never changes what the hands do.
    """
    env.rng = np.random.default_rng([seed, 0])  # the scene
    rng = np.random.default_rng([seed, 1])  # the operator
    env.reset()
    env.start_episode()
    oracle = GazeOracle(env, profile, rng)
    return oracle, env.expert_plan(rng, oracle.reach_delays())


def run_episode(env, seed: int, profile: OperatorProfile, images: bool, action_noise: float = 0.0) -> Attempt:
    """One demonstration attempt on an existing environment."""
    noise_rng = np.random.default_rng([seed, 2])
    oracle, plan = start_demo(env, seed, profile)
    expert = Expert(env, plan)
    rec: dict[str, list] = {k: [] for k in ("states", "actions", "expert_actions", "rewards", "subtask",
                                            "gaze_landmark", "gaze_phase")}
    rec["obs/gaze"] = []
    obs = env._get_observations(force_update=True)
    obs_keys = [k for k, v in obs.items() if np.ndim(v) <= 1]  # robosuite squeezes 1-vectors

    def observed(obs: dict) -> dict:
        """What is recorded of an observation (after a forward pass: the cameras see its state)."""
        out = {f"obs/{key}": np.atleast_1d(np.asarray(obs[key], dtype=np.float32)) for key in obs_keys}
        if images:
            out[IMAGE_KEYS[0]], out[IMAGE_KEYS[1]] = env.render_stereo()
        return out

    while not expert.done and len(rec["actions"]) < MAX_STEPS:
        env.sim.forward()  # positions of the state about to be recorded, for eyes and cameras
        rec["states"].append(env.get_state())
        for key, value in observed(obs).items():
            rec.setdefault(key, []).append(value)
        action = expert.act()
        gaze, landmark, phase = oracle.step(expert.subtask)
        rec["subtask"].append(min(expert.subtask, len(env.subtasks) - 1))
        rec["gaze_landmark"].append(landmark)
        rec["gaze_phase"].append(phase)
        rec["obs/gaze"].append(gaze)
        executed = action.copy()
        if action_noise > 0:
            noise = noise_rng.normal(0, action_noise, len(POSITION_DIMS))
            executed[POSITION_DIMS] = np.clip(executed[POSITION_DIMS] + noise, -1, 1)
        obs, reward, _, _ = env.step(executed)
        rec["actions"].append(executed)
        rec["expert_actions"].append(action.astype(np.float32))
        rec["rewards"].append(reward)
        if env.is_unstable():
            return Attempt(seed, False, "unstable simulation")
    if expert.failed or not env._check_success():
        return Attempt(seed, False, "expert failed the task")
    data = {k: np.asarray(v) for k, v in rec.items()}
    # robomimic's next_obs: the observation after each action, the last one after the final action
    env.sim.forward()
    final = {"obs/gaze": oracle.step(expert.subtask)[0]} | observed(obs)
    for key, last in final.items():
        data["next_" + key] = np.concatenate([data[key][1:], np.asarray(last, dtype=data[key].dtype)[None]])
    data["rewards"] = data["rewards"].astype(np.float32)
    data["dones"] = np.zeros(len(data["actions"]), dtype=np.uint8)
    data["dones"][-1] = 1
    return Attempt(seed, True, data=data, model_file=env.sim.model.get_xml())


_WORKER_ENVS: dict = {}  # per process: (task, image size) -> environment, reused across attempts


def _worker_attempt(args) -> Attempt:
    task, seed, profile, image_size, action_noise, control_loop, placements = args
    key = (task, image_size, control_loop, placements)
    if key not in _WORKER_ENVS:
        _WORKER_ENVS[key] = make_task(task, image_size=image_size or IMAGE_SIZE, render_images=image_size is not None,
                                      control_loop=control_loop, placements=placements)
    try:
        return run_episode(_WORKER_ENVS[key], seed, profile, images=image_size is not None, action_noise=action_noise)
    except Exception as exc:  # a MuJoCo error is a failed attempt, not a failed collection
        _WORKER_ENVS.pop(key).close()
        return Attempt(seed, False, f"simulation error: {exc}")


def env_args(task: str, image_size: tuple[int, int], placements: str = TRAIN) -> dict:
    """robomimic's environment metadata: ``EnvUtils.create_env_from_metadata`` rebuilds the task from
    it once ``gazegoal.envs`` is imported (type 1: a robosuite environment, ``robosuite.make(name,
    **env_kwargs)``)."""
    return {"env_name": task, "type": 1, "env_version": robosuite.__version__,
            "env_kwargs": {"image_size": list(image_size), "placements": placements}}


def check_local_workers(workers: int) -> None:
    """Processes run on this machine: 1 to one per core (each env process takes about 450 MB;
    ``--workers 100`` would start a hundred). On Ray a task's workers are its CPUs there."""
    cores = os.cpu_count() or 1
    if not 1 <= workers <= cores:
        raise ValueError(f"--workers: expected 1 to {cores} (the cores here), got {workers}")


def _check_resumable(out: Path, meta: dict) -> None:
    """Before anything is written: ``out`` is a gazegoal dataset collected as ``meta`` says (its
    ``numerics`` too, where it records them: the workers' are checked as they start), or, when
    nothing can be read from it (a collection killed before HDF5 wrote its metadata), it is set aside
    under a fresh name and the collection starts afresh; any other file is refused as it is."""
    try:
        f = open_dataset(out)
    except DatasetInUse:
        raise
    except DatasetError as exc:
        set_aside(out, ".unreadable", lambda aside, reason=exc: log.warning(
            "%s; moving it to %s, the collection starts afresh", reason, aside))
        return
    with f:
        data = f.get("data")
        if not isinstance(data, h5py.Group) or "task" not in data.attrs:
            raise DatasetError(f"{out}: cannot resume: not a gazegoal dataset (no data group with a task "
                               f"attribute); choose another --out")
        for key in ("task", "seed", "image_size", "operator", "action_noise", "placements"):
            stored = data.attrs.get(key, TRAIN if key == "placements" else None)  # files before regions: train
            if stored is not None and str(stored) != str(meta[key]):
                raise DatasetError(f"{out}: cannot resume: it was collected with {key}={stored}, not {meta[key]}")
        stored, wanted = recorded_loop(data), meta.get("control_loop", EXACT)
        if stored != wanted:
            raise DatasetError(f"{out}: cannot resume: it was collected under the {stored} control loop, not {wanted}")


EXACT = " or ".join(EXACT_LOOPS)  # what a file without a control_loop attribute was collected under


def recorded_loop(data: h5py.Group) -> str:
    """The control loop a dataset's ``data`` group was collected under: ``fast``, or lean-or-stock."""
    return str(data.attrs.get("control_loop", EXACT))


def _check_numerics(out: Path, path: str) -> None:
    """A dataset continues only under the numerics it was begun under: another path gives other demos
    from the same seeds (:mod:`gazegoal.data.machine`). Files from before the attribute are not checked."""
    if not out.exists():
        return
    with open_dataset(out) as f:
        stored = f["data"].attrs.get("numerics")
    if stored is not None and str(stored) != path:
        raise DatasetError(f"{out}: cannot resume: it was collected under numerics {stored}, this machine's "
                           f"workers run {path}; collect into another --out")


def _check_room(out: Path, data: dict, index: int) -> None:
    """HDF5 cannot recover from a failed write (errors it ignores, then a crash): a demo is written
    only where it fits, so a full disk or a file size limit stops a collection with its file whole."""
    size = HEADROOM + sum(np.asarray(value).nbytes + DATASET_HEADER for value in data.values())  # uncompressed
    reason = no_room(out, size)
    if reason:
        raise DatasetError(f"{out}: no room for demo_{index} ({size / 1e6:.1f} MB at most): {reason}; the file "
                           f"holds {index} complete demos, which a resumed collection continues from")


def collect(
    task: str,
    demos: int,
    seed: int,
    out: str | Path,
    workers: int = 1,
    image_size: tuple[int, int] | None = None,
    resume: bool = False,
    profile: OperatorProfile | str | None = None,
    action_noise: float = 0.0,
    control_loop: str = DEFAULT_LOOP,
    placements: str = TRAIN,
) -> dict:
    """Collect ``demos`` successful demonstrations into ``out``; returns a summary.

    ``control_loop`` is the physics loop; the exact ones (:data:`~envs.control.EXACT_LOOPS`) write the
    same file, recorded as no loop at all, so a dataset made before the fast loop was allowed is one
    of theirs. ``placements`` names the region the scenes are drawn from (:mod:`envs.placements`).
    """
    check_loop(control_loop)
    checks = [  # (flag, value, holds, what is accepted)
        ("--demos", demos, demos >= 1, "an integer >= 1"),
        ("--seed", seed, seed >= 0, "an integer >= 0"),
        ("--action-noise", action_noise, math.isfinite(action_noise) and action_noise >= 0, "a finite number >= 0"),
    ]
    for name, value, holds, accepted in checks:
        if not holds:
            raise ValueError(f"{name}: expected {accepted}, got {value}")
    check_local_workers(workers)
    # the task is named before any work: the workers would otherwise fail every attempt, forever
    task_operator = task_class(task).operator
    region(task_class(task), placements)
    if not isinstance(profile, OperatorProfile):  # a preset's name, by default the task's operator
        profile = operator_profile(profile or task_operator)
    out = Path(out)
    if out.is_dir():
        raise ValueError(f"--out {out}: expected an HDF5 file, got a folder")
    if out.exists() and not resume:
        raise FileExistsError(f"{out} exists; pass --resume to continue it or choose another path")
    if not out.parent.exists() or not os.access(out.parent, os.W_OK):
        raise PermissionError(f"cannot write {out}: {out.parent} is missing or not writable")
    meta = {
        "task": task,
        "seed": seed,
        "image_size": json.dumps(list(image_size) if image_size else None),
        "operator": json.dumps(profile.to_dict()),
        "action_noise": float(action_noise),
        "placements": placements,
    }
    if control_loop not in EXACT_LOOPS:
        meta["control_loop"] = control_loop
    with writing(out, create=True):  # before anything is moved aside or appended: a second collection is refused
        if resume and out.exists():
            _check_resumable(out, meta)
        return _record(out, task, demos, workers, image_size, profile, action_noise, control_loop, meta)


def _record(out: Path, task: str, demos: int, workers: int, image_size, profile: OperatorProfile,
            action_noise: float, control_loop: str, meta: dict) -> dict:
    """The collection itself, into a file this process holds the write lock of, checked resumable."""
    # Workers are spawned, not forked: they must not inherit the open (and locked) HDF5 file, nor a
    # numpy loaded before gazegoal pinned the numerics; one worker on the pinned path runs here.
    pool = None
    if workers > 1 or not on_pinned_path():
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"))
    try:
        made_by = pool.submit(numerics).result() if pool else numerics()
        path = json.dumps(numerics_path(made_by))
        _check_numerics(out, path)
        return _write(out, task, demos, workers, image_size, profile, action_noise, control_loop, meta, pool,
                      json.dumps(made_by), path)
    finally:
        if pool:
            pool.shutdown(wait=True, cancel_futures=True)


def _write(out: Path, task: str, demos: int, workers: int, image_size, profile: OperatorProfile, action_noise: float,
           control_loop: str, meta: dict, pool: ProcessPoolExecutor | None, recorded_on: str, path: str) -> dict:
    """Demos from ``pool``'s attempts (this process's without one) appended to ``out``, each marked
    with the machine that made it."""
    seed = meta["seed"]
    failures: dict[str, int] = {}
    if not out.exists():
        reason = no_room(out, HEADROOM)
        if reason:
            raise DatasetError(f"{out}: no room for a new dataset: {reason}")
    with h5py.File(out, "a") as f:
        if "data" not in f:
            data = f.create_group("data")
            for key, value in meta.items():
                data.attrs[key] = value
            data.attrs["total"] = 0
            data.attrs["nominal_frame"] = list(NOMINAL_FRAME)
            data.attrs["control_freq"] = CONTROL_FREQ
            data.attrs["env_args"] = json.dumps(env_args(task, image_size or IMAGE_SIZE, meta["placements"]))
            data.attrs["numerics"] = path
            f.flush()  # a file killed before its first demo is then an empty dataset, not an unreadable one
        done = demo_keys(f)
        next_seed = max((int(f["data"][k].attrs["seed"]) for k in done), default=seed - 1) + 1
        # counted from the seeds, not read back: a kill can land between a demo's flush and the count's,
        # and the failed seeds after the last demo are tried again on resuming
        attempts = next_seed - seed
        f["data"].attrs["attempts"], f["data"].attrs["failures"] = attempts, attempts - len(done)
        bar = tqdm(total=demos, initial=len(done), desc=f"collect {task}", unit="demo")
        start = len(done)
        try:
            while len(done) < demos:
                batch = list(range(next_seed, next_seed + max(workers, demos - len(done))))
                jobs = [(task, s, profile, image_size, action_noise, control_loop, meta["placements"]) for s in batch]
                results = pool.map(_worker_attempt, jobs) if pool else map(_worker_attempt, jobs)
                for attempt in results:
                    next_seed = attempt.seed + 1
                    attempts += 1
                    if attempt.success:
                        index = len(done)
                        _check_room(out, attempt.data, index)
                        write_demo(f, index, attempt.data,
                                   {"seed": attempt.seed, "model_file": attempt.model_file, "machine": recorded_on})
                        f.flush()  # on disk as it finishes: a killed collection keeps it, a reader sees it
                        done.append(f"demo_{index}")
                        bar.update(1)
                    else:
                        failures[attempt.reason] = failures.get(attempt.reason, 0) + 1
                        log.info("seed %d discarded: %s", attempt.seed, attempt.reason)
                    f["data"].attrs["attempts"] = attempts
                    f["data"].attrs["failures"] = attempts - len(done)
                    minutes = bar.format_dict["elapsed"] / 60
                    bar.set_postfix(success=f"{len(done) / max(attempts, 1):.0%}",
                                    per_min=f"{(len(done) - start) / max(minutes, 1e-9):.1f}")
                    if len(done) >= demos:
                        break
        finally:
            bar.close()
    return {"demos": len(done), "attempts": attempts, "failures": failures, "out": str(out)}


def render_dataset(path: str | Path, image_size: tuple[int, int]) -> int:
    """Add stereo images to a dataset by replaying its stored states; returns frames rendered.

    ``next_obs`` holds the frames of the next states; the state after the last action, which is not
    stored, is found by replaying the demo's actions (the grippers' commands accumulate over steps,
    so executing the last action from the last state alone would not give it).
    """
    path = Path(path)
    frames = 0
    with writing(path), open_dataset(path, "a") as f:
        keys = require_demos(f, path)
        env = make_task(str(f["data"].attrs["task"]), image_size=image_size, render_images=True)
        env.reset()
        for key in tqdm(keys, desc="render", unit="demo"):
            group = f["data"][key]
            states = np.asarray(group["states"])
            images = [env_render(env, s) for s in states]
            final = env_render(env, replay(env, states[0], np.asarray(group["actions"])))
            for side, index in (("left", 0), ("right", 1)):
                stack = np.stack([im[index] for im in images])
                for name, frames_of in ((f"obs/stereo_{side}_image", stack),
                                        (f"next_obs/stereo_{side}_image", np.concatenate([stack[1:], final[index][None]]))):
                    if name in group:
                        del group[name]
                    group.create_dataset(name, data=frames_of, compression="gzip", track_times=False)
            frames += len(images)
            f.flush()
        f["data"].attrs["image_size"] = json.dumps(list(image_size))
    return frames


def resynthesise_gaze(env, seed: int, states: np.ndarray, subtask: np.ndarray, profile: OperatorProfile) -> np.ndarray:
    """The gaze demo ``seed`` would have had under ``profile``, from its recorded states (T, 4).

    The hands' plan is drawn as at collection and the eyes are stepped over the recorded states
    and sub-tasks, so with the demo's own operator this gives back its ``obs/gaze`` bit for bit, and
    with another operator of the same hand timing (:meth:`OperatorProfile.hand_timing`) the gaze a
    collection under that operator records: the physics need not be simulated again.
    """
    oracle, _ = start_demo(env, seed, profile)
    gaze = np.empty((len(states), 4), dtype=np.float32)
    for t, (state, k) in enumerate(zip(states, subtask)):
        env.set_state(state)
        gaze[t] = oracle.step(int(k))[0]
    return gaze


def replay(env, first: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """The state after executing ``actions`` from ``first`` (recorded states come back bit for bit)."""
    env.reset()
    env.set_state(first)
    for action in actions:
        env.step(action)
    return env.get_state()


def env_render(env, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    env.set_state(state)
    return env.render_stereo()
