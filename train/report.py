"""The downstream study's results page, regenerated from its per-episode files.

    python train/report.py      # docs/results/<task>/*.csv -> docs/results/README.md, its charts and
                                # docs/findings.md's headline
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
block between the HEADLINE lines of ``--headline`` (the findings page).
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

from gazegoal.study.report import write_pages
from gazegoal.training.config import arg, parse_config


@dataclass
class ReportConfig:
    """Where the study's files are and where its page goes."""

    results: str = arg("docs/results", "folder of the per-episode CSVs (<task>/<setting>-<goal_source>-s<seed>.csv)")
    page: str = arg("", "the page written; default <results>/README.md, its charts beside it")
    headline: str = arg("auto", "a page whose block between the HEADLINE lines gets the table of paired comparisons "
                                "('' for none); auto: findings.md beside the study's own folder (docs/results), none "
                                "for a side study's (docs/results-<name>)")
    reruns: str = arg("", "folder of runs trained and evaluated again on another machine, in the results' layout; "
                          "its README.md compares them with their first evaluation; default reproduction<-name>/ "
                          "beside results<-name>/ (one that does not exist: none)")


def main(argv: list[str] | None = None) -> int:
    config = parse_config(ReportConfig, argv, description=__doc__)
    try:
        write_pages(config.results, page=config.page, headline_page=config.headline, reruns=config.reruns)
    except (OSError, ValueError) as exc:
        print(f"report.py: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
