"""The downstream study's pages, as lines of markdown: a results folder's page (each task and goal
source's settings, hypotheses and dose-response, then the grid of what has run) and the page of
runs trained again on another machine. Charts are written beside the page as its sections are made;
:func:`gazegoal.study.report.write_pages` writes the pages themselves.
"""

from __future__ import annotations

from os.path import relpath
from pathlib import Path

import numpy as np

from gazegoal.envs.tasks import TASKS

from .intervals import ALPHA, LEVEL
from .plots import dose_response, paired_differences, result_bars
from .study import (DOSE_MARGIN, EXPLORATORY, GROUPS, PERTURBATIONS, SETTINGS, SIDE_STUDIES, SOURCES, SideStudy,
                    load_episode_rows, load_runs, reruns, seeds_planned, setting_summary, side_of, successes)
from .verdicts import comparisons, dose_points, tolerated_shift


def in_order(names, order) -> list[str]:
    """``names`` in ``order``'s order, then any name it lacks, alphabetically."""
    order = list(order)
    return sorted(set(names), key=lambda name: (order.index(name) if name in order else len(order), name))


def learned_caveat(hypotheses: str, short: bool = False) -> str:
    """What learned-goal rows carry beside them (docs/hypotheses.md, added 2026-12-16), linking to
    ``hypotheses`` (the page's path as seen from where the caveat is written); ``short``: in a line,
    for the headline."""
    if short:
        return ("Learned goals ran on the placements bc.py's recipe was chosen on: not a clean test "
                f"([why]({hypotheses}#design)).")
    return ("Learned goals run on fresh placements (seeds 10000 + 1000 s + episode), the ones bc.py's recipe was "
            "chosen on with OpenCap's gaze setting (OpenCap's gaze seeds 0-2 are those very runs), so these rows are "
            f"not a clean test ([hypotheses.md]({hypotheses}#design)); demo goals run on a test set no choice "
            "has seen.")


def setting_table(rows: list[dict], task: str, source: str) -> tuple[list[str], list[dict]]:
    """Markdown rows and the bar chart's summary of each setting run on ``task`` with ``source``."""
    lines, summary = [], []
    ran = {r["setting"] for r in rows if (r["task"], r["goal_source"]) == (task, source)}
    for setting in in_order(ran, SETTINGS):
        mine = [r for r in rows if (r["task"], r["setting"], r["goal_source"]) == (task, setting, source)]
        by_seed = [list(seed.values()) for _, seed in sorted(successes(rows, task, setting, source).items())]
        s = setting_summary(setting, [sum(seed) for seed in by_seed], [len(seed) for seed in by_seed],
                            subtasks_done=float(np.mean([r["subtasks_done"] for r in mine])))
        lines.append(f"| {setting} | {s['success']}/{s['episodes']} | {s['low']:.2f}-{s['high']:.2f} | {len(by_seed)} "
                     f"| {s['per_seed_wins']} | {s['subtasks_done']:.2f} |")
        summary.append(s)
    return lines, summary



def dose_table(rows: list[dict], task: str, source: str, folder: Path) -> list[str]:
    """The dose-response (D): each perturbation of the true boundaries against the oracle, paired
    (:func:`~gazegoal.study.verdicts.dose_points`), and its chart; nothing when none has run."""
    points = dose_points(rows, task, source)
    if not points:
        return []
    chart = f"{task.lower()}-{source}-dose.png"
    dose_response(points, DOSE_MARGIN, folder / chart)
    return [f"| D: perturbation | seeds paired | X - oracle | {LEVEL} CI | tolerated (above {DOSE_MARGIN:+.2f}) |",
            "|---|---|---|---|---|",
            *[f"| {p['label']} | {p['seeds']} | {p['mean']:+.2f} | {p['low']:+.2f} to {p['high']:+.2f} | "
              f"{'yes' if p['tolerated'] else 'no'}{p['interim']} |" for p in points],
            "", f"Tolerated error (the largest shift k whose interval lies above {DOSE_MARGIN:+.2f}): "
            f"earlier: {tolerated_shift(points, -1)}, later: {tolerated_shift(points, +1)}.", "",
            f"![{task} {source} dose-response]({chart})", ""]


