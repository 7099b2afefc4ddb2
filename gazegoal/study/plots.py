"""The studies' figures: the downstream study's success bars, paired differences and
dose-response, the generalisation study's success against distance from the training region."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from gazegoal.segmentation.plots import save_figure  # noqa: E402


def result_bars(summary: list[dict], path=None):
    """Success rate per setting with its 95 % interval, each training seed's rate as a dot (when a
    summary has ``per_seed``), and (when given) mean sub-tasks done."""
    for s in summary:
        if isinstance(s.get("per_seed"), str):
            raise TypeError(f"result_bars: expected per_seed as a list of success rates, got {s['per_seed']!r}")
    panels = 2 if all("subtasks_done" in s for s in summary) else 1
    fig, axes = plt.subplots(1, panels, figsize=(panels * (0.9 * len(summary) + 1.5), 3.2), squeeze=False)
    ticks = (range(len(summary)), [s["setting"] for s in summary])
    rates = [s["success"] / max(s["episodes"], 1) for s in summary]
    err = [[r - s["low"] for r, s in zip(rates, summary)], [s["high"] - r for r, s in zip(rates, summary)]]
    axes[0, 0].bar(ticks[0], rates, yerr=err, capsize=4, color="tab:blue")
    for x, s in enumerate(summary):  # the spread a pooled interval hides
        seeds = s.get("per_seed", [])
        axes[0, 0].scatter(np.full(len(seeds), x), seeds, s=14, color="black", zorder=3,
                           label="a training seed" if seeds and x == 0 else None)
    if any(s.get("per_seed") for s in summary):
        axes[0, 0].legend(loc="lower left", fontsize=7)
    axes[0, 0].set_ylim(0, 1)
    axes[0, 0].set_ylabel("success rate (95 % CI)")
    if panels == 2:
        axes[0, 1].bar(ticks[0], [s["subtasks_done"] for s in summary], color="tab:green")
        axes[0, 1].set_ylabel("sub-tasks done (mean)")
    for ax in axes[0]:
        ax.set_xticks(*ticks, rotation=30, ha="right", fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)


def success_by_distance(lines: dict[str, list[dict]], title: str = "", path=None):
    """Success against distance from the training region, one panel per kind of region (the scene
    moved along y, the yaws turned, the arms' start pose) and one line per setting with its 95 %
    interval as a band; the training region is each panel's distance 0 (``lines``: setting -> rows
    of :func:`gazegoal.study.generalization.success_by_region`)."""
    from gazegoal.envs.placements import REGIONS, TRAIN

    known = {r.name: r for r in REGIONS}
    kinds = list(dict.fromkeys(known[r["region"]].kind for rows in lines.values() for r in rows
                               if r["region"] != TRAIN))
    fig, axes = plt.subplots(1, max(len(kinds), 1), figsize=(3.4 * max(len(kinds), 1), 3.2), squeeze=False,
                             sharey=True)
    for ax, kind in zip(axes[0], kinds):
        for setting, rows in lines.items():
            points = sorted((r for r in rows if r["region"] == TRAIN or known[r["region"]].kind == kind),
                            key=lambda r: r["distance"])
            x = [r["distance"] for r in points]
            ax.plot(x, [r["success"] / r["episodes"] for r in points], marker="o", label=setting)
            ax.fill_between(x, [r["low"] for r in points], [r["high"] for r in points], alpha=0.2)
        unit = next(r.unit for r in REGIONS if r.kind == kind)
        ax.set_xlabel(f"{kind}: distance from the training region ({unit})")
        ax.set_ylim(0, 1)
    axes[0, 0].set_ylabel("success rate (95 % CI)")
    axes[0, 0].legend(fontsize=7, loc="lower left")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


def paired_differences(rows: list[dict], path=None):
    """One line per hypothesis tested: the mean paired difference (gaze - X) with its 95 % interval,
    and the hypothesis' margin as a tick (``rows``: label, mean, low, high, margin)."""
    fig, ax = plt.subplots(figsize=(6.5, 0.35 * len(rows) + 1.2))
    y = np.arange(len(rows))[::-1]
    means = np.array([r["mean"] for r in rows])
    err = [means - [r["low"] for r in rows], [r["high"] for r in rows] - means]
    ax.errorbar(means, y, xerr=err, fmt="o", color="tab:blue", capsize=3)
    ax.scatter([r["margin"] for r in rows], y, marker="|", s=200, color="tab:red")
    ax.axvline(0, color="grey", lw=0.8)
    ax.set_yticks(y, [r["label"] for r in rows], fontsize=8)
    reach = max(abs(v) for r in rows for v in (r["low"], r["high"], r["margin"]))
    span = min(1.0, max(0.3, np.ceil((reach + 0.05) * 10) / 10))  # the intervals legible, never past +-1
    ax.set_xlim(-span, span)
    ax.set_xlabel("gaze - X in success, 95 % interval (red: margin)")
    fig.tight_layout()
    return save_figure(fig, path)


def dose_response(points: list[dict], margin: float, path=None):
    """Success against the shift of the true boundaries (``points``: label, shift or None, mean,
    low, high of X - oracle, and ``interim``, truthy below the replication: drawn hollow);
    unshifted perturbations (a boundary missing or extra) to the right, and the loss a
    perturbation may cost and still count as tolerated (``margin``) dashed."""
    shifted = sorted((p for p in points if p["shift"] is not None), key=lambda p: p["shift"])
    other = [p for p in points if p["shift"] is None]
    fig, ax = plt.subplots(figsize=(6.5, 3.2))
    xs = [p["shift"] for p in shifted] + [30 + 8 * i for i in range(len(other))]
    ordered = shifted + other
    means = np.array([p["mean"] for p in ordered])
    err = [means - [p["low"] for p in ordered], [p["high"] for p in ordered] - means]
    ax.errorbar(xs, means, yerr=err, fmt="o-" if not other else "o", capsize=3, color="tab:blue")
    waiting = [i for i, p in enumerate(ordered) if p.get("interim")]
    if waiting:  # below their replication: hollow, not yet read by the tolerance rule
        ax.plot([xs[i] for i in waiting], means[waiting], "o", mfc="white", color="tab:blue", zorder=3,
                label="interim (fewer seeds)")
    ax.axhline(0, color="grey", lw=0.8)
    ax.axhline(margin, color="tab:red", lw=0.8, ls="--", label=f"tolerated above {margin:+.2f}")
    ax.legend(loc="lower left", fontsize=8, frameon=False)
    ax.set_xticks(xs, [f"{p['shift']:+d}" if p["shift"] is not None else p["label"] for p in ordered], fontsize=8)
    ax.set_xlabel("boundaries moved by k steps (later when > 0)")
    ax.set_ylabel("success, X - oracle (95 % CI)")
    fig.tight_layout()
    return save_figure(fig, path)
