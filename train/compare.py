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
import sys
from dataclasses import dataclass
from pathlib import Path

from gazegoal import logs
from gazegoal.data.dataset import DatasetError
from gazegoal.study.study import SEEDS, named_settings
from gazegoal.training import TrainConfig
from gazegoal.training.config import RAY_ADDRESSES, add_fields, arg, build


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
    try:
        named_settings(study.settings)
    except ValueError as exc:
        parser.error(str(exc))
    if study.seeds < 1:
        parser.error(f"--seeds: expected an integer >= 1, got {study.seeds}")
    if study.first_seed < 0:
        parser.error(f"--first-seed: expected an integer >= 0, got {study.first_seed}")
    if base.eval_episodes < 1:
        parser.error(f"--eval-episodes: expected an integer >= 1 (a study compares evaluations), got {base.eval_episodes}")
    study.out = study.out or f"runs/compare-{base.task.lower()}"
    study.runs = study.runs or study.out
    return study, base


def main(argv: list[str] | None = None) -> int:
    study, base = parse_args(argv)
    logs.configure(base.verbose)
    from gazegoal.study.compare import run_comparison, write_results  # torch and the simulator: not for --help

    settings = named_settings(study.settings)
    seeds = range(study.first_seed, study.first_seed + study.seeds)
    try:
        rows = run_comparison(base, settings, seeds, Path(study.runs), ray=study.ray, results=study.results)
    except (DatasetError, FloatingPointError, ValueError) as exc:
        if base.debug:
            raise
        print(f"compare.py: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # finished runs are on disk; the same command resumes
        print("\ncompare.py: interrupted; finished runs are kept (run the same command to resume)", file=sys.stderr)
        return 130
    print("\n".join(write_results(rows, Path(study.out), base, study.seeds)))
    if study.results:
        print(f"the episodes of {len(settings) * study.seeds} runs are in {study.results}/{base.task}/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
