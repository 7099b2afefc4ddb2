"""Goal-conditioned behaviour cloning on gaze sub-goals (or fixed-horizon, oracle, final, no goals).

    python train/bc.py --goals gaze                      # the whole job on a fresh checkout
    python train/bc.py --goals fixed --horizon 10 --seed 1

Stages, each skipped when its output exists and matches its parameters:
1. collect the task's demos (gazegoal collect, states only);
2. segment them from gaze (gazegoal segment, position only: CLIP weights need the model hub);
3. split demos into train/valid (robomimic's ``mask/train`` and ``mask/valid``) and relabel every
   step with its goal under the chosen scheme;
4. train an SB3 ``MultiInputPolicy`` over the wrapper's Dict observation (inputs standardised
   with the training demos' statistics) by maximum likelihood of the expert's actions, keeping
   the epoch with the best validation loss (the policy can be fine-tuned with PPO/SAC, or
   SAC + HER on the wrapper's ``compute_reward``); with ``--chunk K`` it predicts the next K
   actions (ACT's action chunks), and the rollout averages the K predictions made for each step
   (ACT's temporal ensembling);
5. evaluate by rollouts through ``gym.make("GazeGoal-<Task>")`` on initial states the policy never
   saw (held-out demos for ``--goal-source demo``, with or without goals; fresh seeds for
   ``learned``), in a vector env with one seed per episode; optionally save GIFs of the first
   ``--videos`` episodes. A sub-goal not reached within its demo segment's length plus
   ``--goal-slack`` steps is passed over (the fixed scheme moves on every H steps).

A run folder ``DIR/<task>-<goals>-s<seed>-<hash>/`` is one trained policy (``policy.zip``,
``train_log.json``), its hash over the flags that shape training and a fingerprint of the demos.
Each evaluation of it (goal source, slack, episodes, step limit) gets a folder inside,
``eval-<source>-<hash>/`` with ``metrics.json`` and the GIFs, so evaluating a policy another
way does not train it again.
"""

from __future__ import annotations

import argparse
import copy
import hashlib
import json
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import gymnasium as gym
import h5py
import numpy as np
import torch
from tqdm import tqdm


@dataclass
class Args:
    goals: str = "gaze"  # gaze | oracle | fixed | final | none
    horizon: int = 10  # sub-goal horizon of the fixed scheme
    task: str = "OpenCap"
    dataset: str = ""  # default: data/<task>-<demos>.hdf5
    demos: int = 20  # demos to collect when the dataset does not exist
    action_noise: float = 0.1  # DART noise of that collection (labels stay the expert's)
    goal_source: str = "learned"  # demo | learned (where sub-goals come from at test time)
    goal_slack: int = 10  # steps a rollout may spend past a sub-goal's segment length before the next
    seed: int = 0
    epochs: int = 200
    batch_size: int = 256
    lr: float = 1e-3
    chunk: int = 1  # actions predicted per step (ACT's action chunks); rollouts average their overlap
    goal_noise: float = 0.0  # std of Gaussian noise added to training goals, in the goals' own stds
    valid_fraction: float = 0.2
    eval_episodes: int = 50
    max_steps: int = 0  # episode step limit; 0: the task's registered limit
    control_loop: str = "lean"  # physics substeps: lean (robosuite's torques bit for bit) | fast (compiled, equal to rounding) | stock
    workers: int = 2
    binary_gripper: bool = True  # the demos' gripper commands are +-1: threshold the cloned mean at 0
    goal_images: str = "none"  # none | stereo | clip (the goal frame's image as an extra input)
    clip_pretrained: str = "laion2b_s34b_b79k"  # open_clip tag or checkpoint for --goal-images clip
    image_size: str = "96x54"  # rendered when --goal-images needs frames and the dataset has none
    videos: int = 0  # GIFs of the first N evaluation episodes (head camera)
    tensorboard: bool = False  # log the losses to DIR/tb (needs the tensorboard package)
    out: str = "runs"


