"""The paper's experiments on any dataset: the ablation table (Table I), the hyperparameter sweep
(the heatmaps) and peer segmenters, scored for consistency and, where the data has ground truth,
for accuracy against the true gaze transitions."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from gazegoal.data.dataset import dataset_task, load_demos
from gazegoal.data.files import write_csv

from .features import DEFAULT_ENCODER, DEFAULT_PRETRAINED
from .metrics import TOLERANCE, accuracy, ground_truth, is_correct, minority
from .operators import with_operator
from .segment import GazeSegmenter, SegmenterConfig

ABLATIONS = {
    "ours": {},
    "w/o refine": {"refine": False},
    "w/o feat": {"use_feat": False},
    "w/o feat, refine": {"use_feat": False, "refine": False},
    "w/o pos": {"use_pos": False},
    "w/o pos, refine": {"use_pos": False, "refine": False},
}
POSITION_ONLY = ("w/o feat", "w/o feat, refine")  # the rows that need no image features
# Table I of the paper: minority demos per setting and task, of PAPER_DEMOS demos each
PAPER_DEMOS = {"WrapCandy": 64, "MoveFlask": 106, "OpenCap": 110}
PAPER_TABLE_I = {
    "ours": {"WrapCandy": 0, "MoveFlask": 1, "OpenCap": 0},
    "w/o refine": {"WrapCandy": 1, "MoveFlask": 7, "OpenCap": 39},
    "w/o feat": {"WrapCandy": 0, "MoveFlask": 1, "OpenCap": 0},
    "w/o feat, refine": {"WrapCandy": 1, "MoveFlask": 6, "OpenCap": 22},
    "w/o pos": {"WrapCandy": 0, "MoveFlask": 1, "OpenCap": 24},
    "w/o pos, refine": {"WrapCandy": 34, "MoveFlask": 5, "OpenCap": 55},
}
SWEEP_WINDOWS = (5, 10, 15, 20, 25, 30)
SWEEP_THETA_POS = (25, 50, 75, 100, 125, 150)
TRUE_TRANSITIONS = "true transitions"  # the oracle's own boundaries, scored as a segmenter
FIXED_HORIZON = 10  # robomimic HBC's sub-goal horizon, as a peer "segmenter"


@dataclass
class Row:
    dataset: str
    method: str
    demos: int
    minority: int
    correct: int | None = None  # demos segmented correctly (metrics.is_correct)
    f1: float | None = None
    mae: float | None = None
    task: str | None = None  # the simulated task the dataset records (for totals: the tasks, comma-separated)

    def paper(self) -> str:
        """The paper's figure for this cell (its minority fraction), where it has one."""
        if self.method not in PAPER_TABLE_I:
            return ""
        tasks = self.task.split(",") if self.task else []
        if not tasks or not all(t in PAPER_DEMOS for t in tasks):
            return ""
        minority, demos = sum(PAPER_TABLE_I[self.method][t] for t in tasks), sum(PAPER_DEMOS[t] for t in tasks)
        return f"{minority} / {demos} ({minority / demos:.0%})"


def score(dataset: str, method: str, boundaries, truth, tolerance: int = TOLERANCE) -> Row:
    row = Row(dataset, method, len(boundaries), sum(minority(boundaries)))
    if truth is not None:
        acc = accuracy(boundaries, truth, tolerance)
        row.correct, row.f1, row.mae = acc.correct, acc.f1, acc.mean_abs_error
    return row


def run_segmenter(demos, config: SegmenterConfig, features=None):
    results = GazeSegmenter(config).fit_predict(demos, features if config.use_feat else None)
    return [r.boundaries if r.ok else None for r in results]


def peer_boundaries(demos, config: SegmenterConfig, n_boundaries: int) -> dict[str, list]:
    """Generic change-point detection and fixed splits on the same filtered gaze."""
    import ruptures

    seg = GazeSegmenter(config, use_feat=False)
    scores = seg.scores(demos)
    out: dict[str, list] = {"KernelCPD": [], "Binseg": [], "uniform": [], f"fixed H={FIXED_HORIZON}": []}
    for s in scores:
        n = len(s.filtered)
        signal = s.filtered
        for name, algo in (("KernelCPD", ruptures.KernelCPD(kernel="linear", min_size=2)),
                           ("Binseg", ruptures.Binseg(model="l2", min_size=2))):
            bkps = algo.fit(signal).predict(n_bkps=n_boundaries) if n_boundaries else [n]
            out[name].append(np.array([0, *bkps], dtype=np.int64))
        out["uniform"].append(np.linspace(0, n, n_boundaries + 2).round().astype(np.int64))
        out[f"fixed H={FIXED_HORIZON}"].append(np.unique(np.r_[np.arange(0, n, FIXED_HORIZON), n]))
    return out


