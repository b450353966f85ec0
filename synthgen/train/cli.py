"""``synthgen train`` and ``synthgen eval``. torch and transformers are imported inside the commands only,
so that ``synthgen render`` and friends never pay for (or need) the training extra."""

from __future__ import annotations

import argparse
import math
from typing import TYPE_CHECKING

from synthgen.errors import SynthgenError
from synthgen.sensors.radar import DEFAULT_PRESET, PRESETS, load_model
from synthgen.train.metrics import METRICS
from synthgen.train.radar import RADAR_SOURCES

if TYPE_CHECKING:
    from synthgen.train.loop import TrainConfig

TABLE_COLUMNS = (("AbsRel", "abs_rel"), ("delta1", "delta1"), ("RMSE", "rmse"))


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``train`` and ``eval`` subcommands to the main CLI's subparsers."""
    t = subparsers.add_parser("train", help="train the radar-fused depth network on synthgen datasets")
    t.add_argument("--data", nargs="+", metavar="DIR", help="training datasets (mixed)")
    t.add_argument("--val", nargs="+", metavar="DIR", help="validation datasets (best AbsRel kept)")
    t.add_argument("--out", metavar="RUN_DIR", help="new directory for checkpoints and logs")
    t.add_argument(
        "--resume",
        metavar="RUN_DIR",
        help="continue an interrupted run exactly, with its own settings (no --data/--val/--out)",
    )
    t.add_argument("--encoder", choices=("tiny", "vits", "vitb"), default="vits")
    t.add_argument("--method", choices=("radar", "metric", "naive"), default="radar")
    t.add_argument("--weights", metavar="PATH", help="official Depth Anything V2 .pth (or a synthgen checkpoint)")
    t.add_argument("--epochs", type=int, default=25)
    t.add_argument("--steps-per-epoch", type=int, default=50_000)
    t.add_argument("--batch-size", type=int, default=8, help="per process: torchrun's N processes train on N x this")
    t.add_argument("--lr", type=float, default=5e-6, help="for pre-trained weights; new weights get 10x")
    t.add_argument("--input-size", type=int, default=518, help="training crop (a multiple of 14)")
    t.add_argument("--min-depth", type=float, default=1e-3)
    t.add_argument("--max-depth", type=float, default=80.0, help="metric head range and valid-depth bound")
    t.add_argument("--workers", type=int, default=2, help="data-loading processes")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--device", default="auto", help="auto (GPU when available), cpu, cuda, cuda:1, ...")
    t.add_argument(
        "--precision", choices=("fp32", "bf16", "fp16"), default="fp32", help="autocast dtype (fp16 with a grad scaler)"
    )
    t.add_argument(
        "--save-every",
        type=int,
        default=1000,
        metavar="STEPS",
        help="steps between resume states (also after each epoch; 0: after each epoch only)",
    )
    t.add_argument("--no-progress", action="store_true")
    t.add_argument(
        "--radar-source",
        choices=RADAR_SOURCES,
        default="corners",
        help="radar where a sample has none: corners (the paper's), simulated (synthgen.sensors.radar at "
        "every step), stored (the dataset's radar.npy returns)",
    )
    t.add_argument(
        "--radar-model",
        default=DEFAULT_PRESET,
        metavar="PRESET|FILE.yaml",
        help=f"the simulated radar (presets: {', '.join(PRESETS)})",
    )
    t.add_argument(
        "--radar-frames",
        type=int,
        default=1,
        metavar="N",
        help="--radar-source stored: the returns of the last N frames of the sample's sequence, accumulated into "
        "its radar frame through the poses (the paper's rig: 3); a sequence dataset only",
    )
    t.add_argument(
        "--camera",
        default="cam0",
        metavar="NAME",
        help="a rig's camera to train and validate on (datasets rendered with --rig: cam1, ...; default cam0)",
    )
    t.set_defaults(func=run_train)

    e = subparsers.add_parser("eval", help="evaluate a checkpoint: AbsRel, delta1, RMSE per dataset")
    e.add_argument("--data", nargs="+", required=True, metavar="DIR")
    e.add_argument("--checkpoint", required=True, metavar="FILE")
    e.add_argument("--method", choices=("radar", "metric", "naive"), help="naive: scale a metric checkpoint by radar")
    e.add_argument("--input-size", type=int, default=518)
    e.add_argument("--min-depth", type=float, default=1e-3)
    e.add_argument("--max-depth", type=float, help="valid-depth bound (default: the checkpoint's)")
    e.add_argument("--batch-size", type=int, default=1)
    e.add_argument("--workers", type=int, default=0)
    e.add_argument("--device", default="auto")
    e.add_argument("--all-metrics", action="store_true", help="also SqRel, RMSE log, log10, SILog, delta2/3")
    e.add_argument(
        "--radar-source",
        default="corners",
        metavar="SOURCE[,SOURCE...]",
        help=f"radar where a sample has none, one of {', '.join(RADAR_SOURCES)}; several, comma-"
        "separated, give one row per dataset and source",
    )
    e.add_argument("--radar-model", default=DEFAULT_PRESET, metavar="PRESET|FILE.yaml", help="the simulated radar")
    e.add_argument(
        "--radar-frames",
        type=int,
        default=1,
        metavar="N",
        help="--radar-source stored: the returns of the last N frames of the sample's sequence, accumulated into "
        "its radar frame through the poses (the paper's rig: 3); a sequence dataset only",
    )
    e.add_argument("--camera", default="cam0", metavar="NAME", help="a rig's camera to evaluate on (default cam0)")
    e.add_argument(
        "--gt",
        default="dense",
        metavar="TRUTH[,TRUTH...]",
        help="ground truth to score against: dense (the rendered depth), lidar (the stored LiDAR scan projected "
        "into the image, the paper's protocol; a dataset rendered with --lidar), or dense,lidar for both and "
        "their difference",
    )
    e.set_defaults(func=run_eval)