def parse_args(argv: list[str] | None = None) -> Args:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    for name, default in asdict(Args()).items():
        flag = f"--{name.replace('_', '-')}"
        if isinstance(default, bool):
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=default)
        else:
            parser.add_argument(flag, type=type(default), default=default)
    args = Args(**vars(parser.parse_args(argv)))
    args.dataset = args.dataset or f"data/{args.task.lower()}-{args.demos}.hdf5"
    from gazegoal.goals import GOAL_IMAGES, check_scheme

    try:
        check_scheme(args.goals, args.horizon)
    except ValueError as exc:
        parser.error(str(exc))
    if args.goal_source not in ("demo", "learned"):
        parser.error(f"--goal-source must be demo or learned, got {args.goal_source!r}")
    from gazegoal.envs.control import LOOPS

    if args.control_loop not in LOOPS:
        parser.error(f"--control-loop must be one of {', '.join(LOOPS)}, got {args.control_loop!r}")
    if args.goal_images not in ("none", *GOAL_IMAGES):
        parser.error(f"--goal-images must be none, {' or '.join(GOAL_IMAGES)}, got {args.goal_images!r}")
    if args.goal_images != "none" and (args.goal_source != "demo" or args.goals == "none"):
        parser.error("--goal-images needs --goal-source demo and a goal scheme (a learned predictor outputs "
                     "goal vectors, not frames)")
    if args.tensorboard:
        try:
            import tensorboard  # noqa: F401
        except ImportError:
            parser.error("--tensorboard needs the tensorboard package: pip install -e '.[tb]'")
    if min(args.epochs, args.workers, args.chunk) < 1 or min(args.eval_episodes, args.goal_slack, args.goal_noise) < 0:
        parser.error("--epochs, --workers and --chunk must be >= 1, --eval-episodes, --goal-slack and --goal-noise >= 0")
    return args


def episode_seed(seed: int, episode: int) -> int:
    """The reset seed of evaluation episode ``episode`` (videos show the first episodes)."""
    return 10_000 + seed * 1000 + episode


# flags that change the rollouts but not the policy: an evaluation of its own in the run's folder
EVALUATION = ("goal_source", "goal_slack", "eval_episodes", "max_steps", "binary_gripper", "control_loop")
# flags that change neither the policy nor its rollouts
IRRELEVANT = ("workers", "videos", "tensorboard", "out")
# those, and flags that change the policy only through the demos (which the run's data fingerprint covers)
UNUSED = IRRELEVANT + ("dataset", "demos", "action_noise")
# flags added after runs were first named enter a run's name only away from their default, so a
# run trained before the flag existed keeps its name
ADDED = {"chunk": 1, "goal_noise": 0.0, "control_loop": "lean"}


def run_params(args: Args) -> dict:
    return {k: v for k, v in asdict(args).items()
            if k not in EVALUATION + UNUSED and not (k in ADDED and v == ADDED[k])}


def evaluation_params(args: Args) -> dict:
    return {k: getattr(args, k) for k in EVALUATION if not (k in ADDED and getattr(args, k) == ADDED[k])}


def digest(params: dict) -> str:
    return hashlib.sha1(json.dumps(params, sort_keys=True).encode()).hexdigest()[:10]


def data_digest(path: Path, train: list[str], valid: list[str]) -> str:
    """A fingerprint of the recordings a run learns from and is evaluated on, and of their split:
    a dataset collected again trains the same run only if it is equal bit for bit. Segmentations
    are left out (their parameters name the run) and so are rendered images (made from the states)."""
    sha = hashlib.sha1(json.dumps([train, valid]).encode())

    def add(name, item):
        if isinstance(item, h5py.Dataset) and name != "subtask_boundaries" and not name.endswith("_image"):
            sha.update(name.encode())
            sha.update(np.ascontiguousarray(item[()]).tobytes())

    with h5py.File(path, "r") as f:
        for demo in train + valid:
            f["data"][demo].visititems(add)
    return sha.hexdigest()[:10]


def machine() -> dict:
    """What a policy was trained or evaluated with: the same run gives the same weights bit for bit
    only with the same libraries on the same kind of CPU (torch picks kernels by instruction set)."""
    import platform
    from importlib.metadata import version

    cpu = Path("/proc/cpuinfo")
    models = [line.split(":", 1)[1].strip() for line in cpu.read_text().splitlines()
              if line.startswith("model name")] if cpu.exists() else []
    return {"cpu": models[0] if models else platform.processor(), "isa": torch.backends.cpu.get_cpu_capability(),
            "python": platform.python_version(),
            **{name: version(name) for name in ("torch", "numpy", "mujoco", "robosuite", "stable-baselines3")}}


