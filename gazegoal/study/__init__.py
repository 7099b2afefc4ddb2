"""The study stage: what the runs of :mod:`gazegoal.training` show, read from the files they wrote.

Its public API, each name imported when first used (the pages are written without torch or the
simulator; only :func:`run_comparison` trains)::

    from pathlib import Path
    from gazegoal import study
    from gazegoal.training import TrainConfig

    base = TrainConfig(goal_source="demo")
    rows = study.run_comparison(base, ["gaze", "none"], range(3), Path("runs/compare-opencap"),
                                results="docs/results")          # train/compare.py
    study.write_results(rows, Path("runs/compare-opencap"), base, seeds=3)   # results.csv, .md, .png
    episodes, runs = study.load_episode_rows("docs/results"), study.load_runs("docs/results")
    study.comparisons(episodes, runs, "OpenCap", "demo")         # each hypothesis' interval and verdict
    study.write_pages("docs/results")                            # train/report.py

The modules, one job each:

    study.py               the downstream study: its settings, hypotheses and margins, per-episode
                           files, pairing, each setting's summary
    intervals.py           the t-interval over training seeds, the verdict rule, Holm's correction and
                           the simulation that calibrates them
    verdicts.py            each hypothesis read on the rows: paired comparison, verdict raw and after
                           Holm, the dose-response's tolerated error
    compare.py             a comparison: the grid of runs per setting and seed, its datasets, its result
                           rows and the study's per-episode rows of each run (imports torch: it trains)
    pages.py               the results page and the page of runs trained again, as markdown
    headline.py            the headline block of the main comparisons (docs/findings.md)
    report.py              every page of a results folder written from its files
    generalization.py      the generalisation study: the expert rule that admits a placement region,
                           success by region, G1-G4 per outside region
    generalization_page.py the generalisation study's page
    expert.py              the scripted expert in each placement region: its episodes and table
    plots.py               the figures: success bars, paired differences, the dose-response, success
                           against distance
"""

from gazegoal.lazy import lazy_exports as _lazy_exports

# the public names and their modules, imported when first used: ``train/report.py`` then loads the
# pages alone, not compare.py's torch
_EXPORTS = {
    "run_comparison": "compare", "write_results": "compare", "load_episode_rows": "study", "load_runs": "study",
    "comparisons": "verdicts", "write_pages": "report",
}

__all__ = list(_EXPORTS)

__getattr__, __dir__ = _lazy_exports(__name__, _EXPORTS)
