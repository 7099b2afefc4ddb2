"""How good a segmentation is: consistency across demos (the paper's Table I) and accuracy
against ground-truth gaze transitions (which simulation has and real data does not)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TIMING_TOLERANCE = 0.1  # of the demo's length
TOLERANCE = 2  # steps between a boundary and the true transition it stands for


def true_transitions(gaze_phase: np.ndarray) -> np.ndarray:
    """Steps where the attended landmark changes: the first step of each new fixation phase."""
    gaze_phase = np.asarray(gaze_phase)
    return np.flatnonzero(gaze_phase[1:] != gaze_phase[:-1]) + 1


def ground_truth(demos) -> list[np.ndarray] | None:
    """True transitions of every demo, or None when some demo has no recorded gaze phase."""
    if all(d.gaze_phase is not None for d in demos):
        return [true_transitions(d.gaze_phase) for d in demos]
    return None


def minority(boundaries: list[np.ndarray | None]) -> list[bool]:
    """Demos whose decomposition differs from the majority, in count or in timing.

    Count: the number of segments differs from the mode (an invalid demo, ``None``, always
    differs). Timing: some boundary, as a fraction of the demo's length, lies more than
    ``TIMING_TOLERANCE`` from the median of that boundary over the demos with the modal count.
    """
    counts = [len(b) - 1 if b is not None else -1 for b in boundaries]
    valid = [c for c in counts if c >= 0]
    if not valid:
        return [True] * len(boundaries)
    values, freq = np.unique(valid, return_counts=True)
    mode = int(values[freq == freq.max()].min())
    relative = np.array([np.asarray(b[1:-1]) / b[-1] for b, c in zip(boundaries, counts) if c == mode])
    median = np.median(relative, axis=0) if mode > 1 else np.zeros(0)
    out = []
    for b, c in zip(boundaries, counts):
        if c != mode:
            out.append(True)
        else:
            out.append(bool(np.any(np.abs(np.asarray(b[1:-1]) / b[-1] - median) > TIMING_TOLERANCE)))
    return out


def is_correct(predicted: np.ndarray | None, truth: np.ndarray, tolerance: int = TOLERANCE) -> bool:
    """A demo is segmented correctly when its boundaries match the true transitions one to one,
    each within ``tolerance`` steps (``predicted`` [0, b..., T], None = invalid; ``truth`` interior)."""
    if predicted is None or len(predicted) - 2 != len(truth):
        return False
    return bool(np.all(np.abs(np.asarray(predicted[1:-1]) - np.asarray(truth)) <= tolerance))


@dataclass
class Accuracy:
    demos: int
    right_count: int  # demos with as many boundaries as true transitions
    correct: int  # demos segmented correctly (:func:`is_correct`)
    mean_abs_error: float  # steps, over demos with the right count
    precision: float
    recall: float
    f1: float


def accuracy(predicted: list[np.ndarray | None], truth: list[np.ndarray], tolerance: int = TOLERANCE) -> Accuracy:
    """Boundary accuracy: ``predicted`` [0, b..., T] (None = invalid), ``truth`` interior steps."""
    right, errors, hits, n_pred, n_true = 0, [], 0, 0, 0
    for pred, true in zip(predicted, truth):
        interior = np.asarray(pred[1:-1]) if pred is not None else np.zeros(0, dtype=int)
        true = np.asarray(true)
        n_pred += len(interior)
        n_true += len(true)
        if len(interior) == len(true):
            right += 1
            if len(true):
                errors.extend(np.abs(interior - true).tolist())
        used = set()
        for b in interior:  # greedy one-to-one matching within the tolerance
            near = [i for i, t in enumerate(true) if abs(int(b) - int(t)) <= tolerance and i not in used]
            if near:
                used.add(min(near, key=lambda i: abs(int(b) - int(true[i]))))
                hits += 1
    precision = hits / n_pred if n_pred else 1.0
    recall = hits / n_true if n_true else 1.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
    correct = sum(is_correct(pred, true, tolerance) for pred, true in zip(predicted, truth))
    return Accuracy(len(truth), right, correct, float(np.mean(errors)) if errors else 0.0, precision, recall, f1)
