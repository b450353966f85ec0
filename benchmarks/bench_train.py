"""Samples per second of the trainer: its data pipeline alone, and its training steps alone.

The pipeline is the trainer's own (``SampleDataset`` through ``StepBatches`` and a DataLoader: shard
reads, PNG/depth decoding, flip, resize, 518 crop, synthetic radar), over a dataset rendered here at
the paper's 640 x 480. A step is the trainer's ``train_step`` (forward, SILog, backward, AdamW) on one
batch already in memory, so neither number hides the other: the loader keeps up when its samples/s
exceed the steps'.

    python benchmarks/bench_train.py                                  # CPU: tiny and vits
    python benchmarks/bench_train.py --device cuda --encoders vits vitb --precision bf16
    python benchmarks/bench_train.py --data DIR ...          # a dataset rendered elsewhere (no bpy needed)
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import torch  # noqa: E402
from torch.utils.data import DataLoader  # noqa: E402

from synthgen.config import RenderConfig  # noqa: E402
from synthgen.train.data import SampleConfig, SampleDataset, StepBatches, open_source  # noqa: E402
from synthgen.train.distributed import World  # noqa: E402
from synthgen.train.loop import TrainConfig, build_optimizer, train_step  # noqa: E402
from synthgen.train.model import DepthNet, ModelSpec  # noqa: E402

DEMO = REPO / "meshes" / "demo_terrain.obj"
MAX_DEPTH = 200.0  # the demo terrain's views reach ~90 m


def loader(dataset: SampleDataset, batch_size: int, batches: int, workers: int, device: torch.device) -> DataLoader:
    return DataLoader(
        dataset,
        batch_sampler=StepBatches(len(dataset), batch_size, batches),
        num_workers=workers,
        pin_memory=device.type == "cuda",
    )


def pipeline_rate(dataset: SampleDataset, batch_size: int, batches: int, workers: int, device: torch.device) -> float:
    """Samples/s the DataLoader delivers; the first batch (worker start-up) is not timed."""
    it = iter(loader(dataset, batch_size, batches + 1, workers, device))
    next(it)
    t = time.perf_counter()
    for _ in it:
        pass
    return batches * batch_size / (time.perf_counter() - t)


def step_rate(encoder: str, batch: dict[str, torch.Tensor], steps: int, device: torch.device, precision: str) -> float:
    """Samples/s of training steps on one in-memory batch, after two warm-up steps (on a GPU its peak
    memory is then ``torch.cuda.max_memory_allocated``)."""
    cfg = TrainConfig(data=["-"], val=["-"], out="-", encoder=encoder, precision=precision, max_depth=MAX_DEPTH)
    model = DepthNet(ModelSpec(encoder, "radar", MAX_DEPTH)).to(device).train()
    optimizer = build_optimizer(model, cfg)
    scaler = torch.amp.GradScaler(device.type, enabled=precision == "fp16")

    def run(n: int) -> None:
        for _ in range(n):
            train_step(model, batch, optimizer, scaler, cfg, World(), device)
        if device.type == "cuda":
            torch.cuda.synchronize()

    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
    run(2)
    t = time.perf_counter()
    run(steps)
    return steps * len(batch["image"]) / (time.perf_counter() - t)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cpu")
    p.add_argument("--encoders", nargs="+", default=["tiny", "vits"])
    p.add_argument("--precision", choices=("fp32", "bf16", "fp16"), default="fp32")
    p.add_argument("--batch-size", type=int, default=4)
    p.add_argument("--input-size", type=int, default=518)
    p.add_argument("--frames", type=int, default=16, help="640 x 480 samples to render for the pipeline")
    p.add_argument("--batches", type=int, default=8, help="timed loader batches per worker setting")
    p.add_argument("--steps", type=int, default=3, help="timed training steps per encoder")
    p.add_argument("--workers", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument(
        "--data",
        metavar="DIR",
        help="a 640 x 480 dataset rendered elsewhere (default: render "
        "--frames here; a GPU machine without bpy needs one carried)",
    )
    args = p.parse_args()
    device = torch.device(args.device)
    print(
        f"{platform.node()}: {os.cpu_count()} cores, torch {torch.__version__}, device {device}, "
        f"load average {os.getloadavg()[0]:.1f}, {torch.get_num_threads()} torch threads"
    )
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(args.data) if args.data else Path(tmp) / "site"
        if not args.data:
            from synthgen.job.run import render  # needs bpy

            render(
                RenderConfig.of(mesh=str(DEMO), n=args.frames, out=str(data), width=640, height=480, seed=0),
                progress=False,
            )
        dataset = SampleDataset([open_source(data)], SampleConfig(args.input_size, max_depth=MAX_DEPTH), train=True)
        print(f"data pipeline, 640x480 -> {args.input_size} crop, batch {args.batch_size}:")
        for workers in args.workers:
            rate = pipeline_rate(dataset, args.batch_size, args.batches, workers, device)
            print(f"  {workers} workers: {rate:8.2f} samples/s")
        batch = next(iter(loader(dataset, args.batch_size, 1, 0, device)))
    print(f"training steps ({args.precision}), batch {args.batch_size} at {args.input_size} x {args.input_size}:")
    for encoder in args.encoders:
        rate = step_rate(encoder, batch, args.steps, device, args.precision)
        peak = f", peak {torch.cuda.max_memory_allocated(device) / 2**30:.2f} GiB" if device.type == "cuda" else ""
        print(f"  {encoder:>4}: {rate:8.2f} samples/s{peak}")


if __name__ == "__main__":
    main()
