"""The study's pages regenerated from its per-episode files (``train/report.py``): nothing here
trains or rolls out, so the pages are a function of the committed files.

For a results folder, :func:`write_pages` writes its page; for the study's own folder also the
headline block of the findings page (docs/findings.md) and the page of the generalisation study
beside it; and the page of the runs trained again on another machine where their folder exists.
"""

from __future__ import annotations

from os.path import relpath
from pathlib import Path

from gazegoal.data.files import write_atomic
from gazegoal.envs.tasks import TASKS

from .generalization_page import write_generalization_page
from .headline import headline, headline_side_studies, replace_block
from .pages import rerun_page, results_page
from .study import load_episode_rows, load_runs, side_of

GENERALIZATION = "results-generalization"  # the generalisation study's folder, beside the first study's


def write_pages(results: str | Path, page: str | Path = "", headline_page: str = "auto",
                reruns: str | Path = "") -> None:
    """Write the page of ``results`` (default ``<results>/README.md``, its charts beside it) and,
    printing a line for each page written:

    * ``headline_page``'s headline block, the paired comparisons that have run (auto: findings.md
      beside the study's own folder, docs/results; none for a side study's, docs/results-<name>;
      '' for none);
    * the page of the runs trained again in ``reruns`` (default ``reproduction<-name>/`` beside
      ``results<-name>/``), where that folder exists;
    * for the study's own folder, the generalisation study's page beside it, where it has runs.

    An unreadable file, a headline page without the headline's lines or no episodes at all is a
    ValueError (or OSError) naming the file or folder; a headline that cannot be written leaves the
    page unwritten."""
    results = Path(results)
    side = side_of(results)  # a side study has its own reproduction folder and writes no headline
    if headline_page == "auto":
        headline_page = "" if side else str(results.parent / "findings.md")
    page = Path(page) if page else results / "README.md"
    rows, runs = load_episode_rows(results), load_runs(results)
    # the study's own page quotes the comparisons of a side study marked for its headline
    quoted = headline_side_studies(results) if headline_page and not side else []
    if not rows:
        raise ValueError(f"{results}: no episode files (<task>/<setting>-<goal_source>-s<seed>.csv)")
    lines, tested = results_page(rows, runs, results, page)
    if headline_page:
        replace_block(Path(headline_page),
                      headline(tested + quoted, relpath(results.parent, Path(headline_page).parent)))
    write_atomic(page, lambda tmp: tmp.write_text("\n".join(lines)))
    again = Path(reruns) if reruns else results.parent / f"reproduction{side}"
    if again.is_dir():
        try:
            repro, count = rerun_page(rows, runs, again, page, results.parent / "training.md")
        except (OSError, ValueError) as exc:
            raise ValueError(f"{again}: {exc}") from exc
        write_atomic(again / "README.md", lambda tmp: tmp.write_text("\n".join(repro)))
        print(f"{again / 'README.md'}: {count} runs trained again")
    print(f"{page}: {len(rows)} episodes, {len(tested)} paired comparisons" +
          (f"; the headline in {headline_page}" if headline_page else ""))
    generalization = results.parent / GENERALIZATION
    if not side and any((generalization / task).is_dir() for task in TASKS):
        try:
            print(write_generalization_page(generalization))
        except (OSError, ValueError) as exc:
            raise ValueError(f"{generalization}: {exc}") from exc