def run_train(args: argparse.Namespace) -> int:
    """A new run from the flags, or (``--resume``) the run's own config.json; workers, device and the
    progress bar may change on resume, as they change no result."""
    import dataclasses

    from synthgen.train.distributed import world_from_env
    from synthgen.train.loop import load_run_config, train

    if args.resume:
        if args.data or args.val or args.out:
            raise SynthgenError("--resume continues a run with its own settings: give no --data, --val or --out")
        cfg = dataclasses.replace(
            load_run_config(args.resume),
            out=args.resume,
            workers=args.workers,
            device=args.device,
            progress=not args.no_progress,
        )
    else:
        cfg = _new_run_config(args)
    result = train(cfg, resume=bool(args.resume))
    if world_from_env().main:  # the other ranks of a torchrun never validate
        print(f"best validation AbsRel {result.best_abs_rel:.4f}: {result.best_path}")
    return 0


def _new_run_config(args: argparse.Namespace) -> TrainConfig:
    from synthgen.train.loop import TrainConfig

    missing = [f"--{n}" for n in ("data", "val", "out") if not getattr(args, n)]
    if missing:
        raise SynthgenError(f"train needs {', '.join(missing)} (or --resume RUN_DIR)")
    return TrainConfig(
        data=list(args.data),
        val=list(args.val),
        out=args.out,
        encoder=args.encoder,
        method=args.method,
        weights=args.weights,
        epochs=args.epochs,
        steps_per_epoch=args.steps_per_epoch,
        batch_size=args.batch_size,
        lr=args.lr,
        input_size=args.input_size,
        min_depth=args.min_depth,
        max_depth=args.max_depth,
        workers=args.workers,
        seed=args.seed,
        device=args.device,
        progress=not args.no_progress,
        precision=args.precision,
        save_every=args.save_every,
        radar_source=args.radar_source,
        radar_model=args.radar_model,
        radar_frames=args.radar_frames,
        camera=args.camera,
    )


def run_eval(args: argparse.Namespace) -> int:
    import dataclasses

    from synthgen.train.checkpoint import load_checkpoint
    from synthgen.train.data import SampleConfig, open_source
    from synthgen.train.loop import evaluate, pick_device

    model, _ = load_checkpoint(args.checkpoint)
    if args.method and args.method != model.spec.method:
        if model.spec.radar or args.method == "radar":
            raise SynthgenError(
                f"a {model.spec.method} checkpoint cannot be evaluated as {args.method} "
                "(only metric and naive share a network)"
            )
        model.spec = dataclasses.replace(model.spec, method=args.method)
    radar_sources = args.radar_source.split(",")
    truths = args.gt.split(",")
    radar_model = load_model(args.radar_model)
    cfgs = [
        SampleConfig(
            input_size=args.input_size,
            min_depth=args.min_depth,
            max_depth=args.max_depth if args.max_depth is not None else model.spec.max_depth,
            radar_source=source,
            radar_model=radar_model,
            radar_frames=args.radar_frames,
            ground_truth=truth,
        )
        for source in radar_sources
        for truth in truths
    ]
    device = pick_device(args.device)
    sources = [open_source(d, args.camera) for d in args.data]
    results: dict[str, dict[str, float]] = {}
    by_truth: dict[str, dict[str, dict[str, float]]] = {truth: {} for truth in truths}
    for cfg in cfgs:
        rows = evaluate(model.to(device), sources, cfg, device, batch_size=args.batch_size, workers=args.workers)
        for name, m in rows.items():
            label = name + (f" [{cfg.radar_source}]" if len(radar_sources) > 1 else "")
            by_truth[cfg.ground_truth][label] = m
            results[label + (f" [{cfg.ground_truth}]" if len(truths) > 1 else "")] = m
    print(f"{model.spec.encoder} / {model.spec.method}: {args.checkpoint}")
    print(format_table(results, all_metrics=args.all_metrics))
    if {"dense", "lidar"} <= set(truths):
        print(format_difference(by_truth["dense"], by_truth["lidar"]))
    return 0


def format_difference(dense: dict[str, dict[str, float]], lidar: dict[str, dict[str, float]]) -> str:
    """How far the sparse LiDAR score lies from the dense one on the same frames, per dataset: lidar - dense."""
    lines = ["lidar - dense, the same frames (the paper scores against LiDAR; synthgen's depth is dense):"]
    for name, d in dense.items():
        s = lidar[name]
        cells = ", ".join(f"{c} {s[k] - d[k]:+.4f}" for c, k in TABLE_COLUMNS)
        lines.append(f"  {name}: {cells} ({int(s['samples'])} of {int(d['samples'])} frames have LiDAR points in view)")
    return "\n".join(lines)


def format_table(results: dict[str, dict[str, float]], all_metrics: bool = False) -> str:
    """One row per dataset, like the paper's Table 3 (AbsRel, delta1, RMSE), plus the sample count."""
    columns = list(TABLE_COLUMNS) + (
        [(k, k) for k in METRICS if k not in dict(TABLE_COLUMNS).values()] if all_metrics else []
    )
    width = max([len("dataset")] + [len(n) for n in results])
    lines = ["  ".join([f"{'dataset':<{width}}"] + [f"{c:>9}" for c, _ in columns] + [f"{'samples':>8}"])]
    for name, m in results.items():
        cells = [f"{'-' if math.isnan(m[k]) else f'{m[k]:.4f}':>9}" for _, k in columns]
        lines.append("  ".join([f"{name:<{width}}"] + cells + [f"{int(m['samples']):>8}"]))
    return "\n".join(lines)
