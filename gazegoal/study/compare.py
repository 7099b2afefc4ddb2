"""A comparison (``train/compare.py``): one run of :func:`gazegoal.training.run` per setting and
training seed on one dataset, its result rows, the study's per-episode rows of each run and the
results files.

    rows = run_comparison(TrainConfig(goal_source="demo"), ["gaze", "none"], range(3), Path("runs/compare-opencap"))
    write_results(rows, Path("runs/compare-opencap"), TrainConfig(goal_source="demo"), seeds=3)

A setting fixes only the goal scheme (and horizon, and goal input) of its runs; a segmenter
variant and the dose-response's perturbations (:data:`~gazegoal.study.study.COPIED`) train and
are evaluated on copies of the datasets segmented their way, made once under the runs' folder.
Runs already finished are not redone (:func:`gazegoal.training.run` finds them), so a comparison
resumes.
"""

from __future__ import annotations

import csv
import json
import shutil
from dataclasses import replace
from fractions import Fraction
from pathlib import Path

import numpy as np

from gazegoal.data.files import write_csv
from gazegoal.envs.placements import TRAIN, region
from gazegoal.envs.recorder import check_local_workers
from gazegoal.envs.tasks import task_class
from gazegoal.segmentation.pipeline import segment_dataset
from gazegoal.segmentation.segment import SegmenterConfig
from gazegoal.training import TrainConfig, run
from gazegoal.training.cluster import connect
from gazegoal.training.config import region_test_dataset
from gazegoal.training.data import (demo_names, demo_seeds, ensure_dataset, ensure_images, ensure_segmentation,
                                    ensure_test_dataset, split, write_perturbed_oracle)
from gazegoal.training.job import run_all
from gazegoal.training.rollouts import eval_env_kwargs
from gazegoal.training.runs import cpu_kind, evaluation_folder, run_folder

from .plots import result_bars
from .study import (COPIED, PERTURBATIONS, SEGMENTER_VARIANTS, SETTINGS, key, setting_summary, write_run,
                    write_validation_score)

Grid = list[tuple[str, TrainConfig]]  # every run of a comparison: its setting and its configuration


def datasets(base: TrainConfig, setting: str, runs: Path) -> tuple[Path, Path]:
    """The dataset and test set ``setting`` trains and is evaluated on: ``base``'s, or for a setting
    of :data:`~gazegoal.study.study.COPIED` its copies under ``runs``."""
    if setting not in COPIED:
        return Path(base.dataset), Path(base.test_dataset)
    name = key(setting).removeprefix("gaze-")
    return runs / f"dataset-{name}.hdf5", runs / f"testset-{name}.hdf5"


def comparison_grid(base: TrainConfig, settings: list[str], seeds, runs: Path) -> Grid:
    """``base`` with each setting and training seed, each run's folder ``runs/<setting>``: every
    configuration made (and so checked) before any work."""
    grid = []
    for name in settings:
        data, test = datasets(base, name, runs)
        grid += [(name, replace(base, **SETTINGS[name], seed=seed, dataset=str(data), test_dataset=str(test),
                                out=str(runs / key(name)))) for seed in seeds]
    return grid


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


def prepare_datasets(base: TrainConfig, settings: list[str], runs: Path) -> None:
    """Every file the runs read, each made whole here, since runs that read one at once never write
    into it: the dataset (collected once, before any copy is made of it) and its segmentation, each
    region's test set where its evaluation runs on one (every setting is evaluated on its demos),
    each setting's segmented copies and, for image goals, their images."""
    dataset = ensure_dataset(replace(base, seed=0))
    segmentation = ensure_segmentation(dataset)
    tests = {at.eval_region: ensure_test_dataset(replace(at, seed=0), segmentation)
             for at in base.in_regions() if at.uses_test_set}
    for name in settings:
        data, test_set = datasets(base, name, runs)
        copies = {where: Path(region_test_dataset(str(test_set), where)) for where in tests}
        if name in COPIED:
            segmented_copy(dataset, data, name, segmentation)
            for where, test in tests.items():
                segmented_copy(test, copies[where], name, segmentation)
        ensure_segmentation(data)
        for made in (data, *copies.values()):
            if base.goal_images != "none":
                ensure_images(made, base.image_size)


def run_comparison(base: TrainConfig, settings: list[str], seeds, runs: Path, ray: str = "",
                   results: str | Path = "") -> list[dict]:
    """Train and evaluate ``base`` with each of ``settings`` and training ``seeds`` under ``runs``
    (on Ray when ``ray`` names an address, "local" for an instance of one's own), and return the
    rows of ``results.csv`` (:func:`result_rows`). With ``results``, each run's episodes also go
    there as the study's rows (:func:`export_episodes`); locally each run's as it finishes, so an
    interruption keeps them."""
    grid = comparison_grid(base, settings, seeds, runs)
    if ray:  # the cluster joined, or the local workers checked, before any work
        connect(ray)
    else:
        check_local_workers(base.workers)
    runs.mkdir(parents=True, exist_ok=True)
    prepare_datasets(base, settings, runs)
    if ray:
        evaluations = run_all([config for _, config in grid], ray)
        for (name, config), metrics in zip(grid, evaluations):
            export_run(results, name, config, metrics)
    else:
        evaluations = []
        for name, config in grid:
            evaluations.append(run(config))
            export_run(results, name, config, evaluations[-1])
    return result_rows(grid, evaluations)


