"""The study's headline: the short table of its main comparisons (H1-H3) that have run, written
between the :data:`~gazegoal.study.study.HEADLINE` lines of the findings page (docs/findings.md), with the
rows of a side study that joins it (:data:`~gazegoal.study.study.SIDE_STUDIES`)."""

from __future__ import annotations

from pathlib import Path

from gazegoal.data.files import write_atomic
from gazegoal.envs.tasks import TASKS

from .intervals import LEVEL
from .pages import in_order, learned_caveat
from .study import HEADLINE, HYPOTHESES, SIDE_STUDIES, SOURCES, load_episode_rows, load_runs
from .verdicts import comparisons

HEADLINE_HYPOTHESES = ("H1", "H2", "H3")  # the main comparisons: the headline's columns (the rest on the results page)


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


def headline(tested: list[dict], docs: str) -> list[str]:
    """The short table of the main comparisons that have run: a row per task and goal source
    (a side study's after the study's own of its task), a column per hypothesis with gaze - X, its
    interval and, where decided, the verdict after Holm; the footnotes under it. ``docs``: the folder
    that holds hypotheses.md and the results folders, as seen from the headline's page."""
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

    results = Path(docs, "results", "README.md").as_posix()
    against = {h.name: h.against for h in HYPOTHESES if h.name in HEADLINE_HYPOTHESES}
    table = ["| task | goals | " + " | ".join(f"{name}: gaze - {against[name]}" for name in HEADLINE_HYPOTHESES)
             + " |", "| --- | --- |" + " --- |" * len(HEADLINE_HYPOTHESES),
             *[f"| {task}{' ' + sides[side] if side else ''} | {mark.get(source, source)} | "
               + " | ".join(cell(found.get(name)) for name in HEADLINE_HYPOTHESES) + " |"
               for (task, side, source), found in rows.items()]]
    table += ["", f"gaze - X in success with its {LEVEL} interval over training seeds, and in bold the verdict after "
                  f"Holm's correction where one is reached; every setting, H4 and H5: [the results page]({results})."]
    if any(c["source"] == "learned" for c in tested):
        table += ["", f"† {learned_caveat(Path(docs, 'hypotheses.md').as_posix(), short=True)}"]
    for name, side_mark in sides.items():
        page = Path(docs, name, "README.md").as_posix()
        table += ["", f"{side_mark} {SIDE_STUDIES[name].about} ([its page]({page}))."]
    return table


def replace_block(path: Path, block: list[str]) -> None:
    """``block`` between ``path``'s HEADLINE markers (the rest of the file untouched)."""
    text = path.read_text()
    start, end = HEADLINE
    if text.count(start) != 1 or text.count(end) != 1 or text.index(end) < text.index(start):
        raise ValueError(f"--headline {path}: expected one line {start!r} and, after it, one {end!r}")
    kept = text[:text.index(start) + len(start)], text[text.index(end):]
    write_atomic(path, lambda tmp: tmp.write_text("\n".join([kept[0], *block, kept[1]])))
