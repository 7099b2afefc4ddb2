"""The downstream study (docs/hypotheses.md): its settings and hypotheses, every evaluated episode
as one row of a per-run CSV, and paired differences between settings, which
:mod:`gazegoal.study.intervals` turns into an interval and a verdict.

Files, under one results folder (``docs/results/`` for the study)::

    <task>/<setting>-<goal_source>-s<seed>.csv   one row per episode (EPISODE_FIELDS) in the training
                                                  region; -<region> before .csv in another
                                                  (the generalisation study, docs/results-generalization/),
                                                  -subtask<k> for episodes started at sub-task k
    <task>/runs.csv                               one row per run: its folder, kept epoch and selection score,
                                                  the CPUs that trained and evaluated it (RUN_FIELDS),
                                                  its learned goals' validation score where run

A run gives the same weights bit for bit only on the same kind of CPU (docs/training.md), so the
run's row names the machines; rows of runs made before 2026-12-19 leave them blank.

A pair of settings is compared in one placement region and from one start sub-task on the training
seeds both have, episode by episode: the same training seed, episode index and initial state (a
mismatch is refused, not averaged over).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import numpy as np

from gazegoal.data.files import write_csv
from gazegoal.envs.placements import TRAIN
from gazegoal.envs.tasks import TASKS
from gazegoal.goals.schemes import GOAL_SOURCES
from gazegoal.training.success import wilson

EPISODE_FIELDS = ("task", "setting", "goal_source", "seed", "episode", "initial_state", "success", "subtasks_done",
                  "steps", "region", "distance", "start_subtask")
# the columns the generalisation study added (the placement region, its distance from the training
# region in the region's unit, the true sub-task an episode started in), with the values that rows
# written before them stand for: every episode of the first study started at the beginning, in training
LATER_FIELDS = {"region": TRAIN, "distance": "0", "start_subtask": "0"}
RUN_FIELDS = ("task", "setting", "goal_source", "seed", "run", "kept_epoch", "select_success", "select_progress",
              "trained_on", "evaluated_on", "valid_success", "valid_progress")
# a learned-goal row's validation rollouts with its own source (--learned-starts validation), which
# that evaluation alone writes and every later evaluation of the run keeps
VALIDATION_FIELDS = ("valid_success", "valid_progress")
# the lines around the headline table that train/report.py writes into the findings page (docs/findings.md)
HEADLINE = ("<!-- headline: train/report.py writes the table below; do not edit by hand -->", "<!-- /headline -->")
RELATIVE = "gaze relative"  # the generalisation study's gaze sub-goals on the relative goal input (G4)
# the study's settings: what each fixes in its runs (TrainConfig fields), in the order pages list them
SETTINGS = {
    "gaze": {"goals": "gaze"},
    "gaze-norefine": {"goals": "gaze"},
    "gaze-w5": {"goals": "gaze"},
    "oracle": {"goals": "oracle"},
    "fixed H=5": {"goals": "fixed", "horizon": 5},
    "fixed H=10": {"goals": "fixed", "horizon": 10},
    "fixed H=20": {"goals": "fixed", "horizon": 20},
    "final": {"goals": "final"},
    "none": {"goals": "none"},
    RELATIVE: {"goals": "gaze", "goal_input": "relative"},
}
# H1's candidates, the best of which on the validation split is compared with gaze
FIXED = tuple(name for name, fixes in SETTINGS.items() if fixes["goals"] == "fixed")
# settings that train gaze goals on a copy of the dataset segmented their way: a segmenter variant
# (SegmenterConfig fields that differ from bc.py's position-only default) ...
SEGMENTER_VARIANTS = {"gaze-norefine": {"refine": False}, "gaze-w5": {"window": 5}}
# ... or, for D, the dose-response, the true boundaries perturbed (gazegoal.goals.schemes.perturb_boundaries),
# each compared with "oracle" (k = 0); a perturbation is tolerated when X - oracle's interval lies above DOSE_MARGIN
PERTURBATIONS = {**{f"oracle {k:+d}": {"shift": k} for k in (-20, -10, -5, -2, 2, 5, 10, 20)},
                 "oracle missing": {"count": -1}, "oracle extra": {"count": 1}}
DOSE_MARGIN = -0.10
SETTINGS |= {name: {"goals": "gaze"} for name in PERTURBATIONS}
COPIED = {**SEGMENTER_VARIANTS, **PERTURBATIONS}
# "all" is docs/hypotheses.md's settings; gaze-w5 (a segmenter ablation) and the generalisation
# study's relative input run only when named
GROUPS = {"all": [n for n in SETTINGS if n not in (*PERTURBATIONS, "gaze-w5", RELATIVE)],
          "dose": ["oracle", *PERTURBATIONS]}
# a goal source of an exploratory question of docs/hypotheses.md: its rows are described on the page,
# never given a verdict; the hypotheses are tested on the other SOURCES
EXPLORATORY = {"learned-windows": "E2"}
SOURCES = tuple(source for source in GOAL_SOURCES if source not in EXPLORATORY)
MAIN_TASKS = ("OpenCap", "WrapCandy")  # where the main comparisons (H1-H3) have MAIN_SEEDS training seeds
MAIN_SEEDS, SEEDS = 5, 3  # docs/hypotheses.md's replication: main comparisons on MAIN_TASKS, everything else


@dataclass(frozen=True)
class SideStudy:
    """A study run beside the main one, in its own folder ``docs/results-<name>/`` (docs/hypotheses.md):
    what it is, the ``tasks`` and ``settings`` it plans (each at :func:`seeds_planned`'s seeds, with
    each of :data:`SOURCES`); ``headline``: its comparisons join the study's in the headline."""

    about: str
    tasks: tuple[str, ...]
    settings: tuple[str, ...]
    headline: bool = False

    def __post_init__(self):
        for field, names, known in (("tasks", self.tasks, TASKS), ("settings", self.settings, SETTINGS)):
            if set(names) - set(known):
                raise ValueError(f"SideStudy {self.about!r}: expected {field} from {', '.join(known)}, "
                                 f"got {sorted(set(names) - set(known))}")