def export_run(results: str | Path, setting: str, config: TrainConfig, evaluations: list[dict]) -> None:
    """One run's episodes in each region it was evaluated in under ``results`` (nothing without)."""
    if results:
        for at, metrics in zip(config.in_regions(), evaluations):
            export_episodes(Path(results), setting, at, metrics)


def export_episodes(results: Path, setting: str, config: TrainConfig, metrics: dict) -> Path:
    """A run's evaluated episodes in ``config``'s region as the study's rows (:mod:`gazegoal.study.study`).
    An episode's initial state is named by its placement's seed: the collection seed of the demo the
    environment started from (the episode row names it) with demo goals or learned ones on a test
    set's states, the episode's reset seed for a fresh placement. Rollouts from the validation demos
    (``--learned-starts validation``) are no test: they give the run's row its validation score
    alone. Returns the file written."""
    run_dir = run_folder(config, metrics["data"], metrics["segmentation"])
    log = json.loads((run_dir / "train_log.json").read_text())
    kept = next((entry for entry in log if entry.get("kept")), {})
    run = {"task": config.task, "setting": setting, "goal_source": config.goal_source, "seed": config.seed,
           "run": run_dir.name, "kept_epoch": kept.get("epoch", ""), "select_success": kept.get("select_success", ""),
           "select_progress": kept.get("select_progress", ""),
           "trained_on": cpu_kind(json.loads((run_dir / "machine.json").read_text())),
           "evaluated_on": cpu_kind(metrics["machine"]) if "machine" in metrics else ""}
    if config.learned_starts == "validation":
        n = metrics["episodes"]  # exact fractions of the episodes, for the tie rule
        return write_validation_score(results, run, Fraction(round(metrics["success_rate"] * n), n),
                                      Fraction(round(metrics["mean_subtasks_done"] * n), n))
    path = evaluation_folder(config, run_dir, metrics.get("test")) / "episodes.csv"
    with open(path, newline="") as fh:
        episodes = list(csv.DictReader(fh))
    placement = lambda episode: int(episode["seed"])  # noqa: E731
    env_kwargs = eval_env_kwargs(config, *split(Path(config.dataset), config.valid_fraction))
    if config.goal_source == "demo" or "starts" in env_kwargs:
        if any(not e.get("demo") for e in episodes):
            raise ValueError(f"{path}: its episodes do not name the demo they started from (an evaluation made "
                             "before they did); remove the folder and run again to evaluate it anew")
        seeds = demo_seeds(Path(env_kwargs.get("starts", env_kwargs["dataset"])))
        placement = lambda episode: seeds[episode["demo"]]  # noqa: E731
    distance = region(task_class(config.task), config.eval_region).distance
    rows = [{"task": config.task, "setting": setting, "goal_source": config.goal_source, "seed": config.seed,
             "episode": e["episode"], "initial_state": placement(e), "success": e["success"],
             "subtasks_done": e["progress"], "steps": e["length"], "region": config.eval_region,
             "distance": f"{distance:g}", "start_subtask": config.start_subtask} for e in episodes]
    return write_run(results, rows, run, config.eval_region, config.start_subtask)


def result_rows(grid: Grid, evaluations: list[list[dict]]) -> list[dict]:
    """``results.csv``'s rows: one per run and region it was evaluated in (``evaluations``: each
    run's metrics, one per region)."""
    return [{"setting": name, "seed": config.seed, "episodes": metrics["episodes"],
             "success_rate": metrics["success_rate"], "ci_low": metrics["success_ci95"][0],
             "ci_high": metrics["success_ci95"][1], "subgoals": metrics["mean_subgoals_reached"],
             "subtasks_done": metrics["mean_subtasks_done"], "length": metrics["mean_length"], "region": at.eval_region}
            for (name, config), runs in zip(grid, evaluations)
            for at, metrics in zip(config.in_regions(), runs)]


def write_results(rows: list[dict], out: Path, base: TrainConfig, seeds: int) -> list[str]:
    """``results.csv``, ``results.md`` (each setting and region's success over its ``seeds``
    training seeds, 95 % Wilson interval) and ``results.png`` into ``out``; returns results.md's lines."""
    out.mkdir(parents=True, exist_ok=True)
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
    lines = [f"{base.task}, {n_demos} demos, {seeds} seed(s) x {base.eval_episodes} episodes, "
             f"goal source {base.goal_source}, goal slack {base.goal_slack}, action chunk {base.chunk}, "
             f"goal noise {base.goal_noise}", "",
             "| setting | success | 95 % CI | per seed | sub-goals reached | sub-tasks done (physics) |",
             "|---|---|---|---|---|---|"]
    lines += [f"| {s['setting']} | {s['success']}/{s['episodes']} | {s['low']:.2f}-{s['high']:.2f} | {s['per_seed_wins']} | "
              f"{s['subgoals']:.2f} | {s['subtasks_done']:.2f} |" for s in summary]
    (out / "results.md").write_text("\n".join(lines) + "\n")
    result_bars(summary, out / "results.png")
    return lines
