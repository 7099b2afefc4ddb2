"""The downstream study's results page, regenerated from its per-episode files.

    python train/report.py      # docs/results/<task>/*.csv -> docs/results/README.md, its charts, README.md's headline
                                # and docs/reproduction/<task>/*.csv -> docs/reproduction/README.md
                                # and docs/results-generalization/<task>/*.csv -> its README.md and figures

Reads every episode that ``train/compare.py --results docs/results`` wrote (one CSV per task,
setting, goal source and training seed) and writes, per task and goal source, each setting's
success (95 % Wilson interval, per training seed, sub-tasks done), then for each hypothesis of
docs/hypotheses.md the paired difference gaze - X over the training seeds both settings have, its
t-interval over the seeds' paired means (``gazegoal.study.intervals``, 97 %, the level calibrated by
simulation), its verdict, and the verdict once Holm's correction is applied within the family
(the task's hypotheses with one goal source). A hypothesis whose settings have not both run is
listed as not run (on a side study's page, only one whose settings its plan holds). The paired comparisons that have run also replace the
block between the HEADLINE lines of ``--readme`` (the project's README).
An exploratory goal source (``gazegoal.study.study.EXPLORATORY``) gets its section and differences but
no verdict, no headline row and no place in the grid.
A side study (docs/results-<name>) gets its own page and writes no headline; one that
``gazegoal.study.study.SIDE_STUDIES`` knows gets the grid of its plan too, and the files of one whose
comparisons join the headline (WrapCandy's study on its data collected again) are read from beside
the study's folder whenever the study's page writes the headline.
Runs trained and evaluated again on another machine (``--reruns``, in the same layout) get their
own page: each beside its first evaluation, which the study's page keeps.
Nothing here trains or rolls out: the pages are a function of the committed files.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from os.path import relpath
from pathlib import Path

import numpy as np

from gazegoal.envs.tasks import TASKS
from gazegoal.data.files import write_atomic
from gazegoal.study.plots import dose_response, paired_differences, result_bars
from gazegoal.study.intervals import ALPHA, CONFIDENCE, half_width, holm, seed_interval, verdict
from gazegoal.study.study import (DOSE_MARGIN, EXPLORATORY, GROUPS, HEADLINE, HYPOTHESES, PERTURBATIONS, SETTINGS,
                                  SIDE_STUDIES, SOURCES, SideStudy, best_fixed, fixed_seeds, load_episode_rows,
                                  load_runs, paired, reruns, seeds_planned, setting_summary, successes, tied_with_best)
from gazegoal.training.config import arg, parse_config
from generalization_page import write_page

GENERALIZATION = "results-generalization"  # the generalisation study's folder, beside the first study's


LEVEL = f"{CONFIDENCE:.0%}".replace("%", " %")  # the paired intervals' level, as the tables print it
# "where sigma is about 0.3" (docs/hypotheses.md, power): the spread over seeds that gets the power note
SIGMA_NOTE = 0.25


def learned_caveat(hypotheses: str) -> str:
    """What learned-goal rows carry beside them (docs/hypotheses.md, added 2026-12-16), linking to
    ``hypotheses`` (the page's path as seen from where the caveat is written)."""
    return ("Learned goals run on fresh placements (seeds 10000 + 1000 s + episode), the ones bc.py's recipe was "
            "chosen on with OpenCap's gaze setting (OpenCap's gaze seeds 0-2 are those very runs), so these rows are "
            f"not a clean test ([hypotheses.md]({hypotheses}#design)); demo goals run on a test set no choice "
            "has seen.")


@dataclass
class ReportConfig:
    """Where the study's files are and where its page goes."""

    results: str = arg("docs/results", "folder of the per-episode CSVs (<task>/<setting>-<goal_source>-s<seed>.csv)")
    page: str = arg("", "the page written; default <results>/README.md, its charts beside it")
    readme: str = arg("auto", "a page whose block between the HEADLINE lines gets the table of paired comparisons "
                              "('' for none); auto: README.md for the study's own folder (docs/results), none for a "
                              "side study's (docs/results-<name>)")
    reruns: str = arg("", "folder of runs trained and evaluated again on another machine, in the results' layout; "
                          "its README.md compares them with their first evaluation; default reproduction<-name>/ "
                          "beside results<-name>/ (one that does not exist: none)")


def in_order(names, order) -> list[str]:
    """``names`` in ``order``'s order, then any name it lacks, alphabetically."""
    order = list(order)
    return sorted(set(names), key=lambda name: (order.index(name) if name in order else len(order), name))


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


def interim(seeds: int, required: int) -> str:
    """The mark of a reading below its replication (empty at it): a verdict or a tolerance waits for it."""
    return f" (interim: {seeds} of {required} seeds)" if seeds < required else ""


def dose_table(rows: list[dict], task: str, source: str, folder: Path) -> list[str]:
    """The dose-response (D): each perturbation of the true boundaries against the oracle, paired,
    and its chart; nothing when none has run."""
    points = []
    for setting, perturbation in PERTURBATIONS.items():
        diffs = paired(rows, task, source, setting, "oracle")
        if diffs:
            iv = seed_interval(diffs)
            points.append({"setting": setting, "label": setting.removeprefix("oracle "), "shift": perturbation.get("shift"),
                           "seeds": len(diffs), "mean": iv.mean, "low": iv.low, "high": iv.high})
    if not points:
        return []
    for p in points:
        p["tolerated"] = verdict(p["low"], p["high"], DOSE_MARGIN) == "supported"
        p["interim"] = interim(p["seeds"], seeds_planned(task, p["setting"]))
    chart = f"{task.lower()}-{source}-dose.png"
    dose_response(points, DOSE_MARGIN, folder / chart)

    def largest(direction: int) -> str:
        run = [p for p in points if p["shift"] is not None and p["shift"] * direction > 0]
        if not run:
            return "not run"
        # the rule reads only shifts at their replication; one below it is named, not counted
        shifts = [p for p in run if not p["interim"]]
        waiting = [p["label"] for p in run if p["interim"]]
        k = max((abs(p["shift"]) for p in shifts if p["tolerated"]), default=0)
        # the rule takes the largest k; a smaller shift that fails it says the curve is not monotone
        smaller = [p["label"] for p in shifts if abs(p["shift"]) < k and not p["tolerated"]]
        notes = [f"{len(shifts)} shift{'s' * (len(shifts) != 1)} complete"]
        notes += [f"not monotone: {', '.join(smaller)} not tolerated"] if smaller else []
        notes += [f"interim, not counted: {', '.join(waiting)}"] if waiting else []
        return f"{k} steps ({'; '.join(notes)})"
    return [f"| D: perturbation | seeds paired | X - oracle | {LEVEL} CI | tolerated (above {DOSE_MARGIN:+.2f}) |",
            "|---|---|---|---|---|",
            *[f"| {p['label']} | {p['seeds']} | {p['mean']:+.2f} | {p['low']:+.2f} to {p['high']:+.2f} | "
              f"{'yes' if p['tolerated'] else 'no'}{p['interim']} |" for p in points],
            "", f"Tolerated error (the largest shift k whose interval lies above {DOSE_MARGIN:+.2f}): "
            f"earlier: {largest(-1)}, later: {largest(+1)}.", "", f"![{task} {source} dose-response]({chart})", ""]


def success_rate(rows: list[dict], task: str, setting: str, source: str, seeds) -> float:
    """One setting's success over the episodes of ``seeds``."""
    per_seed = successes(rows, task, setting, source)
    return float(np.mean([ok for seed in seeds for ok in per_seed[seed].values()]))


def power_note(seed_sd: float | None, seeds: int) -> str:
    """docs/hypotheses.md's power note, beside a verdict whose seeds spread about 0.3 (SIGMA_NOTE or
    more): the smallest difference these seeds can decide at that spread (the interval's half-width)."""
    if seed_sd is None or seed_sd < SIGMA_NOTE:
        return ""
    return f"σ = {seed_sd:.2f}: {seeds} seeds decide only differences of {float(half_width(seed_sd, seeds)):.2f} or more"


def comparisons(rows: list[dict], runs: list[dict], task: str, source: str,
                plan: SideStudy | None = None) -> list[dict]:
    """Each hypothesis that applies to ``task`` (and, for a side study's ``plan``, whose settings it
    plans: H1 needs every fixed horizon): X, the seeds paired, the two settings' success over them,
    gaze - X with its t-interval over the seeds, the spread of the per-seed differences, the one-sided
    p-values and the verdict, raw and after Holm's correction over the hypotheses of this task and
    goal source that have run; interim below the hypothesis' replication (``seeds`` 0 when not both
    have run). H1 carries the fixed horizons its X was tied with on validation (``tied``), each
    compared as X is, outside the family."""
    out = []
    for h in HYPOTHESES:
        if not h.applies(task) or plan and not set(h.sides) <= set(plan.settings):
            continue
        against = best_fixed(runs, task) if h.against == "best fixed" else h.against
        diffs = paired(rows, task, source, "gaze", against) if against else {}
        result = {"task": task, "source": source, "name": h.name, "against": against or h.against,
                  "margin": h.margin, "seeds": len(diffs)}
        if diffs:
            required = h.seeds_required(task)
            mark = interim(len(diffs), required)
            candidates = fixed_seeds(runs, task) if h.against == "best fixed" else required
            if not mark and candidates < required:  # H1's X is chosen over every fixed horizon's seeds
                mark = f" (interim: the fixed horizons at {candidates} of {required} seeds)"
            result |= {**tested(diffs, h.margin), "mark": mark,
                       "gaze": success_rate(rows, task, "gaze", source, diffs),
                       "x": success_rate(rows, task, against, source, diffs)}
            if h.against == "best fixed":
                result["tied"] = [{"against": other, **tested(tied, h.margin)} for other in tied_with_best(runs, task)
                                  if (tied := paired(rows, task, source, "gaze", other))]
        out.append(result)
    family = [c for c in out if c["seeds"]]
    for direction in ("above", "below"):
        for c, p in zip(family, holm([c[f"p_{direction}"] for c in family])):
            c[f"holm_{direction}"] = p
    for c in family:
        c["verdict"] = c["raw"] + c["mark"]
        c["holm_verdict"] = ("supported" if c["holm_above"] < ALPHA else "refuted" if c["holm_below"] < ALPHA
                             else "undetermined") + c["mark"]
    return out


def tested(diffs: dict, margin: float) -> dict:
    """One paired comparison's interval, spread, one-sided p-values and raw verdict."""
    iv = seed_interval(diffs)
    return {"mean": iv.mean, "low": iv.low, "high": iv.high, "seed_sd": iv.seed_sd,
            "p_above": iv.p_above(margin), "p_below": iv.p_below(margin), "raw": verdict(iv.low, iv.high, margin),
            "note": power_note(iv.seed_sd, iv.seeds)}


def grid(rows: list[dict], plan: SideStudy | None = None) -> list[str]:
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


def headline_side_studies(results: Path) -> list[dict]:
    """The comparisons of each side study beside ``results`` whose rows join the headline
    (:data:`SIDE_STUDIES`), each marked with its folder (``side``); an error names the folder."""
    out = []
    for name, study in SIDE_STUDIES.items():
        folder = results.parent / name
        if not (study.headline and folder.is_dir()):
            continue
        try:
            rows, runs = load_episode_rows(folder), load_runs(folder)
            out += [c | {"side": name} for task in study.tasks for source in SOURCES
                    for c in comparisons(rows, runs, task, source, study) if c["seeds"]]
        except (KeyError, ValueError) as exc:
            raise ValueError(f"{folder} (a side study the headline quotes): {exc}") from None
    return out


HEADLINE_HYPOTHESES = ("H1", "H2", "H3")  # the main comparisons: README's columns (the rest on the results page)


def headline(tested: list[dict], docs: str) -> list[str]:
    """README's short table of the main comparisons that have run: a row per task and goal source
    (a side study's after the study's own of its task), a column per hypothesis with gaze - X, its
    interval and, where decided, the verdict after Holm; the footnotes under it. ``docs``: the folder
    that holds hypotheses.md and the results folders, as seen from the README."""
    mark = {"learned": "learned †"}
    sides = {name: "‡" * (i + 1) for i, name in enumerate(dict.fromkeys(c["side"] for c in tested if "side" in c))}
    tasks = in_order({c["task"] for c in tested}, TASKS)
    rows: dict[tuple, dict[str, dict]] = {}
    for c in sorted(tested, key=lambda c: (tasks.index(c["task"]), list(sides).index(c["side"]) + 1 if "side" in c
                                           else 0, SOURCES.index(c["source"]))):
        if c["name"] in HEADLINE_HYPOTHESES:
            rows.setdefault((c["task"], c.get("side"), c["source"]), {})[c["name"]] = c

    def cell(c: dict | None) -> str:
        if c is None:
            return ""
        decided = "" if c["holm_verdict"].startswith("undetermined") else f" **{c['holm_verdict']}**"
        return f"{c['mean']:+.2f} ({c['low']:+.2f} to {c['high']:+.2f}){decided}"

    against = {h.name: h.against for h in HYPOTHESES if h.name in HEADLINE_HYPOTHESES}
    table = ["| task | goals | " + " | ".join(f"{name}: gaze - {against[name]}" for name in HEADLINE_HYPOTHESES)
             + " |", "| --- | --- |" + " --- |" * len(HEADLINE_HYPOTHESES),
             *[f"| {task}{' ' + sides[side] if side else ''} | {mark.get(source, source)} | "
               + " | ".join(cell(found.get(name)) for name in HEADLINE_HYPOTHESES) + " |"
               for (task, side, source), found in rows.items()]]
    table += ["", f"gaze - X in success, {LEVEL} interval over training seeds; a verdict where one is reached "
                  "(after Holm's correction), none where undetermined. H4, H5 and each setting's success: "
                  f"[the results page]({Path(docs, 'results', 'README.md').as_posix()})."]
    if any(c["source"] == "learned" for c in tested):
        table += ["", f"† {learned_caveat(Path(docs, 'hypotheses.md').as_posix())}"]
    for name, side_mark in sides.items():
        page = Path(docs, name, "README.md").as_posix()
        table += ["", f"{side_mark} {SIDE_STUDIES[name].about}: [{name}]({page}); the rows of its task without the "
                      "mark are the study's own."]
    return table


def replace_block(path: Path, block: list[str]) -> None:
    """``block`` between ``path``'s HEADLINE markers (the rest of the file untouched)."""
    text = path.read_text()
    start, end = HEADLINE
    if text.count(start) != 1 or text.count(end) != 1 or text.index(end) < text.index(start):
        raise ValueError(f"--readme {path}: expected one line {start!r} and, after it, one {end!r}")
    kept = text[:text.index(start) + len(start)], text[text.index(end):]
    write_atomic(path, lambda tmp: tmp.write_text("\n".join([kept[0], *block, kept[1]])))


def rerun_page(rows: list[dict], runs: list[dict], folder: Path, results_page: Path,
               training: Path) -> tuple[list[str], int]:
    """The page of ``folder``'s runs, each trained again on another machine, beside its first
    evaluation (``rows``, ``runs``: the study's), and how many runs it shows."""
    again, again_runs = load_episode_rows(folder), load_runs(folder)
    run_of = lambda table: {(r["task"], r["setting"], r["goal_source"], int(r["seed"])): r for r in table}  # noqa: E731
    first_run, rerun = run_of(runs), run_of(again_runs)
    lines = ["# The study's runs trained again on another machine", "",
             f"Generated by `python train/report.py` from the per-episode files beside this page and the study's "
             f"([results]({relpath(results_page, folder)})); do not edit by hand. A run's name covers its flags and "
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


def main(argv: list[str] | None = None) -> int:
    config = parse_config(ReportConfig, argv, description=__doc__)
    results = Path(config.results)
    # a side study's folder (docs/results-100demos) has its own reproduction folder and writes no headline (the
    # study's own run quotes the files of one marked for it)
    side = results.name.removeprefix("results") if results.name.startswith("results-") else ""
    readme = ("" if side else "README.md") if config.readme == "auto" else config.readme
    page = Path(config.page) if config.page else results / "README.md"
    try:
        rows, runs = load_episode_rows(results), load_runs(results)
        quoted = headline_side_studies(results) if readme and not side else []
    except (OSError, ValueError) as exc:
        print(f"report.py: error: {exc}", file=sys.stderr)
        return 2
    if not rows:
        print(f"report.py: error: {results}: no episode files (<task>/<setting>-<goal_source>-s<seed>.csv)",
              file=sys.stderr)
        return 2

    plan = SIDE_STUDIES.get(results.name)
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
                  *grid(rows, plan), ""]
    if tested:
        paired_differences([{"label": f"{c['task']} {c['source']} {c['name']}: gaze - {c['against']}", **c}
                            for c in tested], page.parent / "differences.png")
        lines[4:4] = ["![paired differences](differences.png)", ""]
    try:
        if readme:
            replace_block(Path(readme), headline(tested + quoted, relpath(results.parent, Path(readme).parent)))
    except (OSError, ValueError) as exc:
        print(f"report.py: error: {exc}", file=sys.stderr)
        return 2
    write_atomic(page, lambda tmp: tmp.write_text("\n".join(lines)))
    again = Path(config.reruns) if config.reruns else results.parent / f"reproduction{side}"
    if again.is_dir():
        try:
            repro, count = rerun_page(rows, runs, again, page, results.parent / "training.md")
        except (OSError, ValueError) as exc:
            print(f"report.py: error: {again}: {exc}", file=sys.stderr)
            return 2
        write_atomic(again / "README.md", lambda tmp: tmp.write_text("\n".join(repro)))
        print(f"{again / 'README.md'}: {count} runs trained again")
    print(f"{page}: {len(rows)} episodes, {len(tested)} paired comparisons" +
          (f"; the headline in {readme}" if readme else ""))
    generalization = results.parent / GENERALIZATION
    if not side and any((generalization / task).is_dir() for task in TASKS):
        try:
            print(write_page(generalization))
        except (OSError, ValueError) as exc:
            print(f"report.py: error: {generalization}: {exc}", file=sys.stderr)
            return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
