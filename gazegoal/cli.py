"""The ``gazegoal`` command: collect, render, segment, ablate, sweep and plot demonstrations."""

from __future__ import annotations

import argparse
import sys
from dataclasses import fields
from pathlib import Path

from . import logs
from .constants import DEFAULT_LOOP, LOOPS
from .export import SUBTASK_SOURCES
from .segmentation.experiments import (ABLATIONS, POSITION_ONLY, SWEEP_THETA_POS, SWEEP_WINDOWS, ablate,
                                       format_table, sweep, write_rows)
from .segmentation.features import DEFAULT_ENCODER, DEFAULT_PRETRAINED, ENCODERS, NO_WEIGHTS, weights_arg
from .data.dataset import IMAGE_SIZE
from .envs.placements import TRAIN
from .envs.tasks import TASKS
from .data.files import write_csv, write_json
from .segmentation.metrics import TOLERANCE
from .segmentation.segment import BLINKS, SegmenterConfig
from .view import demo_range

IMAGE_SIZE_FLAG = "x".join(map(str, IMAGE_SIZE))


def _collect(args) -> int:
    from gazegoal.constants import parse_size
    from gazegoal.envs.recorder import collect

    image_size = None if args.no_images else parse_size(args.images)
    summary = collect(
        task=args.task,
        demos=args.demos,
        seed=args.seed,
        out=args.out,
        workers=args.workers,
        image_size=image_size,
        resume=args.resume,
        action_noise=args.action_noise,
        profile=args.operator,
        placements=args.placements,
        control_loop=args.control_loop,
    )
    print(
        f"wrote {summary['demos']} {args.task} demos to {summary['out']} "
        f"({summary['attempts']} attempts, discarded: {summary['failures'] or 'none'})"
    )
    return 0


def _render(args) -> int:
    from gazegoal.constants import parse_size
    from gazegoal.envs.recorder import render_dataset

    frames = render_dataset(args.dataset, parse_size(args.images))
    print(f"rendered {frames} stereo frames into {args.dataset}")
    return 0


def _export(args) -> int:
    from gazegoal.export import export_lerobot

    info = export_lerobot(args.dataset, args.lerobot, subtasks=args.subtasks)
    print(f"wrote {info['total_episodes']} episodes, {info['total_frames']} frames to {args.lerobot} (LeRobot {info['codebase_version']})")
    return 0


def _check_output(output: str | None, flag: str, inputs: list[str]) -> None:
    """An output that would replace one of the command's inputs, or that names a folder, is refused
    before any work (not after it, with the work's result unwritten)."""
    if output and Path(output).is_dir():
        raise ValueError(f"{flag} {output}: expected a file to write, got a folder")
    if output and any(Path(output).resolve() == Path(i).resolve() for i in inputs):
        raise ValueError(f"{flag} {output}: expected a file other than the input it would replace")


def _segment(args) -> int:
    from .segmentation.pipeline import segment_dataset

    _check_output(args.json, "--json", [args.dataset])
    report = segment_dataset(args.dataset, _config(args), clip_pretrained=args.clip_pretrained, encoder=args.encoder,
                             write=True, strict=args.strict)
    print(report.summary())
    if args.json:
        write_json(Path(args.json), report.to_json(), indent=2)
    return 0


def _config(args) -> SegmenterConfig:
    return SegmenterConfig(
        window=args.window,
        theta_pos=args.theta_pos,
        theta_feat=args.theta_feat,
        crop=args.crop,
        min_seg=args.min_seg,
        blinks=args.blinks,
        use_pos=not getattr(args, "no_pos", False),
        use_feat=not getattr(args, "no_feat", False),
        refine=not getattr(args, "no_refine", False),
    )


def _ablate(args) -> int:
    _check_output(args.csv, "--csv", args.datasets)
    methods = POSITION_ONLY if args.position_only else tuple(ABLATIONS)
    rows = ablate(args.datasets, _config(args), clip_pretrained=args.clip_pretrained, peers=not args.no_peers,
                  methods=methods, tolerance=args.tolerance, operator=args.operator, encoder=args.encoder)
    print(format_table(rows))
    if args.csv:
        write_rows(rows, Path(args.csv))
    return 0


