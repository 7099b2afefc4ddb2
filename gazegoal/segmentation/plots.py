"""The segmentation's figures: change scores (the paper's Fig. 3), a segmentation strip (Fig. 4),
sweep heatmaps and the viewer's still; :func:`save_figure` writes them and the study's
(:mod:`gazegoal.study.plots`)."""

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
    return save_figure(fig, path)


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
    return save_figure(fig, path)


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
    return save_figure(fig, path)


def save_figure(fig, path):
    """``fig`` written to ``path`` (its folder made) and closed, at every figure's resolution; with no
    ``path``, returned open."""
    if path is not None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=120)
        plt.close(fig)
    return fig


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
    return save_figure(fig, path)
