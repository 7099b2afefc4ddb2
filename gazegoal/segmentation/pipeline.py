"""Dataset in, boundaries out: loads demos, computes features when asked, runs the segmenter,
writes the result back and reports it."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gazegoal.data.dataset import DatasetError, load_demos, write_boundaries

from .features import DEFAULT_ENCODER, DEFAULT_PRETRAINED
from .metrics import TOLERANCE, accuracy, ground_truth, minority
from .segment import GazeSegmenter, SegmenterConfig, filter_gaze


@dataclass
class Report:
    dataset: str
    config: SegmenterConfig
    target: int | None
    names: list[str]
    results: list
    clipped: dict[str, int] = field(default_factory=dict)
    truth: list | None = None

    def summary(self) -> str:
        counts = Counter(r.n_segments for r in self.results if r.ok)
        invalid = [(n, r.reason) for n, r in zip(self.names, self.results) if not r.ok]
        lines = [
            f"{self.dataset}: {len(self.results)} demos, target segments {self.target}",
            "segment counts: " + ", ".join(f"{c}: {n}" for c, n in sorted(counts.items())),
            f"minority demos: {sum(minority(self.boundaries()))}",
            f"invalid demos: {len(invalid)}" + "".join(f"\n  {n}: {why}" for n, why in invalid),
        ]
        if any(self.clipped.values()):
            lines.append("gaze samples outside the frame (clipped): "
                         + ", ".join(f"{n}: {c}" for n, c in self.clipped.items() if c))
        if self.truth is not None:
            acc = accuracy(self.boundaries(), self.truth)
            lines.append(
                f"against the oracle's transitions: {acc.right_count}/{acc.demos} right count, "
                f"{acc.correct}/{acc.demos} correct (every boundary within {TOLERANCE} steps), "
                f"mean |error| {acc.mean_abs_error:.2f} steps, F1@{TOLERANCE} {acc.f1:.3f}"
            )
        return "\n".join(lines)

    def boundaries(self) -> list[np.ndarray | None]:
        return [r.boundaries if r.ok else None for r in self.results]

    def to_json(self) -> dict:
        return {
            "dataset": self.dataset,
            "config": self.config.to_dict(),
            "target_segments": self.target,
            "demos": {
                n: {"boundaries": r.boundaries.tolist(), "theta_pos": r.theta_pos, "theta_feat": r.theta_feat,
                    "status": "ok" if r.ok else "invalid", "reason": r.reason}
                for n, r in zip(self.names, self.results)
            },
        }


def feature_cache_dir(path) -> Path:
    """Where features of a dataset's demos are cached: beside a file, inside an authors' folder."""
    path = Path(path)
    return (path if path.is_dir() else path.parent) / ".gazegoal_cache"


def compute_features(demos, config: SegmenterConfig, pretrained, cache_dir=None, encoder: str = DEFAULT_ENCODER):
    from .features import make_encoder

    extractor = make_encoder(encoder, pretrained, cache_dir=cache_dir)
    out = []
    for demo in demos:
        filtered, _ = filter_gaze(demo, config, demo.name)
        out.append(extractor.demo_features(demo, filtered, config.crop, config.window))
    return out


def segment_dataset(path, config: SegmenterConfig, clip_pretrained=DEFAULT_PRETRAINED, write=True,
                    strict: bool = False, encoder: str = DEFAULT_ENCODER) -> Report:
    path = Path(path)
    demos = load_demos(path, images=config.use_feat, strict=strict)
    features = None
    if config.use_feat:
        features = compute_features(demos, config, clip_pretrained, cache_dir=feature_cache_dir(path), encoder=encoder)
    segmenter = GazeSegmenter(config)
    try:
        scores = segmenter.scores(demos, features)
    except ValueError as exc:  # a demo the segmenter cannot take (too short, no gaze at all): name the file
        raise DatasetError(f"{path}: {exc}") from None
    segmenter.fit(demos, scores=scores)
    results = segmenter.predict(demos, scores=scores)
    names = [d.name for d in demos]
    if write:
        write_boundaries(path, dict(zip(names, results)), config.to_dict())
    return Report(str(path), config, segmenter.target_, names, results,
                  {s.name: s.clipped for s in scores}, ground_truth(demos))
