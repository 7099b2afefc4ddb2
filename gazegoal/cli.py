"""The ``gazegoal`` command: collect, render and segment demonstrations."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import fields

from .segment import SegmenterConfig


def _collect(args) -> int:
    from gazegoal.envs.recorder import collect, parse_size

    image_size = None if args.no_images else parse_size(args.images)
    summary = collect(
        task=args.task,
        demos=args.demos,
        seed=args.seed,
        out=args.out,
        workers=args.workers,
        image_size=image_size,
        resume=args.resume,
    )
    print(
        f"wrote {summary['demos']} {args.task} demos to {summary['out']} "
        f"({summary['attempts']} attempts, discarded: {summary['failures'] or 'none'})"
    )
    return 0


def _render(args) -> int:
    from gazegoal.envs.recorder import parse_size, render_dataset

    frames = render_dataset(args.dataset, parse_size(args.images))
    print(f"rendered {frames} stereo frames into {args.dataset}")
    return 0


def _segment(args) -> int:
    from .pipeline import segment_dataset

    config = SegmenterConfig(
        window=args.window,
        theta_pos=args.theta_pos,
        theta_feat=args.theta_feat,
        crop=args.crop,
        min_seg=args.min_seg,
        use_pos=not args.no_pos,
        use_feat=not args.no_feat,
        refine=not args.no_refine,
    )
    report = segment_dataset(args.dataset, config, clip_pretrained=args.clip_pretrained, write=True)
    print(report.summary())
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(report.to_json(), fh, indent=2)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="gazegoal", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("collect", help="record expert demonstrations with gaze in simulation")
    p.add_argument("--task", default="OpenCap")
    p.add_argument("--demos", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="output .hdf5 path")
    p.add_argument("--workers", type=int, default=1)
    group = p.add_mutually_exclusive_group()
    group.add_argument("--images", default="320x180", help="stereo image size WxH")
    group.add_argument("--no-images", action="store_true", help="record states only (render later)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted collection")
    p.set_defaults(func=_collect)

    p = sub.add_parser("render", help="add stereo images to a dataset by replaying its states")
    p.add_argument("dataset")
    p.add_argument("--images", default="320x180")
    p.set_defaults(func=_render)

    defaults = {f.name: f.default for f in fields(SegmenterConfig)}
    p = sub.add_parser("segment", help="segment demos into sub-tasks from gaze")
    p.add_argument("dataset", help="a gazegoal .hdf5 file or a folder of the authors' .h5 demos")
    p.add_argument("--window", type=int, default=defaults["window"])
    p.add_argument("--theta-pos", type=float, default=defaults["theta_pos"])
    p.add_argument("--theta-feat", type=float, default=defaults["theta_feat"])
    p.add_argument("--crop", type=int, default=defaults["crop"])
    p.add_argument("--min-seg", type=int, default=None, help="default round(1.5 * window)")
    p.add_argument("--no-pos", action="store_true")
    p.add_argument("--no-feat", action="store_true")
    p.add_argument("--no-refine", action="store_true")
    p.add_argument("--clip-pretrained", default="laion2b_s34b_b79k", help="open_clip tag, checkpoint path or 'none'")
    p.add_argument("--json", help="write per-demo boundaries, thresholds and status here")
    p.set_defaults(func=_segment)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, FileExistsError, PermissionError, FileNotFoundError) as exc:
        print(f"gazegoal {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