def _sweep(args) -> int:
    from .segmentation.plots import heatmaps

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    config = SegmenterConfig(min_seg=args.min_seg, blinks=args.blinks, use_feat=False)
    for path in args.datasets:
        name = Path(path).stem
        result = sweep(path, config, args.windows, args.thetas, operator=args.operator, tolerance=args.tolerance)
        heatmaps(result.grids, result.windows, result.thetas, result.demos, name, out / f"sweep_{name}.png",
                 measure=result.measure)
        write_csv(out / f"sweep_{name}.csv", [
            {"setting": setting, "window": w, "theta_pos": theta, result.measure: int(grid[i, j]), "demos": result.demos}
            for setting, grid in result.grids.items()
            for i, w in enumerate(result.windows) for j, theta in enumerate(result.thetas)])
        best = {k: int(g.max()) for k, g in result.grids.items()}
        print(f"{name}: {result.demos} demos; best {result.measure} {best}; wrote {out / f'sweep_{name}.png'} and .csv")
    return 0


def _plot(args) -> int:
    from .data.dataset import load_demos
    from .segmentation.metrics import ground_truth
    from .segmentation.pipeline import compute_features, feature_cache_dir
    from .segmentation.plots import change_scores, segmentation_strip
    from .segmentation.segment import GazeSegmenter

    config = _config(args)
    demos = load_demos(args.dataset, images=config.use_feat or args.strip)
    if not 0 <= args.demo < len(demos):
        raise ValueError(f"{args.dataset}: --demo {args.demo} out of range (0..{len(demos) - 1})")
    features = (compute_features(demos, config, args.clip_pretrained, cache_dir=feature_cache_dir(args.dataset),
                                 encoder=args.encoder)
                if config.use_feat else None)
    seg = GazeSegmenter(config)
    scores = seg.scores(demos, features)
    results = seg.fit(demos, scores=scores).predict(demos, scores=scores)
    truth = ground_truth(demos)
    out = Path(args.out)
    k = args.demo
    change_scores(scores[k], results[k], config.theta_feat, truth[k] if truth else None,
                  out / f"scores_{demos[k].name}.png", use_feat=config.use_feat)
    print(f"wrote {out / f'scores_{demos[k].name}.png'}")
    if args.strip:
        segmentation_strip(demos[k].left_images, scores[k].filtered, demos[k].frame, results[k].boundaries,
                           config.crop, out / f"strip_{demos[k].name}.png")
        print(f"wrote {out / f'strip_{demos[k].name}.png'}")
    return 0


def _view(args) -> int:
    from .view import view

    _check_output(args.out, "--out", [args.dataset])
    _check_output(args.png, "--png", [args.dataset])
    indices, flag = ((args.demos, f"--demos {args.demos[0]}-{args.demos[-1]}") if args.demos
                     else ([args.demo], f"--demo {args.demo}"))
    print(view(args.dataset, _config(args), indices, flag, out=args.out, spawn=args.spawn,
               clip_pretrained=args.clip_pretrained, encoder=args.encoder, image_size=args.images,
               png=args.png, at=args.at))
    return 0


def _add_scoring_flags(p):
    """What ablate and sweep share: how a demo counts as correct, and whose gaze is scored."""
    p.add_argument("--tolerance", type=int, default=TOLERANCE,
                   help="steps a boundary may lie from its true transition and count as correct")
    p.add_argument("--operator", default=None, metavar="NAME",
                   help="first re-synthesise simulated demos' gaze under this preset of gazegoal.envs.oracle.PROFILES "
                        "('task': each task's own as it stands), the hands as recorded "
                        "(gazegoal.segmentation.operators)")