def grid_table(rows: list[dict], plan: SideStudy | None = None) -> list[str]:
    """What of the study (or of a side study's ``plan``) has run: per task and goal source, each
    setting's training seeds against those planned ("-" where it plans none: "2/-" where two ran
    anyway), and how many of D's perturbations have all theirs."""
    settings = GROUPS["all"]
    tasks, planned_settings = (plan.tasks, plan.settings) if plan else (TASKS, [*settings, *PERTURBATIONS])
    tasks = in_order({*tasks, *(r["task"] for r in rows)}, TASKS)  # a task run outside the plan shows too
    dose_planned = [s for s in PERTURBATIONS if s in planned_settings]
    lines = ["| task | goals | " + " | ".join(settings) + " | D: perturbations |", "|---" * (len(settings) + 3) + "|"]
    runs = planned = 0
    for task in tasks:
        for source in SOURCES:
            seeds = {s: (len(successes(rows, task, s, source)), seeds_planned(task, s) if s in planned_settings else 0)
                     for s in [*settings, *PERTURBATIONS]}
            runs += sum(min(done, wanted) for done, wanted in seeds.values())
            planned += sum(wanted for _, wanted in seeds.values())
            dose = sum(seeds[s][0] >= seeds[s][1] for s in dose_planned)
            lines.append(f"| {task} | {source} | " + " | ".join(f"{seeds[s][0]}/{seeds[s][1] or '-'}" if any(seeds[s])
                                                                else "-" for s in settings)
                         + (f" | {dose}/{len(dose_planned)} |" if dose_planned else " | - |"))
    return [*lines, "", f"{runs} of the {planned} planned runs (a setting's training seed with one goal source) "
            "have been evaluated; a learned-goal run evaluates the demo-goal run's policy again, so only the demo-goal "
            "ones train."]


def comparison_rows(c: dict) -> list[str]:
    """A comparison's row of a page's hypothesis table, and a row under H1 for each fixed horizon its
    X was tied with on validation (described, outside the family: no Holm)."""
    if not c["seeds"]:
        return [f"| {c['name']} | {c['against']} | 0 | | | | {c['margin']:+.2f} | | | not run | |"]

    def cells(t: dict) -> str:
        sd = "" if t["seed_sd"] is None else f"{t['seed_sd']:.2f}"
        return f"{t['mean']:+.2f} | {t['low']:+.2f} to {t['high']:+.2f} | {sd} | {c['margin']:+.2f} | "

    note = f"; {c['note']}" if c["note"] else ""
    rows = [f"| {c['name']} | {c['against']} | {c['seeds']} | {cells(c)}{c['p_above']:.3f} / {c['p_below']:.3f} | "
            f"{c['holm_above']:.3f} / {c['holm_below']:.3f} | {c['verdict']}{note} | {c['holm_verdict']} |"]
    rows += [f"| {c['name']}, tied | {t['against']} | {c['seeds']} | {cells(t)}{t['p_above']:.3f} / "
             f"{t['p_below']:.3f} | | {t['raw']}{c['mark']} (tied with {c['against']} on validation; not the "
             "comparator) | |" for t in c.get("tied", [])]
    return rows


def intro(name: str, side: str, plan: SideStudy | None, hypotheses: str) -> list[str]:
    """A results page's title and what its tables mean (``hypotheses``: hypotheses.md from the page)."""
    about = f", {plan.about}" if plan else ""
    title = f"# The downstream study's results (side study: {name}{about}, see hypotheses.md)" if side else \
        "# The downstream study's results"
    return [title, "",
            "Generated by `python train/report.py` from the per-episode files beside this page; do not edit by hand. "
            f"Hypotheses, design and verdict rule: [hypotheses.md]({hypotheses}). A verdict on "
            "fewer training seeds than the hypothesis' replication is marked interim. Each setting's 95 % interval "
            "is Wilson's over its episodes pooled, which ignores the spread between training seeds (see per seed); "
            f"the paired differences' intervals are {LEVEL} t-intervals over the training seeds' paired means, the "
            "level chosen by simulation so that a verdict errs at most 2.5 % of the time at 3 and 5 seeds, and each "
            "verdict is given again after Holm's correction within its task and goal source (p-values one-sided, "
            f"read against {ALPHA:.3f}). H1's rows marked tied compare gaze with a fixed horizon that tied with X "
            "on validation, which the tie rule (more success, then more sub-tasks done, then the shorter horizon) "
            "did not choose." +
            ("" if side and not plan else " What has run so far: [the grid](#the-grid) at the end."), ""]


