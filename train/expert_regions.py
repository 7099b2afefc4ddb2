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
from dataclasses import dataclass, field, fields
from pathlib import Path

from gazegoal.envs.tasks import TASKS
from gazegoal.study.expert import expert_jobs, measure_expert, write_expert_page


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


def main() -> None:
    args = parse()
    try:
        jobs = expert_jobs(args.tasks.split(","), args.regions, range(args.first_seed, args.first_seed + args.seeds))
    except ValueError as exc:
        raise SystemExit(str(exc)) from None
    measure_expert(args.results, jobs, args.action_noise, args.workers)
    print(write_expert_page(args.results))


if __name__ == "__main__":
    main()