def _add_method_flags(p, defaults, switches=True):
    """The segmenter's flags, each with the help its SegmenterConfig field gives."""
    helps = {f.name: f.metadata["help"] for f in fields(SegmenterConfig) if "help" in f.metadata}
    p.add_argument("--window", type=int, default=defaults["window"], help=helps["window"])
    p.add_argument("--theta-pos", type=float, default=defaults["theta_pos"], help=helps["theta_pos"])
    p.add_argument("--theta-feat", type=float, default=defaults["theta_feat"], help=helps["theta_feat"])
    p.add_argument("--crop", type=int, default=defaults["crop"], help=helps["crop"])
    p.add_argument("--min-seg", type=int, default=None, help=helps["min_seg"])
    p.add_argument("--blinks", choices=BLINKS, default=defaults["blinks"], help=helps["blinks"])
    p.add_argument("--encoder", choices=ENCODERS, default=DEFAULT_ENCODER,
                   help="gaze-crop features: the paper's CLIP, or an ImageNet EfficientNet-Lite0 with weights from PyPI")
    p.add_argument("--clip-pretrained", type=weights_arg, default=DEFAULT_PRETRAINED,
                   help=f"open_clip tag, checkpoint path or {NO_WEIGHTS} (random weights)")
    if switches:
        p.add_argument("--no-pos", action="store_true", help=helps["use_pos"])
        p.add_argument("--no-feat", action="store_true", help=helps["use_feat"])
        p.add_argument("--no-refine", action="store_true", help=helps["refine"])


