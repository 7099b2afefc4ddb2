"""The generalisation study (docs/hypotheses.md, "2026-12-22: the generalisation study"): which
placement regions it may use, each setting's success by region, and the paired comparisons G1
and G2 with the study's verdict rule.

A region is used only where the scripted expert, over :data:`FULL` seeds (train/expert_regions.py),
fails on at most :data:`MARGIN` more seeds than in the training region, so that a policy's failures
there are its own rather than the scene's (docs/hypotheses.md, the expert rule as changed on
2026-12-23, before any policy ran outside). Per task and goal source, in each used outside region:

* **G1**: gaze - none, paired by training seed and initial state;
* **G2**: seed s's (gaze - none) outside minus its (gaze - none) in the training region: whether
  gaze loses less than no goals when the scene moves (the interaction);
* **G3**: gaze - the fixed horizon chosen on the validation demos under the same goal source
  (:func:`~gazegoal.study.study.best_fixed`);
* **G4**: gaze on the relative goal input - gaze on the absolute one;
* **R1**: gaze - none from mid-task starts (:func:`mid_task`), in the training region.

"gaze" in G1-G3 is the input :func:`chosen_gaze` picks on the training region's selection
rollouts. Each hypothesis is a family over the outside regions: Holm's correction within it, each
direction read against :data:`~gazegoal.study.intervals.ALPHA`, as the first study does; R1 is one
comparison per task and goal source.

>>> expert_verdict(91, 100, 95, 100), expert_verdict(89, 100, 95, 100), expert_verdict(40, 40, 40, 40)
('yes', 'no', 'open (40 of 100 seeds)')
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gazegoal.envs.placements import TRAIN
from gazegoal.training.success import wilson

from .intervals import ALPHA, Interval, holm, seed_interval, verdict
from .study import RELATIVE, paired, selection_scores, successes

MARGIN, FULL = 5, 100  # a region is used where the expert fails on at most 5 more of 100 seeds than in training
SEEDS = {"OpenCap": 5, "WrapCandy": 5, "MoveFlask": 3}  # the design's training seeds per task
HYPOTHESES = {"G1": "gaze - none outside", "G2": "(gaze - none) outside - (gaze - none) in training",
              "G3": "gaze - the chosen fixed horizon outside", "G4": "gaze relative - gaze outside",
              "R1": "gaze - none from mid-task starts"}
OUTSIDE = ("G1", "G2", "G3", "G4")  # the hypotheses tested in each outside region, a family each


def relative_seeds(runs: list[dict], task: str) -> int:
    """The training seeds ``task``'s relative-input gaze has a selection score for (``runs.csv``)."""
    return len(selection_scores(runs, task, (RELATIVE,)).get(RELATIVE, {}))


def chosen_gaze(runs: list[dict], task: str) -> str:
    """The gaze setting of G1-G3 on ``task`` (docs/hypotheses.md, fixed 2026-12-23 and 2026-12-25):
    :data:`RELATIVE` where the kept epochs' selection successes (``runs.csv``), summed exactly over
    the training seeds both inputs have, exceed the absolute input's; "gaze" on a tie, and until the
    relative input has all the design's :data:`SEEDS`, so that the choice is made once."""
    scores = selection_scores(runs, task, ("gaze", RELATIVE))
    if len(scores.get(RELATIVE, {})) < SEEDS[task]:
        return "gaze"
    seeds = scores.get("gaze", {}).keys() & scores[RELATIVE].keys()
    if seeds and sum(scores[RELATIVE][s][0] for s in seeds) > sum(scores["gaze"][s][0] for s in seeds):
        return RELATIVE
    return "gaze"


def expert_verdict(successes_: int, seeds: int, train_successes: int, train_seeds: int) -> str:
    """Whether the study may use a region the expert succeeded in ``successes_`` of ``seeds`` times,
    against ``train_successes`` of ``train_seeds`` in the training region: yes once both have run
    :data:`FULL` seeds, no as soon as the region has failed more than :data:`MARGIN` seeds beyond
    the most the training region can still fail."""
    train_failures_at_most = train_seeds - train_successes + FULL - train_seeds
    if seeds - successes_ > train_failures_at_most + MARGIN:
        return "no"
    if seeds >= FULL and train_seeds >= FULL:
        return "yes" if (seeds - successes_) - (train_seeds - train_successes) <= MARGIN else "no"
    return f"open ({min(seeds, train_seeds)} of {FULL} seeds)"


def expert_counts(expert_rows: list[dict], task: str) -> dict[str, tuple[int, int]]:
    """Per region of ``task`` (rows of train/expert_regions.py's file): the expert's successes and seeds."""
    counts: dict[str, list[int]] = {}
    for row in expert_rows:
        if row["task"] == task:
            counts.setdefault(row["region"], []).append(int(row["success"]))
    return {name: (sum(wins), len(wins)) for name, wins in counts.items()}


def usable_regions(expert_rows: list[dict], task: str) -> list[str]:
    """The outside regions of ``task`` the expert rule admits."""
    counts = expert_counts(expert_rows, task)
    if TRAIN not in counts:
        return []
    return [name for name, (wins, n) in counts.items()
            if name != TRAIN and expert_verdict(wins, n, *counts[TRAIN]) == "yes"]