SIDE_STUDIES = {
    "results-100demos": SideStudy("E1, OpenCap with 100 demos", ("OpenCap",), ("gaze", "none", "fixed H=10")),
    "results-wrapcandy-recollected": SideStudy("WrapCandy's whole study on its data collected again on 2026-12-21",
                                               ("WrapCandy",), (*GROUPS["all"], *PERTURBATIONS), headline=True),
}


def side_of(results: Path) -> str:
    """The side study a results folder holds, as its name's suffix (``-100demos`` for
    ``docs/results-100demos``); "" for the study's own folder (``docs/results``)."""
    name = Path(results).name
    return name.removeprefix("results") if name.startswith("results-") else ""


def key(setting: str) -> str:
    """A setting's name in flags and file names: spaces and '=' dropped (fixedH10, oracle+5)."""
    return setting.replace(" ", "").replace("=", "")


def named_settings(names: str) -> list[str]:
    """The settings that comma-separated ``names`` asks for (each a :func:`key` of :data:`SETTINGS` or
    a group of :data:`GROUPS`), in SETTINGS' order; an unknown name is a ValueError."""
    asked = names.split(",")
    known = [key(name) for name in SETTINGS]
    unknown = set(asked) - set(known) - set(GROUPS)
    if unknown:
        raise ValueError(f"--settings: expected names from {', '.join(known)} or {' or '.join(GROUPS)}, "
                         f"got {sorted(unknown)}")
    return [n for n in SETTINGS if key(n) in asked or any(n in GROUPS.get(group, ()) for group in asked)]


@dataclass(frozen=True)
class Hypothesis:
    """gaze - ``against`` > ``margin``, on ``tasks`` (empty: every task); ``main``: one of the main
    comparisons, which have more training seeds on :data:`MAIN_TASKS`."""

    name: str
    against: str  # a setting, or "best fixed" (the fixed horizon whose selection rollouts did best)
    margin: float
    tasks: tuple[str, ...] = ()
    main: bool = False

    def seeds_required(self, task: str) -> int:
        """docs/hypotheses.md's replication, before which a verdict is only interim."""
        return MAIN_SEEDS if self.main and task in MAIN_TASKS else SEEDS

    def applies(self, task: str) -> bool:
        return not self.tasks or task in self.tasks

    @property
    def sides(self) -> tuple[str, ...]:
        """The settings its two sides are drawn from (every fixed horizon is a candidate for H1)."""
        return ("gaze", *FIXED) if self.against == "best fixed" else ("gaze", self.against)


