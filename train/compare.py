"""Compare goal schemes downstream: one bc.py run (gazegoal.training.run) for every setting x seed
on one dataset.

    python train/compare.py                          # OpenCap: all settings, fixed horizons 5/10/20, 3 seeds
    python train/compare.py --task MoveFlask --settings gaze,gaze-w5,oracle,fixedH10,none
    python train/compare.py --settings dose           # the dose-response: true boundaries moved, one missing or extra
    python train/compare.py --first-seed 3 --seeds 2  # seeds 3 and 4 alone, beside seeds 0-2 run elsewhere
    python train/compare.py --help                   # every flag: the study's own and bc.py's

Writes ``results.csv``, ``results.md`` and ``results.png`` (success with 95 % Wilson intervals)
into ``--out``. Every bc.py flag is accepted and applies to every run (with the study's defaults
below); a setting fixes only the goal scheme (and horizon) and, for the segmenter variants, the
dataset: ``gaze-norefine`` (no refinement across demos: does the segmenter's consistency matter
downstream?), ``gaze-w5`` (a 5-step median window, which MoveFlask's short saccades need) and the
dose-response's ``oracle +k`` / ``oracle missing`` / ``oracle extra`` (the true boundaries moved k
steps or one dropped or added: how much segmentation error a policy tolerates) train on a copy of
the dataset segmented their way. ``--results docs/results`` also writes every evaluated episode
as the study's rows, which ``train/report.py`` turns into the results page. Runs already finished
(their evaluation's ``metrics.json`` exists) are not redone, so an interrupted comparison resumes.
The runs and segmented copies live in ``--runs`` (default: ``--out``); a policy evaluated another
way (goal source, episodes; with ``--select nll`` also ``--goal-slack``) is not trained again, so
the same policies can be compared under other evaluations::

    python train/compare.py --goal-source learned --runs runs/compare-opencap --out runs/compare-opencap-learned

With ``--eval-placements train,y-2cm`` each policy is evaluated in every region named (trained
once); the results have a row per setting, seed and region (``gaze @ y-2cm`` in the table), and
``--results`` writes a file of rows per run and region, each row naming its region and distance.

With ``--ray`` every run is a Ray task (``--ray ADDRESS`` joins a cluster: docs/cluster.md); the
run folders, names and results are those of a local comparison, which either can resume.
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from gazegoal import logs
from gazegoal.data.dataset import DatasetError
from gazegoal.data.files import write_csv
from gazegoal.envs.placements import TRAIN, region
from gazegoal.envs.tasks import task_class
from gazegoal.envs.recorder import check_local_workers
from gazegoal.segmentation.pipeline import segment_dataset
from gazegoal.study.plots import result_bars
from gazegoal.segmentation.segment import SegmenterConfig
from gazegoal.study.study import (COPIED, GROUPS, PERTURBATIONS, SEEDS, SEGMENTER_VARIANTS, SETTINGS, key,
                                  setting_summary, write_run)
from gazegoal.training import TrainConfig, run
from gazegoal.training.config import RAY_ADDRESSES, add_fields, arg, build, region_test_dataset
from gazegoal.training.cluster import connect
from gazegoal.training.job import run_all
from gazegoal.training.data import (demo_names, demo_seeds, ensure_dataset, ensure_images, ensure_segmentation,
                                    ensure_test_dataset, split, write_perturbed_oracle)
from gazegoal.training.rollouts import eval_env_kwargs
from gazegoal.training.runs import cpu_kind, evaluation_folder, run_folder


@dataclass
class StudyConfig:
    """The grid around the runs: which settings, how many training seeds, where results go."""

    settings: str = arg("all", "comma-separated names from SETTINGS (spaces and '=' dropped: fixedH10, oracle+5), or a "
                               "group: all (docs/hypotheses.md's settings: neither gaze-w5 nor the dose-response's), "
                               "dose (oracle and its perturbations)")
    seeds: int = arg(SEEDS, "training seeds per setting, counted from --first-seed (0, 1, ... by default)")
    first_seed: int = arg(0, "the first training seed: --first-seed 3 --seeds 2 trains seeds 3 and 4 (more seeds for a "
                             "study whose earlier runs are elsewhere; a run's name and weights depend on its seed alone)")
    out: str = arg("", "folder of the results files; default runs/compare-<task>")
    runs: str = arg("", "folder of the bc.py runs and segmented copies; default --out")
    ray: str = arg("", "run the grid as Ray tasks, one per run: --ray (a local instance) or --ray ADDRESS (a "
                       f"cluster: {', '.join(RAY_ADDRESSES)}); the same results as without", const="local")
    results: str = arg("", "also write every evaluated episode under this folder, one CSV per run (docs/results for "
                           "the study, which train/report.py reads)")


# bc.py's defaults that a study changes: demo goals, on the test set's 50 demos (which isolate the goal
# scheme from the sub-goal predictor)
STUDY_DEFAULTS = {"goal_source": "demo"}
# what a setting and a seed fix in each run (and --ray, which is the study's: a run is one task)
PER_RUN = ("goals", "horizon", "goal_input", "seed", "out", "ray")  # the goal input is a setting's ("gaze relative")

def parse_args(argv: list[str] | None = None) -> tuple[StudyConfig, TrainConfig]:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
                                     allow_abbrev=False)
    add_fields(parser.add_argument_group("the study"), StudyConfig)
    add_fields(parser.add_argument_group("every run (bc.py's flags)"), TrainConfig, exclude=PER_RUN, **STUDY_DEFAULTS)
    values = vars(parser.parse_args(argv))
    # --ray is the study's (a run is one task), not its runs' (which would evaluate in chunks)
    study, base = build(StudyConfig, values, parser), build(TrainConfig, {**values, "ray": ""}, parser)
    known = [key(name) for name in SETTINGS]
    unknown = set(study.settings.split(",")) - set(known) - set(GROUPS)
    if unknown:
        parser.error(f"--settings: expected names from {', '.join(known)} or {' or '.join(GROUPS)}, got {sorted(unknown)}")
    if study.seeds < 1:
        parser.error(f"--seeds: expected an integer >= 1, got {study.seeds}")
    if study.first_seed < 0:
        parser.error(f"--first-seed: expected an integer >= 0, got {study.first_seed}")
    if base.eval_episodes < 1:
        parser.error(f"--eval-episodes: expected an integer >= 1 (a study compares evaluations), got {base.eval_episodes}")
    study.out = study.out or f"runs/compare-{base.task.lower()}"
    study.runs = study.runs or study.out
    return study, base


def segmented_copy(dataset: Path, copy: Path, setting: str, segmentation: dict) -> None:
    """``copy``: the dataset segmented as ``setting`` asks: its own ``segmentation`` varied, or the
    true boundaries perturbed (demos and train/valid split unchanged); bc.py keeps a segmentation it finds."""
    if not copy.exists():
        partial = copy.with_suffix(".partial")
        shutil.copy(dataset, partial)
        if setting in PERTURBATIONS:
            write_perturbed_oracle(partial, **PERTURBATIONS[setting])
        else:
            config = SegmenterConfig.from_dict({**segmentation, **SEGMENTER_VARIANTS[setting]})
            print(segment_dataset(partial, config, write=True).summary())
        partial.rename(copy)  # an interrupted segmentation leaves no half-written copy behind


def main(argv: list[str] | None = None) -> int:
    study, base = parse_args(argv)
    logs.configure(base.verbose)
    out, runs = Path(study.out), Path(study.runs)
    asked = study.settings.split(",")
    chosen = [n for n in SETTINGS if key(n) in asked or any(n in GROUPS.get(group, ()) for group in asked)]
    copy = lambda kind, n: runs / f"{kind}-{key(n).removeprefix('gaze-')}.hdf5"  # noqa: E731
    data_of = {n: copy("dataset", n) if n in COPIED else Path(base.dataset) for n in chosen}
    test_of = {n: copy("testset", n) if n in COPIED else Path(base.test_dataset) for n in chosen}
    try:
        # every run's configuration is checked, and the cluster joined, before any work
        grid = [(name, replace(base, **SETTINGS[name], seed=seed, dataset=str(data_of[name]),
                               test_dataset=str(test_of[name]), out=str(runs / key(name))))
                for name in chosen for seed in range(study.first_seed, study.first_seed + study.seeds)]
        if study.ray:
            connect(study.ray)
        else:
            check_local_workers(base.workers)
        out.mkdir(parents=True, exist_ok=True)
        runs.mkdir(parents=True, exist_ok=True)
        dataset = ensure_dataset(replace(base, seed=0))  # collected once, before any copy is made of it
        segmentation = ensure_segmentation(dataset)
        # each region's test set too, when its evaluation runs on one (every setting is evaluated on its demos)
        tests = {at.eval_region: ensure_test_dataset(replace(at, seed=0), segmentation)
                 for at in base.in_regions() if at.uses_test_set}
        for name in chosen:  # each file made whole here: runs that read one at once never write into it
            copies = {where: Path(region_test_dataset(str(test_of[name]), where)) for where in tests}
            if name in COPIED:
                segmented_copy(dataset, data_of[name], name, segmentation)
                for where, test in tests.items():
                    segmented_copy(test, copies[where], name, segmentation)
            ensure_segmentation(data_of[name])
            for made in (data_of[name], *copies.values()):
                if base.goal_images != "none":
                    ensure_images(made, base.image_size)
        if study.ray:
            results = run_all([config for _, config in grid], study.ray)
        else:
            results = []
            for name, config in grid:  # each run's rows are written as it finishes: an interruption keeps them
                results.append(run(config))
                if study.results:
                    for at, metrics in zip(config.in_regions(), results[-1]):
                        export_episodes(Path(study.results), name, at, metrics)
    except (DatasetError, FloatingPointError, ValueError) as exc:
        if base.debug:
            raise
        print(f"compare.py: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # finished runs are on disk; the same command resumes
        print("\ncompare.py: interrupted; finished runs are kept (run the same command to resume)", file=sys.stderr)
        return 130
    rows = [{"setting": name, "seed": config.seed, "episodes": metrics["episodes"],
             "success_rate": metrics["success_rate"], "ci_low": metrics["success_ci95"][0],
             "ci_high": metrics["success_ci95"][1], "subgoals": metrics["mean_subgoals_reached"],
             "subtasks_done": metrics["mean_subtasks_done"], "length": metrics["mean_length"], "region": at.eval_region}
            for (name, config), evaluations in zip(grid, results)
            for at, metrics in zip(config.in_regions(), evaluations)]
    write_results(rows, out, study, base)
    if study.results:
        if study.ray:
            for (name, config), evaluations in zip(grid, results):
                for at, metrics in zip(config.in_regions(), evaluations):
                    export_episodes(Path(study.results), name, at, metrics)
        print(f"the episodes of {len(grid)} runs are in {study.results}/{base.task}/")
    return 0


def export_episodes(results: Path, setting: str, config: TrainConfig, metrics: dict) -> Path:
    """A run's evaluated episodes in ``config``'s region as the study's rows (:mod:`gazegoal.study.study`).
    An episode's initial state is named by its placement's seed: the collection seed of the demo the
    environment started from with demo goals (the episode row names it), the episode's reset seed
    with learned ones (a fresh placement)."""
    run_dir = run_folder(config, metrics["data"], metrics["segmentation"])
    path = evaluation_folder(config, run_dir, metrics.get("test")) / "episodes.csv"
    with open(path, newline="") as fh:
        episodes = list(csv.DictReader(fh))
    placement = lambda episode: int(episode["seed"])  # noqa: E731
    if config.goal_source == "demo":
        if any(not e.get("demo") for e in episodes):
            raise ValueError(f"{path}: its episodes do not name the demo they started from (an evaluation made "
                             "before they did); remove the folder and run again to evaluate it anew")
        where = eval_env_kwargs(config, *split(Path(config.dataset), config.valid_fraction))["dataset"]
        seeds = demo_seeds(Path(where))
        placement = lambda episode: seeds[episode["demo"]]  # noqa: E731
    distance = region(task_class(config.task), config.eval_region).distance
    rows = [{"task": config.task, "setting": setting, "goal_source": config.goal_source, "seed": config.seed,
             "episode": e["episode"], "initial_state": placement(e), "success": e["success"],
             "subtasks_done": e["progress"], "steps": e["length"], "region": config.eval_region,
             "distance": f"{distance:g}", "start_subtask": 0} for e in episodes]
    log = json.loads((run_dir / "train_log.json").read_text())
    kept = next((entry for entry in log if entry.get("kept")), {})
    return write_run(results, rows, {"task": config.task, "setting": setting, "goal_source": config.goal_source,
                                     "seed": config.seed, "run": run_dir.name, "kept_epoch": kept.get("epoch", ""),
                                     "select_success": kept.get("select_success", ""),
                                     "select_progress": kept.get("select_progress", ""),
                                     "trained_on": cpu_kind(json.loads((run_dir / "machine.json").read_text())),
                                     "evaluated_on": cpu_kind(metrics["machine"]) if "machine" in metrics else ""},
                     config.eval_region)


def write_results(rows: list[dict], out: Path, study: StudyConfig, base: TrainConfig) -> None:
    write_csv(out / "results.csv", rows)
    summary = []
    for setting, where in dict.fromkeys((r["setting"], r["region"]) for r in rows):
        group = [r for r in rows if (r["setting"], r["region"]) == (setting, where)]
        label = setting if where == TRAIN else f"{setting} @ {where}"
        summary.append(setting_summary(label, [int(round(r["success_rate"] * r["episodes"])) for r in group],
                                       [r["episodes"] for r in group],
                                       subgoals=float(np.mean([r["subgoals"] for r in group])),
                                       subtasks_done=float(np.mean([r["subtasks_done"] for r in group]))))
    n_demos = len(demo_names(Path(base.dataset)))
    lines = [f"{base.task}, {n_demos} demos, {study.seeds} seed(s) x {base.eval_episodes} episodes, "
             f"goal source {base.goal_source}, goal slack {base.goal_slack}, action chunk {base.chunk}, "
             f"goal noise {base.goal_noise}", "",
             "| setting | success | 95 % CI | per seed | sub-goals reached | sub-tasks done (physics) |",
             "|---|---|---|---|---|---|"]
    lines += [f"| {s['setting']} | {s['success']}/{s['episodes']} | {s['low']:.2f}-{s['high']:.2f} | {s['per_seed_wins']} | "
              f"{s['subgoals']:.2f} | {s['subtasks_done']:.2f} |" for s in summary]
    (out / "results.md").write_text("\n".join(lines) + "\n")
    result_bars(summary, out / "results.png")
    print("\n".join(lines))


if __name__ == "__main__":
    sys.exit(main())
