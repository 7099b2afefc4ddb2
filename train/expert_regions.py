"""The scripted expert in every placement region (issue 41): is each region one the expert masters?

    MUJOCO_GL=egl python train/expert_regions.py --tasks OpenCap,WrapCandy --seeds 5   # a first look
    MUJOCO_GL=egl python train/expert_regions.py --seeds 100 --workers 2                # the table

For scene seeds first_seed .. first_seed + seeds - 1, in each region of each task
(gazegoal.envs.placements), one expert episode as a collection runs it (the hands' plan and the
operator's eyes from the seed, DART noise as bc.py collects its data). Each episode appends a row
to --results as it ends (task, region, distance, unit, seed, action_noise, success, steps); rows
already there are skipped, so an interrupted run resumes. At the end it prints per task and region
the expert's success with its 95 % Wilson interval and writes that table beside the results. The
study uses a region only where the expert fails on at most 5 more of the 100 seeds than in the
training region (docs/hypotheses.md), so that a policy's failures there are its own.
"""

from __future__ import annotations

import argparse
import csv
import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, fields
from pathlib import Path

import gazegoal  # noqa: F401  (first: it pins numpy's numerics, as a collection runs)
from gazegoal.envs.placements import TRAIN, regions
from gazegoal.envs.tasks import TASKS, task_class
from gazegoal.study.generalization import FULL, MARGIN, expert_counts, expert_verdict
from gazegoal.training.success import wilson

FIELDS = ("task", "region", "distance", "unit", "seed", "action_noise", "success", "steps")


@dataclass
class Args:
    tasks: str = field(default=",".join(TASKS), metadata={"help": "comma-separated tasks"})
    regions: str = field(default="all", metadata={"help": "comma-separated regions, or all of each task's"})
    seeds: int = field(default=100, metadata={"help": "scene seeds per task and region"})
    first_seed: int = field(default=0, metadata={"help": "the first scene seed"})
    action_noise: float = field(default=0.1, metadata={"help": "DART noise on the executed commands (bc.py's data)"})
    workers: int = field(default=1, metadata={"help": "processes running episodes"})
    results: Path = field(default=Path("docs/results-generalization/expert/episodes.csv"),
                          metadata={"help": "the per-episode CSV, appended to; the table goes beside it (README.md)"})


def parse() -> Args:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    for f in fields(Args):
        parser.add_argument(f"--{f.name.replace('_', '-')}", type=type(f.default), default=f.default,
                            help=f.metadata["help"] + f" (default {f.default})")
    args = Args(**vars(parser.parse_args()))
    if args.seeds < 1 or args.first_seed < 0 or args.workers < 1:
        parser.error(f"--seeds, --first-seed, --workers: expected >= 1, >= 0, >= 1, got "
                     f"{args.seeds}, {args.first_seed}, {args.workers}")
    return args


def jobs(args: Args) -> list[tuple]:
    """(task, region, seed) of every episode asked for: each seed in every region before the next
    seed, so a partial file covers the regions alike."""
    out = []
    for task in args.tasks.split(","):
        known = regions(task_class(task))
        names = list(known) if args.regions == "all" else args.regions.split(",")
        for name in names:
            if name not in known:
                raise SystemExit(f"--regions: expected names of {task}'s regions ({', '.join(known)}), got {name!r}")
        out += [(task, name, seed) for seed in range(args.first_seed, args.first_seed + args.seeds) for name in names]
    return out


_ENVS: dict = {}  # per process: (task, region) -> environment, reused across episodes


def episode(job: tuple, action_noise: float) -> dict:
    """One expert episode; a MuJoCo error is a failed episode, its environment made afresh."""
    from gazegoal.envs.oracle import operator_profile
    from gazegoal.envs.recorder import run_episode
    from gazegoal.envs.tasks import make_task

    task, name, seed = job
    if (task, name) not in _ENVS:
        _ENVS[(task, name)] = make_task(task, placements=name)
    env = _ENVS[(task, name)]
    try:
        attempt = run_episode(env, seed, operator_profile(env.operator), images=False, action_noise=action_noise)
        success = attempt.success
    except Exception:  # noqa: BLE001  (as a collection counts it: a failed attempt)
        _ENVS.pop((task, name)).close()
        success = False
    r = env.region
    return {"task": task, "region": name, "distance": r.distance, "unit": r.unit, "seed": seed,
            "action_noise": action_noise, "success": int(success), "steps": env.timestep}


def read(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def table(rows: list[dict]) -> str:
    """Per task and region: the expert's success, its Wilson interval, and whether the study may use
    the region: yes or no once FULL seeds have run in it and in the training region (no as soon as
    it has failed more than MARGIN seeds beyond what the training region can)."""
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        group = (row["task"], row["region"], row["distance"], row["unit"], row["action_noise"])
        groups.setdefault(group, []).append(row)
    lines = [f"| task | region | distance | DART noise | expert success | 95 % Wilson interval "
             f"| usable (at most {MARGIN} of {FULL} seeds more failed than in train) |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for (task, name, distance, unit, noise), members in groups.items():
        k, n = sum(int(r["success"]) for r in members), len(members)
        low, high = wilson(k, n)
        train = expert_counts([r for r in rows if r["action_noise"] == noise], task).get(TRAIN)
        verdict = "reference" if name == TRAIN else expert_verdict(k, n, *train) if train else "open (no train rows)"
        lines.append(f"| {task} | {name} | {f'{float(distance):g} {unit}'.strip()} | {noise} | {k}/{n} ({k / n:.0%}) | "
                     f"{low:.2f} to {high:.2f} | {verdict} |")
    return "\n".join(lines)


def main() -> None:
    args = parse()
    args.results.parent.mkdir(parents=True, exist_ok=True)
    done = {(r["task"], r["region"], int(r["seed"]), float(r["action_noise"])) for r in read(args.results)}
    todo = [job for job in jobs(args) if (*job, args.action_noise) not in done]
    print(f"{len(todo)} episodes to run ({len(done)} in {args.results} already)")
    new = not args.results.exists()
    with args.results.open("a", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=FIELDS)
        if new:
            writer.writeheader()
        pool = (ProcessPoolExecutor(args.workers, mp_context=multiprocessing.get_context("spawn"))
                if args.workers > 1 else None)
        try:
            noise = [args.action_noise] * len(todo)
            for row in (pool.map(episode, todo, noise) if pool else map(episode, todo, noise)):
                writer.writerow(row)
                f.flush()  # on disk as it ends: an interrupted run keeps it
        finally:
            if pool:
                pool.shutdown(cancel_futures=True)
    report = table(read(args.results))
    print(report)
    (args.results.parent / "README.md").write_text(
        "# The scripted expert in each placement region\n\n"
        f"Written by `python train/expert_regions.py` from [{args.results.name}]({args.results.name}), one row per "
        "episode; do not edit by hand. The regions and their distances: `envs/placements.py`, docs/tasks.md.\n\n"
        + report + "\n")


if __name__ == "__main__":
    main()
