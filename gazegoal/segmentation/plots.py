"""Figures: change scores (the paper's Fig. 3), a segmentation strip (Fig. 4), sweep heatmaps, the
downstream study's success bars and paired differences, the generalisation study's success
against distance from the training region."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

FEATURE_SCALE = 1000  # as in the paper's figure, so both scores share an axis


def change_scores(scores, result, theta_feat: float, truth=None, path=None, use_feat: bool = True):
    """s_pos and 1000 x s_feat over time, thresholds, detected boundaries (and true transitions)."""
    fig, ax = plt.subplots(figsize=(9, 3.2))
    t = np.arange(len(scores.s_pos))
    ax.plot(t, scores.s_pos, color="tab:red", lw=1.2, label="$s_{pos}$")
    ax.axhline(result.theta_pos, color="tab:red", ls="--", lw=0.8, label=rf"$\theta_{{pos}}$={result.theta_pos:.1f}")
    if use_feat:
        ax.plot(t, scores.s_feat * FEATURE_SCALE, color="tab:blue", lw=1.2, label=r"$s_{feat} \times 1000$")
        ax.axhline(result.theta_feat * FEATURE_SCALE, color="tab:blue", ls="--", lw=0.8,
                   label=rf"$\theta_{{feat}}$={result.theta_feat:.3f}")
    for b in result.boundaries[1:-1]:
        ax.axvline(b, color="k", lw=1.5)
    for b in truth if truth is not None else []:
        ax.axvline(b, color="tab:green", lw=3, alpha=0.4)
    ax.set_xlabel("step (10 Hz)")
    ax.set_ylabel("change score")
    title = f"{scores.name}: boundaries (black)" + (", true transitions (green)" if truth is not None else "")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8, ncol=4, loc="upper right")
    fig.tight_layout()
    return _save(fig, path)


def segmentation_strip(images, filtered_gaze, frame, boundaries, crop: int, path=None, per_segment: int = 4):
    """Frames of each segment with the gaze crop outlined (left eye)."""
    segments = len(boundaries) - 1
    fig, axes = plt.subplots(segments, per_segment, figsize=(2.2 * per_segment, 1.4 * segments), squeeze=False)
    height, width = images.shape[1:3]
    scale = width / frame[0]
    size = crop * scale
    for k in range(segments):
        steps = np.linspace(boundaries[k], boundaries[k + 1] - 1, per_segment).round().astype(int)
        for ax, t in zip(axes[k], steps):
            ax.imshow(images[t])
            x, y = filtered_gaze[t, 0] * scale, filtered_gaze[t, 1] * scale
            ax.add_patch(plt.Rectangle((x - size / 2, y - size / 2), size, size, fill=False, ec="yellow", lw=1.2))
            ax.set_title(f"sub-task {k + 1}, t={t}", fontsize=7)
            ax.axis("off")
    fig.tight_layout()
    return _save(fig, path)


def heatmaps(grids: dict, windows, thetas, n_demos: int, title: str, path=None, measure: str = "correct"):
    fig, axes = plt.subplots(1, len(grids), figsize=(4.2 * len(grids), 3.6), squeeze=False)
    for ax, (name, grid) in zip(axes[0], grids.items()):
        im = ax.imshow(grid, vmin=0, vmax=n_demos, cmap="viridis", origin="lower")
        ax.set_xticks(range(len(thetas)), thetas)
        ax.set_yticks(range(len(windows)), windows)
        ax.set_xlabel(r"$\theta_{pos}$ (px)")
        ax.set_ylabel("window w")
        ax.set_title(f"{title}: {name}", fontsize=9)
        for i in range(grid.shape[0]):
            for j in range(grid.shape[1]):
                ax.text(j, i, str(grid[i, j]), ha="center", va="center", fontsize=7, color="w")
        fig.colorbar(im, ax=ax, label=f"{measure} demos / {n_demos}")
    fig.tight_layout()
    return _save(fig, path)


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
    return _save(fig, path)


def success_by_distance(lines: dict[str, list[dict]], title: str = "", path=None):
    """Success against distance from the training region, one panel per kind of region (the scene
    moved along y, the yaws turned, the arms' start pose) and one line per setting with its 95 %
    interval as a band; the training region is each panel's distance 0 (``lines``: setting -> rows
    of :func:`gazegoal.generalization.success_by_region`)."""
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
    return _save(fig, path)


def _save(fig, path):
    if path is not None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=120)
        plt.close(fig)
    return fig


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
    return _save(fig, path)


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
    return _save(fig, path)


def viewer_still(view, step: int, path=None):
    """The panels of ``gazegoal view`` at one step (a :class:`gazegoal.view.DemoView`): the live and
    sub-goal frames with the gaze (yellow as recorded, cyan filtered), then the series over the demo
    with the step marked: gaze, change scores with both thresholds, sub-task index and blinks."""
    series = 4 if view.s_feat is not None else 3
    fig = plt.figure(figsize=(11, 2.2 + 1.5 * series))
    grid = fig.add_gridspec(1 + series, 4, height_ratios=[1.3] + [1] * series)
    raw, filtered = view.image_gaze(view.gaze[step]), view.image_gaze(view.filtered[step])
    goal = view.subgoal[step]
    for i, (title, frames, t) in enumerate((("live, left", view.left, step), ("live, right", view.right, step),
                                            ("sub-goal, left", view.left, goal), ("sub-goal, right", view.right, goal))):
        ax = fig.add_subplot(grid[0, i])
        ax.imshow(frames[t])
        if i < 2:
            eye = slice(2 * i, 2 * i + 2)
            ax.scatter(*raw[eye], s=30, color="gold", edgecolors="k", label="gaze")
            ax.scatter(*filtered[eye], s=30, color="deepskyblue", edgecolors="k", label="filtered")
        ax.set_title(f"{title} (step {t})", fontsize=8)
        ax.axis("off")
    t = np.arange(len(view))
    axes = [fig.add_subplot(grid[1 + k, :]) for k in range(series)]
    for k, name in enumerate(("lx", "ly", "rx", "ry")):
        axes[0].plot(t, view.gaze[:, k], lw=0.6, color=f"C{k}", alpha=0.5)
        axes[0].plot(t, view.filtered[:, k], lw=1.2, color=f"C{k}", label=name)
    axes[0].set_ylabel("gaze (px)")
    scored = [("$s_{pos}$", view.s_pos, view.theta_pos)] + ([("$s_{feat}$", view.s_feat, view.theta_feat)]
                                                           if view.s_feat is not None else [])
    for ax, (label, values, (default, refined)) in zip(axes[1:], scored):
        ax.plot(t, values, color="tab:red", lw=1.0, label=label)
        ax.axhline(default, color="grey", ls="--", lw=0.8, label=f"default threshold {default:.3g}")
        ax.axhline(refined, color="k", ls="--", lw=0.8, label=f"refined {refined:.3g}")
        for b in view.default[1:-1]:
            ax.axvline(b, color="grey", ls=":", lw=1.2)
        for b in view.refined[1:-1]:
            ax.axvline(b, color="k", lw=1.2)
        for b in view.truth if view.truth is not None else []:
            ax.axvline(b, color="tab:green", lw=3, alpha=0.4)
        ax.set_ylabel("change score")
    axes[-1].step(t, view.detected_subtask, where="post", color="tab:blue", label="detected sub-task")
    if view.truth is not None:
        axes[-1].step(t, view.true_subtask, where="post", color="tab:green", ls="--", label="true sub-task")
    axes[-1].fill_between(t, 0, view.blink * view.detected_subtask.max(initial=1), step="post", color="grey",
                          alpha=0.3, label="blink")
    axes[-1].set_ylabel("sub-task")
    axes[-1].set_xlabel(f"step ({view.rate:g} Hz)")
    for ax in axes:
        ax.axvline(step, color="magenta", lw=1.0)
        ax.set_xlim(0, len(view) - 1)
        ax.legend(fontsize=7, ncol=5, loc="upper right")
    fig.suptitle(f"{view.name}: boundaries before (grey, dotted) and after refinement (black)"
                 + (", true transitions (green)" if view.truth is not None else "") + f"; step {step} (magenta)",
                 fontsize=9)
    fig.tight_layout()
    return _save(fig, path)