def ensure_dataset(args: Args) -> Path:
    from gazegoal.envs.recorder import collect

    path = Path(args.dataset)
    if path.exists():
        with h5py.File(path, "r") as f:
            task = str(f["data"].attrs.get("task", ""))
        if task != args.task:
            raise SystemExit(f"bc.py: {path} holds {task or 'unknown'} demos, not --task {args.task}")
        return path
    path.parent.mkdir(parents=True, exist_ok=True)
    collect(args.task, demos=args.demos, seed=args.seed, out=path, workers=args.workers, action_noise=args.action_noise)
    return path


def ensure_segmentation(path: Path) -> dict:
    """Segment the demos from gaze unless every demo already has boundaries; returns the
    segmenter's parameters. An existing segmentation is kept whatever its parameters, so one made
    with ``gazegoal segment --window 5`` (or without refinement) is what the policy trains on."""
    from gazegoal.dataset import demo_keys
    from gazegoal.pipeline import segment_dataset
    from gazegoal.segment import SegmenterConfig

    with h5py.File(path, "r") as f:
        groups = [f["data"][k] for k in demo_keys(f)]
        stored = {g["subtask_boundaries"].attrs.get("params") for g in groups if "subtask_boundaries" in g}
        complete = all("subtask_boundaries" in g for g in groups)
    if complete and len(stored) == 1:
        return json.loads(stored.pop())
    config = SegmenterConfig(use_feat=False)
    print(segment_dataset(path, config, write=True).summary())
    return config.to_dict()


def ensure_images(path: Path, size: str) -> None:
    from gazegoal.dataset import demo_keys
    from gazegoal.envs.recorder import parse_size, render_dataset

    with h5py.File(path, "r") as f:
        if all("obs/stereo_left_image" in f["data"][k] for k in demo_keys(f)):
            return
    render_dataset(path, parse_size(size))


def ensure_split(path: Path, fraction: float, seed: int = 0) -> tuple[list[str], list[str]]:
    """robomimic's mask/train and mask/valid, made once per dataset by demo, with a seed of the
    dataset's rather than the run's, so every run on a dataset shares one split whichever ran first."""
    from gazegoal.dataset import demo_keys

    with h5py.File(path, "r") as f:
        if "mask/train" in f:  # read-only: other runs may be reading the dataset
            return [k.decode() for k in f["mask/train"]], [k.decode() for k in f["mask/valid"]]
    with h5py.File(path, "a") as f:
        if "mask/train" not in f:
            keys = demo_keys(f)
            order = np.random.default_rng(seed).permutation(len(keys))
            n_valid = max(1, int(round(fraction * len(keys))))
            valid = sorted((keys[i] for i in order[:n_valid]), key=lambda k: int(k.split("_")[1]))
            train = [k for k in keys if k not in valid]
            f.create_dataset("mask/train", data=np.array(train, dtype="S"))
            f.create_dataset("mask/valid", data=np.array(valid, dtype="S"))
        return [k.decode() for k in f["mask/train"]], [k.decode() for k in f["mask/valid"]]