def ablate(paths, config: SegmenterConfig, clip_pretrained=DEFAULT_PRETRAINED, peers: bool = True,
           methods=tuple(ABLATIONS), tolerance: int = TOLERANCE, operator=None,
           encoder: str = DEFAULT_ENCODER) -> list[Row]:
    """Table I for each dataset (+ totals), with peers on the same data; ``methods`` picks the
    rows (``POSITION_ONLY`` needs no images and no CLIP weights); a demo is correct with every
    boundary within ``tolerance`` steps of its true transition; an ``operator`` (a preset's name,
    ``"task"`` or a profile: :func:`~gazegoal.segmentation.operators.with_operator`) re-synthesises simulated
    demos' gaze first; ``encoder`` names the gaze-crop features of the feature rows."""
    from .pipeline import compute_features, feature_cache_dir

    unknown = sorted(set(methods) - set(ABLATIONS))
    if unknown:
        raise ValueError(f"ablate: expected settings among {', '.join(ABLATIONS)}, got {unknown}")
    needs_features = any(replace(config, **ABLATIONS[m]).use_feat for m in methods)
    rows: list[Row] = []
    for path in paths:
        name = Path(path).stem
        demos = load_demos(path, images=needs_features)
        if operator is not None:
            demos = with_operator(path, demos, operator)
        features = None
        if needs_features:
            features = compute_features(demos, config, clip_pretrained, cache_dir=feature_cache_dir(path), encoder=encoder)
        truth = ground_truth(demos)
        task = dataset_task(path)
        for method in methods:
            bounds = run_segmenter(demos, replace(config, **ABLATIONS[method]), features)
            row = score(name, method, bounds, truth, tolerance)
            row.task = task
            rows.append(row)
        if truth is not None:  # the floor: demos whose true sub-task timing already lies off the majority's
            row = score(name, TRUE_TRANSITIONS, [np.r_[0, t, len(d)] for t, d in zip(truth, demos)], truth, tolerance)
            row.task = task
            rows.append(row)
        if peers:
            k = int(np.median([len(t) for t in truth])) if truth is not None else None
            if k is None:
                k = GazeSegmenter(config, use_feat=False).fit(demos).target_ - 1
            for method, bounds in peer_boundaries(demos, config, k).items():
                rows.append(score(name, method, bounds, truth, tolerance))
    totals = []
    for method in dict.fromkeys(r.method for r in rows):
        group = [r for r in rows if r.method == method]
        total = Row("total", method, sum(r.demos for r in group), sum(r.minority for r in group))
        tasks = [r.task for r in group]
        if all(tasks) and len(set(tasks)) == len(tasks):  # the paper's total covers each task once
            total.task = ",".join(tasks)
        if all(r.correct is not None for r in group):
            total.correct = sum(r.correct for r in group)
        totals.append(total)
    return rows + totals


def format_table(rows: list[Row]) -> str:
    datasets = list(dict.fromkeys(r.dataset for r in rows))
    methods = list(dict.fromkeys(r.method for r in rows))
    cell = {(r.dataset, r.method): r for r in rows}
    with_paper = [d for d in datasets if any(cell[(d, m)].paper() for m in methods if (d, m) in cell)]
    header = [f"{d} | paper" if d in with_paper else d for d in datasets]
    lines = ["minority demos (count or timing differs from the majority) / demos; [correct vs ground truth]; "
             "paper: Table I of Takizawa et al. 2025",
             "| method | " + " | ".join(header) + " |",
             "|---" * (len(datasets) + len(with_paper) + 1) + "|"]
    for m in methods:
        cells = []
        for d in datasets:
            r = cell.get((d, m))
            if r is None:
                cells.extend([""] * (1 + (d in with_paper)))
                continue
            text = f"{r.minority} / {r.demos}"
            if r.correct is not None:
                text += f" [{r.correct}]"
            cells.append(text)
            if d in with_paper:
                cells.append(r.paper())
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def write_rows(rows: list[Row], path: Path) -> None:
    write_csv(path, [r.__dict__ for r in rows], list(Row.__dataclass_fields__))


@dataclass
class Sweep:
    """Per setting ("refine", "no refine"), a (window, theta_pos) grid of demo counts: demos
    segmented ``correct`` against the oracle's transitions where the dataset has them, otherwise
    demos in the ``majority`` (the paper's measure, for real data)."""

    grids: dict[str, np.ndarray]
    windows: tuple[int, ...]
    thetas: tuple[float, ...]
    measure: str  # "correct" or "majority"
    demos: int


def sweep(path, config: SegmenterConfig, windows=SWEEP_WINDOWS, thetas=SWEEP_THETA_POS, operator=None,
          tolerance: int = TOLERANCE) -> Sweep:
    """The segmenter over window x theta_pos, position only, with and without refinement (the
    paper's heatmaps); ``config`` gives the other parameters (``min_seg``...); ``operator`` and
    ``tolerance`` as for :func:`ablate`."""
    demos = load_demos(path)
    if operator is not None:
        demos = with_operator(path, demos, operator)
    truth = ground_truth(demos)
    grids = {"refine": np.zeros((len(windows), len(thetas)), int), "no refine": np.zeros((len(windows), len(thetas)), int)}
    for i, w in enumerate(windows):
        base = replace(config, window=w, use_feat=False, use_pos=True)
        seg = GazeSegmenter(base)
        scores = seg.scores(demos)  # filtering depends on the window only
        for j, theta in enumerate(thetas):
            for key, refine in (("refine", True), ("no refine", False)):
                s = GazeSegmenter(replace(base, theta_pos=float(theta), refine=refine))
                results = s.fit(demos, scores=scores).predict(demos, scores=scores)
                bounds = [r.boundaries if r.ok else None for r in results]
                if truth is not None:
                    grids[key][i, j] = sum(is_correct(b, t, tolerance) for b, t in zip(bounds, truth))
                else:
                    grids[key][i, j] = len(bounds) - sum(minority(bounds))
    return Sweep(grids, tuple(windows), tuple(thetas), "correct" if truth is not None else "majority", len(demos))