def pooled(per_seed: dict[int, dict[tuple, bool]]) -> tuple[int, int]:
    """Successes and episodes of one setting's training seeds (:func:`~gazegoal.study.study.successes`) pooled."""
    return sum(sum(episodes.values()) for episodes in per_seed.values()), sum(len(e) for e in per_seed.values())


def success_by_region(rows: list[dict], task: str, goal_source: str, setting: str) -> list[dict]:
    """One setting's success in each region it ran in (training region first, then by distance):
    region, distance, successes, episodes, training seeds, the 95 % Wilson interval of the episodes
    pooled and their mean sub-tasks done (where the failures stop), all from the first state."""
    out = []
    for name in dict.fromkeys(r["region"] for r in rows if (r["task"], r["goal_source"], r["setting"]) ==
                              (task, goal_source, setting)):
        per_seed = successes(rows, task, setting, goal_source, name)
        wins, n = pooled(per_seed)
        distance = next(r["distance"] for r in rows if r["region"] == name and r["task"] == task)
        low, high = wilson(wins, n)
        done = [count for episodes in successes(rows, task, setting, goal_source, name, field="subtasks_done").values()
                for count in episodes.values()]
        out.append({"region": name, "distance": distance, "success": wins, "episodes": n, "seeds": len(per_seed),
                    "low": low, "high": high, "subtasks_done": float(np.mean(done))})
    return sorted(out, key=lambda r: (r["region"] != TRAIN, r["distance"], r["region"]))


def drop(rows: list[dict], task: str, goal_source: str, setting: str, region: str) -> Interval | None:
    """How much less often ``setting`` succeeds in ``region`` than in the training region: per training
    seed its success rate there minus here (the scenes differ, so episodes pair only through the
    seed), as a t-interval over the seeds both regions have; None where there are none."""
    inside, outside = (successes(rows, task, setting, goal_source, name) for name in (TRAIN, region))
    seeds = sorted(set(inside) & set(outside))
    if not seeds:
        return None
    return seed_interval({s: np.array([np.mean(list(inside[s].values())) - np.mean(list(outside[s].values()))])
                          for s in seeds})


@dataclass(frozen=True)
class Comparison:
    """One hypothesis in one outside region: its interval, p-values and verdicts (raw and after Holm)."""

    hypothesis: str
    region: str
    interval: Interval
    p_above: float
    p_below: float
    holm_above: float = 1.0
    holm_below: float = 1.0

    @property
    def verdict(self) -> str:
        return verdict(self.interval.low, self.interval.high, 0.0)

    @property
    def holm_verdict(self) -> str:
        return "supported" if self.holm_above < ALPHA else "refuted" if self.holm_below < ALPHA else "undetermined"


def comparisons(rows: list[dict], task: str, goal_source: str, outside: list[str], gaze: str = "gaze",
                fixed: str | None = None) -> list[Comparison]:
    """G1 and G2 (``gaze`` against none), G3 (``gaze`` against the chosen ``fixed`` horizon, once
    chosen) and G4 (the relative input against the absolute) in each region of ``outside`` where both
    sides have run (G2: in the training region too, on the seeds all four evaluations share),
    Holm-corrected within each hypothesis."""
    inside = paired(rows, task, goal_source, gaze, "none")
    out = []
    for hypothesis in OUTSIDE:
        family = []
        for name in outside if hypothesis != "G3" or fixed else ():
            if hypothesis == "G4":
                away = paired(rows, task, goal_source, RELATIVE, "gaze", name)
            elif hypothesis == "G3":
                away = paired(rows, task, goal_source, gaze, fixed, name)
            else:
                away = paired(rows, task, goal_source, gaze, "none", name)
            if hypothesis == "G2":
                away = {s: np.array([away[s].mean() - inside[s].mean()]) for s in away if s in inside}
            if away:
                iv = seed_interval(away)
                family.append(Comparison(hypothesis, name, iv, iv.p_above(0.0), iv.p_below(0.0)))
        above, below = holm([c.p_above for c in family]), holm([c.p_below for c in family])
        out += [Comparison(c.hypothesis, c.region, c.interval, c.p_above, c.p_below, a, b)
                for c, a, b in zip(family, above, below)]
    return out


def mid_task(rows: list[dict], task: str, goal_source: str, gaze: str = "gaze") -> Comparison | None:
    """R1 (docs/hypotheses.md, fixed 2026-12-24): ``gaze`` - none from mid-task starts in the training
    region, each training seed's paired episodes pooled over every start sub-task k it has both
    settings at, then the t-interval over the seeds that have them all; None before any has run."""
    starts = sorted({r["start_subtask"] for r in rows if (r["task"], r["goal_source"]) == (task, goal_source)} - {0})
    pooled: dict[int, list[np.ndarray]] = {}
    for k in starts:
        for seed, diffs in paired(rows, task, goal_source, gaze, "none", TRAIN, k).items():
            pooled.setdefault(seed, []).append(diffs)
    diffs = {seed: np.concatenate(found) for seed, found in pooled.items() if len(found) == len(starts)}
    if not diffs:
        return None
    iv = seed_interval(diffs)
    p_above, p_below = iv.p_above(0.0), iv.p_below(0.0)
    return Comparison("R1", TRAIN, iv, p_above, p_below, p_above, p_below)