def relabel(path: Path, names: list[str], scheme: str, horizon: int, obs_space: gym.spaces.Dict, space,
            goal_images: str = "none", embed=None, chunk: int = 1):
    """Dict observations (observation, achieved_goal, desired_goal[, desired_goal_image]) of every
    step, and its next ``chunk`` actions flattened (the last action repeated past a demo's end)."""
    from gazegoal.dataset import attach_goal_images, load_episodes
    from gazegoal.goals import goal_indices

    episodes, skipped = load_episodes(path, space, scheme if scheme != "none" else "final", names=names)
    if skipped:
        print(f"skipped {skipped} demos with an invalid segmentation")
    if goal_images != "none":
        attach_goal_images(path, episodes, scheme, goal_images, horizon, embed)
    obs, achieved, desired, images, actions = [], [], [], [], []
    with h5py.File(path, "r") as f:
        for episode in episodes:
            group = f["data"][episode.name]
            missing = [k for k in obs_space.spaces if f"obs/{k}" not in group]
            if missing:
                raise SystemExit(f"bc.py: {path} data/{episode.name} has no obs/{missing[0]} of the policy's "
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
            labels = "expert_actions" if "expert_actions" in group else "actions"
            demo_actions = np.asarray(group[labels], dtype=np.float32)
            ahead = np.minimum(np.arange(len(demo_actions))[:, None] + np.arange(chunk), len(demo_actions) - 1)
            actions.append(demo_actions[ahead].reshape(len(demo_actions), -1))
    cat = lambda xs: torch.as_tensor(np.concatenate(xs))  # noqa: E731
    inputs = {"observation": cat(obs), "achieved_goal": cat(achieved), "desired_goal": cat(desired)}
    if images:
        inputs["desired_goal_image"] = cat(images)
    return inputs, cat(actions)


def nll(policy, obs: dict, actions: torch.Tensor) -> torch.Tensor:
    """Mean negative log-likelihood of the demonstrated actions under the policy's action
    distribution (its value head, which BC does not train, is not run)."""
    return -policy.get_distribution(obs).log_prob(actions).mean()


def eval_env_kwargs(args: Args, train: list[str], valid: list[str]) -> dict:
    """``gym.make`` keywords of the evaluation env: goals of held-out demos, or a predictor fitted
    on the training demos."""
    kwargs = dict(goals=args.goals, goal_source=args.goal_source, dataset=args.dataset, horizon=args.horizon,
                  demos=valid if args.goal_source == "demo" else train, slack=args.goal_slack,
                  control_loop=args.control_loop)
    if args.max_steps:
        kwargs["max_episode_steps"] = args.max_steps
    if args.goal_images != "none":
        kwargs.update(goal_images=args.goal_images, clip_pretrained=args.clip_pretrained)
    return kwargs


def chunk_space(space: gym.spaces.Box, chunk: int) -> gym.spaces.Box:
    """The policy's action space: ``chunk`` consecutive actions of the env, flattened."""
    return gym.spaces.Box(np.tile(space.low, chunk), np.tile(space.high, chunk), dtype=space.dtype)


class Actor:
    """Batched observations -> actions of a cloned policy: its mean action, or for a policy of
    action chunks the average of the predictions made for this step by the last K calls (ACT's
    temporal ensembling, an older prediction weighted exp(0.01 * its age) as in ACT); gripper
    commands thresholded at 0 if asked. ``reset(mask)`` forgets the predictions made for envs whose
    episode starts again.

        act = Actor(policy, env.action_space.shape[0], env.unwrapped.gripper_dims)
        obs, _ = env.reset(); act.reset()
        obs, *_ = env.step(act({k: v[None] for k, v in obs.items()})[0])
    """

    DECAY = 0.01

    def __init__(self, policy, action_dim: int, gripper_dims: list[int] = (), binary_gripper: bool = True):
        self.policy, self.dim = policy, action_dim
        self.chunk = policy.action_space.shape[0] // action_dim
        self.gripper_dims, self.binary_gripper = list(gripper_dims), binary_gripper
        self.past = None  # (envs, age, step of the chunk, action): the chunk predicted `age` calls ago
        self.known = None  # (envs, age): that chunk was predicted in the env's current episode

    def reset(self, mask=None) -> None:
        if self.known is not None:
            self.known[slice(None) if mask is None else mask] = False

    def __call__(self, obs) -> np.ndarray:
        with torch.no_grad():
            prediction, _ = self.policy.predict(obs, deterministic=True)
        chunks = prediction.reshape(len(prediction), self.chunk, self.dim)
        if self.past is None or len(self.past) != len(chunks):
            self.past = np.zeros((len(chunks), self.chunk, self.chunk, self.dim), dtype=chunks.dtype)
            self.known = np.zeros((len(chunks), self.chunk), dtype=bool)
        self.past, self.known = np.roll(self.past, 1, axis=1), np.roll(self.known, 1, axis=1)
        self.past[:, 0], self.known[:, 0] = chunks, True
        ages = np.arange(self.chunk)
        weights = self.known * np.exp(self.DECAY * ages)
        now = self.past[:, ages, ages]  # each remembered chunk's action for this step
        action = ((weights[..., None] * now).sum(1) / weights.sum(1, keepdims=True)).astype(chunks.dtype)
        if self.binary_gripper:
            action[..., self.gripper_dims] = np.where(action[..., self.gripper_dims] > 0, 1.0, -1.0)
        return action


def evaluate(task: str, env_kwargs: dict, act: Actor, episodes: int, workers: int, seed: int = 0) -> list[dict]:
    """Roll out ``act`` for ``episodes`` episodes on ``workers`` cores."""
    n_envs = min(workers, episodes)
    make = lambda: gym.make(f"gazegoal:GazeGoal-{task}", **env_kwargs)  # noqa: E731
    # no autoreset: each episode is reset with its own seed, so episode i always starts from the
    # same initial state (held-out demo i % n for demo goals) whatever the number of workers
    manual = gym.vector.AutoresetMode.DISABLED
    vec = (gym.vector.AsyncVectorEnv([make] * n_envs, context="forkserver", autoreset_mode=manual) if n_envs > 1
           else gym.vector.SyncVectorEnv([make], autoreset_mode=manual))
    episode_of = list(range(n_envs))
    obs, _ = vec.reset(seed=[episode_seed(seed, i) for i in episode_of])
    act.reset()
    results, lengths = {}, np.zeros(n_envs, dtype=int)
    bar = tqdm(total=episodes, desc="evaluate", unit="episode")
    while len(results) < episodes:
        action = act(obs)
        obs, _, terminated, truncated, info = vec.step(action)
        lengths += 1
        done = np.flatnonzero(terminated | truncated)
        for i in done:
            if episode_of[i] < episodes and episode_of[i] not in results:
                results[episode_of[i]] = {"success": bool(info["success"][i]), "progress": int(info["progress"][i]),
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
    vec.close()
    return [results[i] for i in range(episodes)]


def save_videos(folder: Path, args: Args, env_kwargs: dict, act: Actor) -> None:
    """GIFs of the first ``--videos`` evaluation episodes from the left head camera."""
    from PIL import Image

    env = gym.make(f"gazegoal:GazeGoal-{args.task}", render_mode="rgb_array", image_size=(240, 135), **env_kwargs)
    for i in tqdm(range(args.videos), desc="videos", unit="episode"):
        obs, _ = env.reset(seed=episode_seed(args.seed, i))
        act.reset()
        frames, done = [env.render()], False
        while not done:
            obs, _, terminated, truncated, info = env.step(act({k: v[None] for k, v in obs.items()})[0])
            frames.append(env.render())
            done = terminated or truncated
        outcome = "success" if info["success"] else "failure"
        Image.fromarray(frames[0]).save(folder / f"rollout_{i}_{outcome}.gif", save_all=True, duration=100, loop=0,
                                        append_images=[Image.fromarray(f) for f in frames[1:]])
    env.close()


def main():
    args = parse_args()
    torch.manual_seed(args.seed)
    # a 256x256 MLP gains little from a second thread, and torch's spinning threads slow ~100x
    # when the evaluation workers or another job hold the cores
    torch.set_num_threads(1)
    np.random.seed(args.seed)
    import gazegoal  # noqa: F401  (registers GazeGoal-<Task>)
    from gazegoal.metrics import wilson
    from stable_baselines3.common.policies import MultiInputActorCriticPolicy

    from gazegoal.policies import NormalizedExtractor, observation_stats

    if args.goal_images == "clip":
        from gazegoal.features import ClipFeatures  # before any EGL context (see tests/conftest.py)
    path = ensure_dataset(args)
    segmentation = ensure_segmentation(path)
    if args.goal_images != "none":
        ensure_images(path, args.image_size)
    train, valid = ensure_split(path, args.valid_fraction)
    # a run is one trained policy, named by what shapes it; each evaluation of it has a folder inside
    data = data_digest(path, train, valid)
    params = run_params(args) | {"data": data}
    if args.goals == "gaze":  # a dataset segmented again (other parameters) trains a new policy
        params["segmentation"] = segmentation
    run = Path(args.out) / f"{args.task}-{args.goals}-s{args.seed}-{digest(params)}"
    evaluation = run / f"eval-{args.goal_source}-{digest(evaluation_params(args))}"
    evaluation.mkdir(parents=True, exist_ok=True)

    env_kwargs = eval_env_kwargs(args, train, valid)
    probe = gym.make(f"gazegoal:GazeGoal-{args.task}", **env_kwargs)
    inner_space = probe.unwrapped.observation_space
    goal_space = probe.get_wrapper_attr("space")
    gripper_dims = list(probe.unwrapped.gripper_dims)
    action_dim = probe.action_space.shape[0]

    # ---- training: maximum likelihood of the demonstrated actions
    policy_file = run / "policy.zip"
    if policy_file.exists():
        policy = MultiInputActorCriticPolicy.load(policy_file)
    else:
        embed = None
        if args.goal_images == "clip":
            embed = ClipFeatures(args.clip_pretrained).embed
        scheme = (args.goals, args.horizon, inner_space, goal_space, args.goal_images, embed, args.chunk)
        x_train, y_train = relabel(path, train, *scheme)
        x_valid, y_valid = relabel(path, valid, *scheme)
        policy = MultiInputActorCriticPolicy(
            probe.observation_space, chunk_space(probe.action_space, args.chunk), lambda _: args.lr, net_arch=[256, 256],
            features_extractor_class=NormalizedExtractor,
            features_extractor_kwargs={"stats": observation_stats({k: v for k, v in x_train.items() if v.dtype != torch.uint8})},
        )
        optimizer = torch.optim.Adam(policy.parameters(), lr=args.lr)
        goal_std = policy.features_extractor.std_desired_goal  # the std the policy standardises goals by
        generator = torch.Generator().manual_seed(args.seed)
        log = []
        writer = None
        if args.tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            writer = SummaryWriter(run / "tb")
        for epoch in tqdm(range(args.epochs), desc="train", unit="epoch"):
            policy.train()
            order = torch.randperm(len(y_train), generator=generator)
            losses = []
            for start in range(0, len(order), args.batch_size):
                idx = order[start : start + args.batch_size]
                batch = {k: v[idx] for k, v in x_train.items()}
                if args.goal_noise:  # blurs a goal that would otherwise name its training demo
                    noise = torch.randn(batch["desired_goal"].shape, generator=generator)
                    batch["desired_goal"] = batch["desired_goal"] + args.goal_noise * goal_std * noise
                loss = nll(policy, batch, y_train[idx])
                optimizer.zero_grad()
                loss.backward()
                optimizer.step()
                losses.append(loss.item())
            policy.eval()
            with torch.no_grad():
                valid_nll = float(nll(policy, x_valid, y_valid))
            log.append({"epoch": epoch, "train_nll": float(np.mean(losses)), "valid_nll": valid_nll})
            if log[-1]["valid_nll"] <= min(entry["valid_nll"] for entry in log):
                best = copy.deepcopy(policy.state_dict())  # robomimic keeps the best-validation checkpoint
            if writer:
                writer.add_scalars("nll", {k: log[-1][k] for k in ("train_nll", "valid_nll")}, epoch)
        if writer:
            writer.close()
        policy.load_state_dict(best)
        policy.save(policy_file)
        (run / "train_log.json").write_text(json.dumps(log, indent=1))
        (run / "machine.json").write_text(json.dumps(machine(), indent=1))
        best_epoch = min(log, key=lambda entry: entry["valid_nll"])["epoch"]
        print(f"train NLL {log[0]['train_nll']:.3f} -> {log[-1]['train_nll']:.3f}, valid NLL {log[-1]['valid_nll']:.3f}; "
              f"kept epoch {best_epoch} (valid NLL {log[best_epoch]['valid_nll']:.3f})")

    probe.close()

    # ---- evaluation: rollouts in simulation on unseen initial states
    act = Actor(policy, action_dim, gripper_dims, args.binary_gripper)
    metrics_file = evaluation / "metrics.json"
    if args.videos and not list(evaluation.glob("rollout_*.gif")):
        save_videos(evaluation, args, env_kwargs, act)
    if args.eval_episodes == 0 or metrics_file.exists():
        return
    started = time.time()
    results = evaluate(args.task, env_kwargs, act, args.eval_episodes, args.workers, args.seed)
    successes = sum(r["success"] for r in results)
    low, high = wilson(successes, len(results))
    metrics = {
        "args": asdict(args),
        "segmentation": segmentation,
        "data": data,
        "machine": machine(),
        "episodes": len(results),
        "success_rate": successes / len(results),
        "success_ci95": [low, high],
        "mean_subgoals_reached": float(np.mean([r["subgoals"] for r in results])),
        "mean_subtasks_done": float(np.mean([r["progress"] for r in results])),
        "mean_length": float(np.mean([r["length"] for r in results])),
        "episodes_per_min": len(results) / (time.time() - started) * 60,
    }
    metrics_file.write_text(json.dumps(metrics, indent=1))
    print(f"{args.goals}: success {successes}/{len(results)} ({metrics['success_rate']:.0%}, "
          f"95% CI {low:.2f}-{high:.2f}), sub-goals reached {metrics['mean_subgoals_reached']:.2f}, "
          f"sub-tasks done {metrics['mean_subtasks_done']:.2f}; {evaluation}")


if __name__ == "__main__":
    os.environ.setdefault("MUJOCO_GL", "egl")
    main()