def task_section(rows: list[dict], runs: list[dict], task: str, source: str, plan: SideStudy | None, folder: Path,
                 hypotheses: str) -> tuple[list[str], list[dict]]:
    """One task and goal source's section of a page (its chart and D's written into ``folder``), and
    its comparisons that reach a verdict (none for an exploratory source)."""
    table, summary = setting_table(rows, task, source)
    chart = f"{task.lower()}-{source}.png"
    result_bars(summary, folder / chart)
    question = EXPLORATORY.get(source)
    lines = [f"## {task}, {source} goals" + (f" (exploratory: {question})" if question else ""), "",
             *([f"{question} of [hypotheses.md]({hypotheses}#hypotheses): a description, not a test; its "
                "differences get no verdict and stay out of the headline.", ""] if question else []),
             *([learned_caveat(hypotheses), ""] if source != "demo" else []),
             "| setting | success | 95 % CI | seeds | per seed | sub-tasks done |", "|---|---|---|---|---|---|",
             *table, "", f"![{task} {source}]({chart})", "",
             f"| hypothesis | X | seeds paired | gaze - X | {LEVEL} CI | sd over seeds | margin | "
             "p above / below margin | Holm-adjusted | verdict | after Holm |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    tested = []
    for c in comparisons(rows, runs, task, source, plan):
        if question:  # only what has run, and no verdict
            if not c["seeds"]:
                continue
            c["verdict"] = c["holm_verdict"] = f"({question}: none)"
            c["tied"] = []
        lines += comparison_rows(c)
        tested += [c] if c["seeds"] and not question else []
    return [*lines, "", *([] if question else dose_table(rows, task, source, folder))], tested


def results_page(rows: list[dict], runs: list[dict], results: Path, page: Path) -> tuple[list[str], list[dict]]:
    """The page of the results folder ``results`` (its episode ``rows`` and ``runs``), to be written
    at ``page`` (its charts written beside it), and the comparisons on it that reach a verdict."""
    side, plan = side_of(results), SIDE_STUDIES.get(results.name)
    hypotheses = relpath(results.parent / "hypotheses.md", page.parent)
    lines, tested = intro(results.name, side, plan, hypotheses), []
    for task in in_order({r["task"] for r in rows}, TASKS):
        for source in in_order({r["goal_source"] for r in rows if r["task"] == task}, (*SOURCES, *EXPLORATORY)):
            section, compared = task_section(rows, runs, task, source, plan, page.parent, hypotheses)
            lines += section
            tested += compared
    if not side or plan:  # a side study's grid is its own plan (a folder gazegoal.study.study does not know has none)
        beside = [f"[{name}]({relpath(results.parent / name, page.parent)}/README.md) ({study.about})"
                  for name, study in SIDE_STUDIES.items() if not side and (results.parent / name).is_dir()]
        lines += ["## The grid", "", "Training seeds run / planned (docs/hypotheses.md's replication) per setting; "
                  "for D, the perturbations run at all their seeds." +
                  (f" Side studies, each with its own grid: {'; '.join(beside)}." if beside else ""), "",
                  *grid_table(rows, plan), ""]
    if tested:
        paired_differences([{"label": f"{c['task']} {c['source']} {c['name']}: gaze - {c['against']}", **c}
                            for c in tested], page.parent / "differences.png")
        lines[4:4] = ["![paired differences](differences.png)", ""]
    return lines, tested


def rerun_page(rows: list[dict], runs: list[dict], folder: Path, study_page: Path,
               training: Path) -> tuple[list[str], int]:
    """The page of ``folder``'s runs, each trained again on another machine, beside its first
    evaluation (``rows``, ``runs``: the study's), and how many runs it shows."""
    again, again_runs = load_episode_rows(folder), load_runs(folder)
    run_of = lambda table: {(r["task"], r["setting"], r["goal_source"], int(r["seed"])): r for r in table}  # noqa: E731
    first_run, rerun = run_of(runs), run_of(again_runs)
    lines = ["# The study's runs trained again on another machine", "",
             f"Generated by `python train/report.py` from the per-episode files beside this page and the study's "
             f"([results]({relpath(study_page, folder)})); do not edit by hand. A run's name covers its flags and "
             f"its demos ([training.md]({relpath(training, folder)}#run-folders-and-names)), so trained again on "
             "another machine it keeps its name, but its weights are the same bit for bit only on the same kind of CPU: "
             "torch picks kernels by instruction set, and float rounding that contact amplifies moves the selection "
             "rollouts, the kept epoch and the episodes. The study's page keeps each run's first evaluation, the one "
             "its verdicts read; a run trained again (`train/compare.py ... --results docs/reproduction`, as where a "
             "learned-goal evaluation needs a policy whose machine is gone) leaves its episodes here.", "",
             "| task | setting | goals | seed | trained on: first; again | kept epoch | success: first, again | "
             "episodes that changed outcome | other step counts | the setting's seeds, first |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    total = {"first": 0, "again": 0, "episodes": 0, "outcome_changed": 0, "steps_changed": 0}
    compared = reruns(rows, again)
    tasks, settings = in_order({r["task"] for r in compared}, TASKS), in_order({r["setting"] for r in compared}, SETTINGS)
    compared.sort(key=lambda r: (tasks.index(r["task"]), settings.index(r["setting"]), r["goal_source"], r["seed"]))
    for r in compared:
        run = (r["task"], r["setting"], r["goal_source"], r["seed"])
        a, b = first_run.get(run, {}), rerun.get(run, {})
        seeds = successes(rows, *run[:3])
        lines.append(f"| {r['task']} | {r['setting']} | {r['goal_source']} | {r['seed']} | "
                     f"{a.get('trained_on') or 'not recorded'}; {b.get('trained_on') or 'not recorded'} | "
                     f"{a.get('kept_epoch', '')} -> {b.get('kept_epoch', '')} | {r['first']}/{r['episodes']}, "
                     f"{r['again']}/{r['episodes']} | {r['outcome_changed']} | {r['steps_changed']} | "
                     + "/".join(str(sum(seeds[s].values())) for s in sorted(seeds)) + " |")
        total = {k: v + r[k] for k, v in total.items()}
    n = total["episodes"]
    return [*lines, "", f"Over these {len(compared)} runs: {total['first']}/{n} successes first, {total['again']}/{n} "
            f"again; {total['outcome_changed']} of the {n} episodes changed outcome, {total['steps_changed']} took "
            "another number of steps.", ""], len(compared)