HYPOTHESES = (
    Hypothesis("H1", "best fixed", 0.0, main=True),
    Hypothesis("H2", "none", 0.0, main=True),
    Hypothesis("H3", "oracle", -0.10, main=True),
    Hypothesis("H4", "gaze-norefine", 0.0, ("OpenCap",)),
    Hypothesis("H5", "final", 0.0, ("WrapCandy", "OpenCap")),
)


def seeds_planned(task: str, setting: str) -> int:
    """The training seeds ``setting`` runs with on ``task``: the most any hypothesis comparing it
    there needs; :data:`SEEDS` for the rest (D's perturbations, a setting no hypothesis claims on that task)."""
    return max((h.seeds_required(task) for h in HYPOTHESES if h.applies(task) and setting in h.sides), default=SEEDS)


def episode_file(results: Path, task: str, setting: str, goal_source: str, seed: int, region: str = TRAIN,
                 start_subtask: int = 0) -> Path:
    where = ("" if region == TRAIN else f"-{region}") + (f"-subtask{start_subtask}" if start_subtask else "")
    return Path(results) / task / f"{key(setting)}-{goal_source}-s{seed}{where}.csv"


def write_run(results: Path, episodes: list[dict], run: dict, region: str = TRAIN, start_subtask: int = 0) -> Path:
    """One run's episode rows in ``region`` (started at sub-task ``start_subtask``) into their own
    file, and its row into ``<task>/runs.csv`` (replacing an earlier row of the same task, setting,
    goal source and seed: one training, however many evaluations it had). Returns the episode file."""
    path = episode_file(results, run["task"], run["setting"], run["goal_source"], run["seed"], region, start_subtask)
    for row in episodes:
        if row.get("region", region) != region:
            raise ValueError(f"{path}: episode {row.get('episode')} is from region {row['region']!r}, not {region!r}")
    write_csv(path, [LATER_FIELDS | {"region": region} | row for row in episodes], EPISODE_FIELDS)
    write_run_row(results, run)
    return path


def write_run_row(results: Path, run: dict) -> Path:
    """``run``'s row in ``<task>/runs.csv``, in place of an earlier row of the same setting, goal
    source and seed; an earlier row of the same run folder gives it its :data:`VALIDATION_FIELDS`
    where ``run`` has none. Returns the file."""
    index = Path(results) / run["task"] / "runs.csv"
    rows = _read(index) if index.exists() else []
    earlier = _same_run(rows, run)
    kept = {k: earlier.get(k, "") for k in VALIDATION_FIELDS} if earlier.get("run") == str(run["run"]) else {}
    others = [row for row in rows if row is not earlier]
    order = lambda row: (str(row["setting"]), str(row["goal_source"]), int(row["seed"]))  # noqa: E731  (stable diffs)
    index.parent.mkdir(parents=True, exist_ok=True)
    write_csv(index, sorted(others + [kept | run], key=order), RUN_FIELDS)
    return index


def write_validation_score(results: Path, run: dict, success: Fraction, progress: Fraction) -> Path:
    """A run's validation score with its learned goal source (:data:`VALIDATION_FIELDS`, exact
    fractions) set in its row of ``<task>/runs.csv``: the earlier row of the same run folder keeps
    the rest (its test evaluation's machine), or ``run`` is the row. Returns the file."""
    index = Path(results) / run["task"] / "runs.csv"
    earlier = _same_run(_read(index), run) if index.exists() else {}
    row = earlier if earlier.get("run") == str(run["run"]) else run
    return write_run_row(results, row | {"valid_success": str(success), "valid_progress": str(progress)})


def _same_run(rows: list[dict], run: dict) -> dict:
    """The row of ``rows`` with ``run``'s setting, goal source and seed, or {} (one at most: each
    write replaces it)."""
    return next((row for row in rows if all(str(row[k]) == str(run[k]) for k in ("setting", "goal_source", "seed"))),
                {})


