"""The downstream study's hypotheses (docs/hypotheses.md) read on its episode rows: each paired
comparison gaze - X with its t-interval over training seeds, one-sided p-values and verdict, raw and
after Holm's correction within a task and goal source, and the dose-response's tolerated error.

A reading on fewer training seeds than its replication is interim: it is shown, marked, and a
verdict or a tolerance waits for the rest.
"""

from __future__ import annotations

import numpy as np

from .intervals import ALPHA, half_width, holm, seed_interval, verdict
from .study import (DOSE_MARGIN, HYPOTHESES, PERTURBATIONS, SideStudy, best_fixed, fixed_seeds, paired, seeds_planned,
                    successes, tied_with_best)

# "where sigma is about 0.3" (docs/hypotheses.md, power): the spread over seeds that gets the power note
SIGMA_NOTE = 0.25


def interim(seeds: int, required: int) -> str:
    """The mark of a reading below its replication (empty at it): a verdict or a tolerance waits for it."""
    return f" (interim: {seeds} of {required} seeds)" if seeds < required else ""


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


def tested(diffs: dict, margin: float) -> dict:
    """One paired comparison's interval, spread, one-sided p-values and raw verdict."""
    iv = seed_interval(diffs)
    return {"mean": iv.mean, "low": iv.low, "high": iv.high, "seed_sd": iv.seed_sd,
            "p_above": iv.p_above(margin), "p_below": iv.p_below(margin), "raw": verdict(iv.low, iv.high, margin),
            "note": power_note(iv.seed_sd, iv.seeds)}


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


def dose_points(rows: list[dict], task: str, source: str) -> list[dict]:
    """The dose-response (D): each perturbation of the true boundaries that has run, against the
    oracle, paired: its shift, seeds, X - oracle with its interval, whether it is tolerated (the
    interval above :data:`~gazegoal.study.study.DOSE_MARGIN`) and its interim mark."""
    points = []
    for setting, perturbation in PERTURBATIONS.items():
        diffs = paired(rows, task, source, setting, "oracle")
        if diffs:
            iv = seed_interval(diffs)
            points.append({"setting": setting, "label": setting.removeprefix("oracle "), "shift": perturbation.get("shift"),
                           "seeds": len(diffs), "mean": iv.mean, "low": iv.low, "high": iv.high})
    for p in points:
        p["tolerated"] = verdict(p["low"], p["high"], DOSE_MARGIN) == "supported"
        p["interim"] = interim(p["seeds"], seeds_planned(task, p["setting"]))
    return points


def tolerated_shift(points: list[dict], direction: int) -> str:
    """The largest shift k in ``direction`` (-1 earlier, +1 later) whose interval D's rule reads as
    tolerated, with how many shifts it read and what it left out; "not run" when none has."""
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