def _int_list(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None


def _float_list(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


def _add_collect(p: argparse.ArgumentParser) -> None:
    p.add_argument("--task", default="OpenCap", help=f"task: {' | '.join(TASKS)}")
    p.add_argument("--demos", type=int, default=10, help="successful demos to record")
    p.add_argument("--seed", type=int, default=0, help="the collection's seed (one per attempt follows from it)")
    p.add_argument("--out", required=True, help="output .hdf5 path")
    p.add_argument("--workers", type=int, default=1, help="processes collecting attempts, at most one per core")
    group = p.add_mutually_exclusive_group()
    group.add_argument("--images", default=IMAGE_SIZE_FLAG, help="stereo image size WxH")
    group.add_argument("--no-images", action="store_true", help="record states only (render later)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted collection")
    p.add_argument("--operator", default=None,
                   help="a named operator of gazegoal.envs.oracle.PROFILES (default: the task's own)")
    p.add_argument("--action-noise", type=float, default=0.0,
                   help="std of the noise on executed position commands (DART); labels stay clean")
    p.add_argument("--placements", default=TRAIN, metavar="NAME",
                   help="the region scenes are drawn from (gazegoal.envs.placements; default train, the training ranges)")
    p.add_argument("--control-loop", default=DEFAULT_LOOP, choices=LOOPS,
                   help="physics substeps: lean or stock (robosuite's trajectories bit for bit, one family of files) | "
                        "fast (compiled, equal to rounding: other demos, recorded as such)")
    p.set_defaults(func=_collect)


def _add_view(p: argparse.ArgumentParser, defaults: dict) -> None:
    p.add_argument("dataset")
    group = p.add_mutually_exclusive_group()
    group.add_argument("--demo", type=int, default=0, help="demo index")
    group.add_argument("--demos", type=demo_range, metavar="A-B", help="demos A to B, both included")
    group = p.add_mutually_exclusive_group()
    group.add_argument("--out", metavar="FILE.rrd", help="the recording to write (default <dataset name>.rrd)")
    group.add_argument("--spawn", action="store_true", help="open a Rerun viewer (headless: write --out's default)")
    p.add_argument("--images", default=IMAGE_SIZE_FLAG, help="size WxH of the frames rendered for a states-only file")
    p.add_argument("--png", metavar="FILE", help="also a still of the first demo's panels (matplotlib)")
    p.add_argument("--at", type=int, default=None, help="the still's step (default the first refined boundary)")
    _add_method_flags(p, defaults)
    p.set_defaults(func=_view)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="gazegoal", description=__doc__)
    common = argparse.ArgumentParser(add_help=False)  # every command's
    common.add_argument("--verbose", action="store_true", help="also progress notes and robosuite's warnings")
    common.add_argument("--debug", action="store_true", help="an error's full traceback instead of its one line")
    sub = parser.add_subparsers(dest="command", required=True)

    _add_collect(sub.add_parser("collect", parents=[common], help="record expert demonstrations with gaze in simulation"))
    p = sub.add_parser("render", parents=[common], help="add stereo images to a dataset by replaying its states")
    p.add_argument("dataset")
    p.add_argument("--images", default=IMAGE_SIZE_FLAG, help="size WxH of the rendered stereo images")
    p.set_defaults(func=_render)

    defaults = {f.name: f.default for f in fields(SegmenterConfig)}
    p = sub.add_parser("segment", parents=[common], help="segment demos into sub-tasks from gaze")
    p.add_argument("dataset", help="a gazegoal .hdf5 file or a folder of the authors' .h5 demos")
    _add_method_flags(p, defaults)
    p.add_argument("--json", help="write per-demo boundaries, thresholds and status here")
    p.add_argument("--strict", action="store_true",
                   help="in an authors' folder, stop at the first file that is not a demo (default: name it, skip it)")
    p.set_defaults(func=_segment)

    p = sub.add_parser("ablate", parents=[common], help="Table I (six settings), accuracy and peer segmenters per dataset")
    p.add_argument("datasets", nargs="+")
    _add_method_flags(p, defaults, switches=False)
    p.add_argument("--no-peers", action="store_true", help="skip ruptures / uniform / fixed-horizon peers")
    _add_scoring_flags(p)
    p.add_argument("--position-only", action="store_true",
                   help="only the rows without image features (no images or CLIP weights needed)")
    p.add_argument("--csv", help="also write the rows here")
    p.set_defaults(func=_ablate)

    p = sub.add_parser("sweep", parents=[common], help="window x theta_pos heatmaps (position only, with/without refinement)")
    p.add_argument("datasets", nargs="+")
    p.add_argument("--windows", type=_int_list, default=SWEEP_WINDOWS, help="comma-separated median windows")
    p.add_argument("--thetas", type=_float_list, default=SWEEP_THETA_POS, help="comma-separated theta_pos (px)")
    p.add_argument("--min-seg", type=int, default=None, help="default round(1.5 * window)")
    p.add_argument("--blinks", choices=BLINKS, default=defaults["blinks"], help="as for segment")
    p.add_argument("--out", default="sweep", help="folder for the PNG heatmaps and CSVs")
    _add_scoring_flags(p)
    p.set_defaults(func=_sweep)

    p = sub.add_parser("export", parents=[common], help="a dataset in another library's layout (LeRobot v3.0)")
    p.add_argument("dataset")
    p.add_argument("--lerobot", required=True, metavar="DIR", help="the LeRobot dataset folder to write (new or empty)")
    p.add_argument("--subtasks", choices=SUBTASK_SOURCES, default=SUBTASK_SOURCES[0],
                   help="each frame's subtask_index from the gaze segmentation or the oracle's sub-tasks")
    p.set_defaults(func=_export)

    p = sub.add_parser("plot", parents=[common], help="change-score figure (and segmentation strip) of one demo")
    p.add_argument("dataset")
    p.add_argument("--demo", type=int, default=0, help="demo index")
    _add_method_flags(p, defaults)
    p.add_argument("--strip", action="store_true", help="also the frame strip with gaze crops (needs images)")
    p.add_argument("--out", default="figures", help="folder for the PNG figures")
    p.set_defaults(func=_plot)

    _add_view(sub.add_parser("view", parents=[common], help="demos as a Rerun recording: gaze, scores, boundaries, "
                                                          "sub-goals"), defaults)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    logs.configure(args.verbose)
    try:
        return args.func(args)
    except (ValueError, FileExistsError, PermissionError, FileNotFoundError) as exc:
        if args.debug:
            raise
        print(f"gazegoal {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # every finished demo and segmentation is already on disk
        print(f"\ngazegoal {args.command}: interrupted; finished work is kept"
              + (" (--resume continues the collection)" if args.command == "collect" else ""), file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