def _read(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def load_episode_rows(results: Path) -> list[dict]:
    """Every episode row under ``results`` (success, counts and distance as numbers; a file from
    before :data:`LATER_FIELDS` reads their training-region values)."""
    required = [name for name in EPISODE_FIELDS if name not in LATER_FIELDS]
    rows = []
    for path in sorted(Path(results).glob("*/*.csv")):
        if path.name == "runs.csv" or path.parent.name not in TASKS:  # a folder of its own (the expert's table)
            continue
        for row in _read(path):
            missing = set(required) - set(row)
            if missing:
                raise ValueError(f"{path}: expected the columns {', '.join(required)}, missing {sorted(missing)}")
            row = LATER_FIELDS | row
            try:
                rows.append(row | {"seed": int(row["seed"]), "episode": int(row["episode"]),
                                   "success": row["success"] in ("True", "1"),
                                   "subtasks_done": int(row["subtasks_done"]), "steps": int(row["steps"]),
                                   "distance": float(row["distance"]), "start_subtask": int(row["start_subtask"])})
            except (TypeError, ValueError) as exc:  # a short row reads None, a bad one not a number
                raise ValueError(f"{path}: episode row {row.get('episode')!r}: expected whole numbers in seed, "
                                 f"episode, subtasks_done, steps and start_subtask and a number in distance "
                                 f"({exc})") from None
    return rows


def load_runs(results: Path) -> list[dict]:
    """Every run's row under ``results`` (``<task>/runs.csv``: RUN_FIELDS, as the file has them)."""
    return [row for path in sorted(Path(results).glob("*/runs.csv")) if path.parent.name in TASKS for row in _read(path)]


def successes(rows: list[dict], task: str, setting: str, goal_source: str, region: str = TRAIN,
              start_subtask: int = 0, field: str = "success") -> dict[int, dict[tuple, bool | int]]:
    """Per training seed, ``(episode, initial_state) -> success`` of one setting in one region, the
    episodes started at sub-task ``start_subtask`` (0: from the first state); ``rows`` as
    :func:`load_episode_rows` reads them (every field of EPISODE_FIELDS). ``field`` names another
    outcome of the same episodes to return instead (``subtasks_done``)."""
    out: dict[int, dict[tuple, bool | int]] = {}
    wanted = (task, setting, goal_source, region, start_subtask)
    for r in rows:
        if (r["task"], r["setting"], r["goal_source"], r["region"], r["start_subtask"]) == wanted:
            episodes = out.setdefault(r["seed"], {})
            if (r["episode"], r["initial_state"]) in episodes:
                start = f" from sub-task {start_subtask}" if start_subtask else ""
                raise ValueError(f"{task} {setting!r} {goal_source} seed {r['seed']}: episode {r['episode']}{start} "
                                 f"in {region} appears twice; one run's file per seed, region and start")
            episodes[(r["episode"], r["initial_state"])] = r[field]
    return out


def reruns(first: list[dict], again: list[dict]) -> list[dict]:
    """Each run of ``again`` (its episode rows from a second evaluation, on another machine) beside its
    first evaluation in ``first``: both runs' successes and how many episodes changed outcome or
    length. The two must hold the same episodes and initial states."""
    def by_run(rows):
        out: dict[tuple, dict[tuple, dict]] = {}
        for r in rows:
            episode = (r["region"], r["episode"], r["initial_state"])
            out.setdefault((r["task"], r["setting"], r["goal_source"], r["seed"]), {})[episode] = r
        return out

    before, out = by_run(first), []
    for run, episodes in sorted(by_run(again).items()):
        name = f"{run[0]} {run[1]!r} {run[2]} seed {run[3]}"
        if run not in before:
            raise ValueError(f"{name}: evaluated again but not in the first evaluation's files")
        if before[run].keys() != episodes.keys():
            raise ValueError(f"{name}: the second evaluation's episodes and initial states are not the first's")
        pairs = [(before[run][k], episodes[k]) for k in sorted(episodes)]
        out.append({"task": run[0], "setting": run[1], "goal_source": run[2], "seed": run[3], "episodes": len(pairs),
                    "first": sum(a["success"] for a, _ in pairs), "again": sum(b["success"] for _, b in pairs),
                    "outcome_changed": sum(a["success"] != b["success"] for a, b in pairs),
                    "steps_changed": sum(a["steps"] != b["steps"] for a, b in pairs)})
    return out


def setting_summary(setting: str, wins: list[int], episodes: list[int], **means: float) -> dict:
    """One setting's row of a results table and its bar (:func:`gazegoal.study.plots.result_bars`) from
    each training seed's successes and episodes: the total, its 95 % Wilson interval, each seed's
    rate (``per_seed``) and count (``per_seed_wins``, as the tables print it), and ``means`` as given."""
    success, n = sum(wins), sum(episodes)
    low, high = wilson(success, n)
    return {"setting": setting, "success": success, "episodes": n, "low": low, "high": high,
            "per_seed": [w / e for w, e in zip(wins, episodes)], "per_seed_wins": "/".join(map(str, wins)), **means}


def paired(rows: list[dict], task: str, goal_source: str, a: str, b: str, region: str = TRAIN,
           start_subtask: int = 0) -> dict[int, np.ndarray]:
    """Per training seed both settings have, success of ``a`` minus success of ``b`` per episode in
    ``region``, the episodes started at sub-task ``start_subtask``."""
    of_a, of_b = (successes(rows, task, setting, goal_source, region, start_subtask) for setting in (a, b))
    diffs = {}
    for seed in sorted(set(of_a) & set(of_b)):
        if of_a[seed].keys() != of_b[seed].keys():
            where = "" if region == TRAIN else f" in {region}"
            raise ValueError(f"{task} {goal_source} seed {seed}: {a!r} and {b!r} were not evaluated on the same "
                             f"episodes and initial states{where}; they cannot be paired")
        keys = sorted(of_a[seed])
        diffs[seed] = np.array([int(of_a[seed][k]) - int(of_b[seed][k]) for k in keys])
    return diffs


def selection_scores(runs: list[dict], task: str, settings: tuple[str, ...] = FIXED,
                     goal_source: str = "demo") -> dict[str, dict[int, tuple[Fraction, Fraction]]]:
    """Per setting of ``settings`` (the fixed horizons) that has run on ``task``, per training seed,
    its kept checkpoint's success and sub-tasks done on the validation demos, never the test
    episodes, as exact fractions of the rollouts' own counts, so that equal scores compare equal.
    With demo goals those of the selection (the validation demos with their own goals; a seed counts
    once: its learned-goal row evaluates the same policy); with a learned ``goal_source`` its rows'
    rollouts from the validation demos' states with that source (:data:`VALIDATION_FIELDS`)."""
    success, progress = ("select_success", "select_progress") if goal_source == "demo" else VALIDATION_FIELDS
    scores: dict[str, dict[int, tuple[Fraction, Fraction]]] = {}
    for r in runs:
        if (r["task"] == task and r["setting"] in settings and r.get(success) not in ("", None)
                and (goal_source == "demo" or r["goal_source"] == goal_source)):
            scores.setdefault(r["setting"], {})[int(r["seed"])] = (Fraction(str(r[success])),
                                                                   Fraction(str(r[progress])))
    return scores


def fixed_ranking(runs: list[dict], task: str,
                  goal_source: str = "demo") -> list[tuple[str, tuple[Fraction, Fraction]]]:
    """The fixed horizons best first, each with its mean validation (success, sub-tasks done) over its
    seeds (:func:`selection_scores` under ``goal_source``): more success first, then more sub-tasks
    done, then the shorter horizon (docs/hypotheses.md's tie rule, on exact means); empty until every
    horizon has run (H1 is against the best of all three, never of those that happen to have run)."""
    scores = selection_scores(runs, task, goal_source=goal_source)
    if len(scores) < len(FIXED):
        return []
    means = {setting: tuple(sum(v[i] for v in scores[setting].values()) / len(scores[setting]) for i in (0, 1))
             for setting in FIXED}
    return sorted(means.items(), key=lambda item: (-item[1][0], -item[1][1], FIXED.index(item[0])))


def best_fixed(runs: list[dict], task: str, goal_source: str = "demo") -> str | None:
    """The fixed horizon :func:`fixed_ranking` puts first under ``goal_source``; None until every
    horizon has run. The first study's H1 takes the demo-goal choice for both goal sources (its
    selection rollouts alone ran on the validation demos); the generalisation study's G3 chooses
    under each source."""
    ranking = fixed_ranking(runs, task, goal_source)
    return ranking[0][0] if ranking else None


def tied_with_best(runs: list[dict], task: str, goal_source: str = "demo") -> list[str]:
    """The fixed horizons whose validation scores under ``goal_source`` equal the best's exactly (the
    tie rule chose between them)."""
    ranking = fixed_ranking(runs, task, goal_source)
    return [setting for setting, score in ranking[1:] if score == ranking[0][1]]


def fixed_seeds(runs: list[dict], task: str, goal_source: str = "demo") -> int:
    """The fewest training seeds any fixed horizon has a validation score for on ``task`` under
    ``goal_source``: until each has all its seeds, the choice of the horizon, and so H1's or G3's
    verdict, can still change."""
    scores = selection_scores(runs, task, goal_source=goal_source)
    return min((len(scores.get(setting, {})) for setting in FIXED), default=0)
