"""The paper's training recipe (AdamW, 10x learning rate for new weights and the head, polynomial decay,
SILog on the fused depth, best-AbsRel checkpoint) and evaluation over datasets."""

from __future__ import annotations

import csv
import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader
from tqdm import tqdm

from synthgen.errors import SynthgenError
from synthgen.sensors.radar import DEFAULT_PRESET, load_model
from synthgen.train import distributed
from synthgen.train.checkpoint import load_checkpoint_weights, save_checkpoint
from synthgen.train.data import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    SampleConfig,
    SampleDataset,
    Source,
    StepBatches,
    open_source,
)
from synthgen.train.distributed import World, world_from_env
from synthgen.train.loss import silog_loss
from synthgen.train.metrics import average, per_sample_metrics
from synthgen.train.model import DepthNet, ModelSpec
from synthgen.train.official import load_official_weights
from synthgen.train.resume import STATE, ResumeState, read_state, restore, save_state

BEST = "best.safetensors"
LAST = "last.safetensors"
PRECISIONS = {"fp32": torch.float32, "bf16": torch.bfloat16, "fp16": torch.float16}


@dataclass(frozen=True)
class TrainConfig:
    data: list[str]
    val: list[str]
    out: str
    encoder: str = "vits"
    method: str = "radar"
    weights: str | None = None  # an official DA-V2 .pth, or a synthgen checkpoint to continue from
    epochs: int = 25
    steps_per_epoch: int = 50_000
    batch_size: int = 8
    lr: float = 5e-6  # pre-trained encoder weights
    new_lr_factor: float = 10.0  # new weights and the DPT head
    weight_decay: float = 0.01
    poly_power: float = 0.9
    silog_lambda: float = 0.5
    input_size: int = 518
    min_depth: float = 1e-3
    max_depth: float = 80.0
    workers: int = 2
    seed: int = 0
    device: str = "auto"
    progress: bool = True
    precision: str = "fp32"  # autocast dtype: fp32 (none), bf16, or fp16 (with a grad scaler)
    save_every: int = 1000  # steps between resume states (also written after each epoch's validation)
    radar_source: str = "corners"  # radar where a sample has none: corners, simulated, stored
    radar_model: str = DEFAULT_PRESET  # the simulated radar: a preset's name or a YAML file
    radar_frames: int = 1  # --radar-source stored: frames of a sequence accumulated into the current one
    camera: str = "cam0"  # a rig's camera to train on (--rig datasets); cam0: each sample's own

    def validate(self) -> None:
        if not self.data:
            raise SynthgenError("training needs at least one --data directory")
        if not self.val:
            raise SynthgenError("training needs at least one --val directory (the best checkpoint is chosen on it)")
        for name in ("epochs", "steps_per_epoch", "batch_size"):
            if getattr(self, name) <= 0:
                raise SynthgenError(f"--{name.replace('_', '-')} must be positive, got {getattr(self, name)}")
        if self.lr <= 0 or self.new_lr_factor <= 0:
            raise SynthgenError("learning rates must be positive")
        if self.precision not in PRECISIONS:
            raise SynthgenError(f"unknown precision {self.precision!r} (choose from {', '.join(PRECISIONS)})")
        if self.save_every < 0:
            raise SynthgenError(f"--save-every must be >= 0 (0: after each epoch only), got {self.save_every}")

    def sample_config(self) -> SampleConfig:
        return SampleConfig(
            input_size=self.input_size,
            min_depth=self.min_depth,
            max_depth=self.max_depth,
            radar_source=self.radar_source,
            radar_model=load_model(self.radar_model),
            radar_frames=self.radar_frames,
        )


@dataclass
class TrainResult:
    best_path: Path
    best_abs_rel: float
    losses: list[float] = field(default_factory=list)
    validation: list[dict[str, dict[str, float]]] = field(default_factory=list)  # per epoch, per dataset


def pick_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def poly_decay(total_steps: int, power: float):
    """Learning-rate factor at a step: (1 - step / total)^power, reaching zero after the last step."""
    return lambda step: max(0.0, 1.0 - step / total_steps) ** power


def build_optimizer(model: DepthNet, cfg: TrainConfig) -> torch.optim.AdamW:
    pretrained, new = model.parameter_groups()
    return torch.optim.AdamW(
        [{"params": pretrained, "lr": cfg.lr}, {"params": new, "lr": cfg.lr * cfg.new_lr_factor}],
        lr=cfg.lr,
        weight_decay=cfg.weight_decay,
    )


def init_weights(model: DepthNet, path: str) -> None:
    """A synthgen checkpoint (.safetensors) continues a run; anything else is read as an official DA-V2 .pth."""
    if Path(path).suffix == ".safetensors":
        load_checkpoint_weights(model, path)
    else:
        load_official_weights(model, path)


@torch.no_grad()
def evaluate(
    model: DepthNet,
    sources: list[Source],
    cfg: SampleConfig,
    device: torch.device,
    batch_size: int = 1,
    workers: int = 0,
    seed: int = 0,
) -> dict[str, dict[str, float]]:
    """Per-dataset averages of per-sample metrics, predictions upsampled to the ground truth's resolution."""
    was_training = model.training
    model.eval()
    results: dict[str, dict[str, float]] = {}
    for source in sources:
        loader = DataLoader(
            SampleDataset([source], cfg, train=False, seed=seed), batch_size=batch_size, num_workers=workers
        )
        samples = []
        for batch in loader:
            pred = model(batch["image"].to(device), batch["radar"].to(device)).depth
            pred = F.interpolate(pred[:, None], size=batch["depth"].shape[-2:], mode="bilinear", align_corners=True)
            samples += per_sample_metrics(pred[:, 0], batch["depth"], batch["mask"])
        results[_unique_name(source.name, results)] = {**average(samples), "samples": float(len(samples))}
    model.train(was_training)
    return results


def _unique_name(name: str, taken: dict) -> str:
    n, candidate = 1, name
    while candidate in taken:
        n += 1
        candidate = f"{name}#{n}"
    return candidate


def _check_run_dir(out: Path) -> None:
    if out.exists() and any(out.iterdir()):
        raise SynthgenError(f"run directory {out} is not empty; choose a new --out (or --resume it)")


def load_run_config(run_dir: str | Path) -> TrainConfig:
    """The settings a run was started with (its config.json), to resume it."""
    path = Path(run_dir) / "config.json"
    if not path.is_file() or not (Path(run_dir) / STATE).is_file():
        raise SynthgenError(f"{run_dir} holds no resumable run (config.json and {STATE}); nothing to resume")
    try:
        return TrainConfig(**json.loads(path.read_text()))
    except (OSError, ValueError, TypeError) as exc:
        raise SynthgenError(f"{path}: unreadable run settings ({exc})") from None


def _truncate_logs(out: Path, step: int, steps_per_epoch: int) -> None:
    """Drop log rows written after the resume state (a killed run may have logged steps it then lost)."""
    for name, keep in (
        ("log.csv", lambda r: int(r["step"]) <= step),
        ("val.csv", lambda r: (int(r["epoch"]) + 1) * steps_per_epoch <= step),
    ):
        with open(out / name, newline="") as f:
            rows = list(csv.DictReader(f))
            header = rows[0].keys() if rows else None
        if header is None:
            continue
        with open(out / name, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(header))
            writer.writeheader()
            writer.writerows(r for r in rows if keep(r))


def _autocast(device: torch.device, precision: str):
    return torch.autocast(device.type, dtype=PRECISIONS[precision], enabled=precision != "fp32")


def train(cfg: TrainConfig, resume: bool = False) -> TrainResult:
    """Train, validating after each epoch; the checkpoint with the lowest mean validation AbsRel is kept.

    Under torchrun every rank trains on its own part of each global batch (``StepBatches``) with DDP;
    rank 0 validates and writes the run directory. ``resume`` continues the run in ``cfg.out`` from its
    resume state, to the same losses as an uninterrupted run.
    """
    cfg.validate()
    world = world_from_env()
    spec = ModelSpec(encoder=cfg.encoder, method=cfg.method, max_depth=cfg.max_depth)
    sample_cfg = cfg.sample_config()
    train_sources = [open_source(d, cfg.camera) for d in cfg.data]
    val_sources = [open_source(d, cfg.camera) for d in cfg.val]
    out = Path(cfg.out)
    state = read_state(out) if resume else None
    if state is not None and state.world_size != world.size:
        raise SynthgenError(
            f"{out} was trained by {state.world_size} processes, this is {world.size}: resume with the same "
            "number (the global batch is the per-process batch times the processes)"
        )
    if not resume:
        _check_run_dir(out)
    device = pick_device(cfg.device)
    device = distributed.start(world, device)
    try:
        return _train(cfg, world, spec, sample_cfg, train_sources, val_sources, out, state, device)
    finally:
        distributed.stop(world)


def _train(
    cfg: TrainConfig,
    world: World,
    spec: ModelSpec,
    sample_cfg: SampleConfig,
    train_sources: list[Source],
    val_sources: list[Source],
    out: Path,
    state: ResumeState | None,
    device: torch.device,
) -> TrainResult:
    if world.main and state is None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "config.json").write_text(json.dumps(asdict(cfg), indent=2) + "\n")
    torch.manual_seed(cfg.seed)
    model = DepthNet(spec)
    if cfg.weights and state is None:
        init_weights(model, cfg.weights)
    model.to(device).train()
    optimizer = build_optimizer(model, cfg)
    total = cfg.epochs * cfg.steps_per_epoch
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, poly_decay(total, cfg.poly_power))
    scaler = torch.amp.GradScaler(device.type, enabled=cfg.precision == "fp16")
    result = TrainResult(best_path=out / BEST, best_abs_rel=math.inf)
    start = 0
    if state is not None:
        restore(state, model, optimizer, scheduler, scaler, str(out / STATE))
        start, result.best_abs_rel = state.step, state.best_abs_rel
        if world.main:
            _truncate_logs(out, start, cfg.steps_per_epoch)
    # DA-V2 leaves DINOv2's mask token and one fusion residual unit unused, so DDP must look for them
    net = DistributedDataParallel(model, find_unused_parameters=True) if world.size > 1 else model
    global_batch = cfg.batch_size * world.size

    dataset = SampleDataset(train_sources, sample_cfg, train=True, seed=cfg.seed)
    loader = DataLoader(
        dataset,
        batch_sampler=StepBatches(len(dataset), cfg.batch_size, total, cfg.seed, start, world.rank, world.size),
        num_workers=cfg.workers,
        pin_memory=device.type == "cuda",
        persistent_workers=cfg.workers > 0,
    )
    logs = RunLogs(out, start, resume=state is not None, enabled=world.main)
    bar = tqdm(
        total=total * global_batch,
        initial=start * global_batch,
        desc="train",
        unit="sample",
        disable=not (cfg.progress and world.main),
        smoothing=0.1,
    )
    batches = iter(loader)
    step = start
    try:
        for epoch in range(start // cfg.steps_per_epoch, cfg.epochs):
            while step < (epoch + 1) * cfg.steps_per_epoch:
                lrs = [g["lr"] for g in optimizer.param_groups]
                loss = train_step(net, next(batches), optimizer, scaler, cfg, world, device)
                scheduler.step()
                step += 1
                result.losses.append(loss)
                logs.step(step, epoch, loss, lrs)
                bar.update(global_batch)
                bar.set_postfix(loss=f"{loss:.4f}", lr=f"{lrs[0]:.2e}")
                if cfg.save_every and step % cfg.save_every == 0 and step % cfg.steps_per_epoch:
                    _save(out, world, model, optimizer, scheduler, scaler, step, result.best_abs_rel, logs)
            if world.main:
                metrics = evaluate(model, val_sources, sample_cfg, device, workers=cfg.workers, seed=cfg.seed)
                result.validation.append(metrics)
                abs_rel = float(np.nanmean([m["abs_rel"] for m in metrics.values()]))
                logs.validation(step, epoch, metrics, prediction_images(model, val_sources, sample_cfg, device))
                info = {"epoch": epoch, "step": step, "val_abs_rel": abs_rel, "validation": metrics}
                save_checkpoint(model, out / LAST, info)
                if abs_rel < result.best_abs_rel:
                    result.best_abs_rel = abs_rel
                    save_checkpoint(model, out / BEST, info)
                bar.write(
                    f"epoch {epoch + 1}/{cfg.epochs}: validation AbsRel {abs_rel:.4f} (best {result.best_abs_rel:.4f})"
                )
            _save(out, world, model, optimizer, scheduler, scaler, step, result.best_abs_rel, logs)
    finally:
        bar.close()
        logs.close()
    if world.main and not result.best_path.exists():  # every validation AbsRel was NaN: no valid ground truth
        raise SynthgenError("validation sets have no valid ground-truth pixel; no best checkpoint was chosen")
    return result


def train_step(
    net: torch.nn.Module,
    batch: dict[str, torch.Tensor],
    optimizer: torch.optim.Optimizer,
    scaler: torch.amp.GradScaler,
    cfg: TrainConfig,
    world: World,
    device: torch.device,
) -> float:
    """One optimizer step on this rank's part of a global batch; returns the global batch's loss."""
    batch = {k: v.to(device, non_blocking=True) for k, v in batch.items()}
    with _autocast(device, cfg.precision):
        out_depth = net(batch["image"], batch["radar"]).depth
    loss = silog_loss(out_depth, batch["depth"], batch["mask"], cfg.silog_lambda, world.all_reduce_sum)
    optimizer.zero_grad(set_to_none=True)
    # each rank's gradient is its pixels' share of the global loss; DDP averages, so scale by the world
    scaler.scale(loss * world.size).backward()
    scaler.step(optimizer)
    scaler.update()
    return loss.item()


def _save(
    out: Path,
    world: World,
    model: DepthNet,
    optimizer: torch.optim.Optimizer,
    scheduler,
    scaler,
    step: int,
    best_abs_rel: float,
    logs: RunLogs,
) -> None:
    """Rank 0 writes the resume state (logs flushed first, so they never lag behind it); the others wait."""
    if world.main:
        logs.flush()
        save_state(out, model, optimizer, scheduler, scaler, step, best_abs_rel, world.size)
    world.barrier()


@torch.no_grad()
def prediction_images(
    model: DepthNet,
    sources: list[Source],
    cfg: SampleConfig,
    device: torch.device,
) -> dict[str, torch.Tensor]:
    """For each validation set, its first sample as RGB | true depth | predicted depth (3 x H x 3W, in [0, 1]),
    so that TensorBoard shows how the predictions evolve."""
    was_training = model.training
    model.eval()
    images: dict[str, torch.Tensor] = {}
    for source in sources:
        item = SampleDataset([source], cfg, train=False)[0]
        pred = model(item["image"][None].to(device), item["radar"][None].to(device)).depth.float().cpu()
        size = item["depth"].shape
        pred = F.interpolate(pred[:, None], size=size, mode="bilinear", align_corners=True)[0]
        mean, std = torch.tensor(IMAGENET_MEAN)[:, None, None], torch.tensor(IMAGENET_STD)[:, None, None]
        rgb = F.interpolate((item["image"] * std + mean)[None], size=size, mode="bilinear", align_corners=True)[0]
        far = float(item["depth"].max()) or cfg.max_depth  # one grey scale for both, up to the farthest true depth
        panels = [rgb, (item["depth"] / far)[None].expand(3, -1, -1), (pred / far).expand(3, -1, -1)]
        images[_unique_name(source.name, images)] = torch.cat(panels, 2).clamp(0, 1)
    model.train(was_training)
    return images


class RunLogs:
    """log.csv (loss and lr per step), val.csv (per epoch and dataset) and TensorBoard events beside them.

    Only rank 0's is enabled. TensorBoard's writer purges events past the resume step, as the CSVs are.
    """

    def __init__(self, out: Path, start: int, resume: bool, enabled: bool) -> None:
        self.enabled = enabled
        if not enabled:
            return
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:
            raise SynthgenError("the trainer's logs need the tensorboard package (pip install -e '.[train]')") from None
        mode = "a" if resume else "w"
        self.log_file = open(out / "log.csv", mode, newline="")
        self.val_file = open(out / "val.csv", mode, newline="")
        self.log, self.val = csv.writer(self.log_file), csv.writer(self.val_file)
        if not resume:
            self.log.writerow(["step", "epoch", "loss", "lr_pretrained", "lr_new"])
            self.val.writerow(["epoch", "dataset", "abs_rel", "delta1", "rmse", "samples"])
        self.tb = SummaryWriter(log_dir=str(out), purge_step=start + 1 if resume else None)

    def step(self, step: int, epoch: int, loss: float, lrs: list[float]) -> None:
        if not self.enabled:
            return
        self.log.writerow([step, epoch, f"{loss:.9g}", f"{lrs[0]:.3e}", f"{lrs[1]:.3e}"])
        self.tb.add_scalar("train/loss", loss, step)
        self.tb.add_scalar("train/lr_pretrained", lrs[0], step)
        self.tb.add_scalar("train/lr_new", lrs[1], step)

    def validation(
        self, step: int, epoch: int, metrics: dict[str, dict[str, float]], images: dict[str, torch.Tensor]
    ) -> None:
        for name, m in metrics.items():
            self.val.writerow([epoch, name, m["abs_rel"], m["delta1"], m["rmse"], int(m["samples"])])
            for key in ("abs_rel", "delta1", "rmse"):
                self.tb.add_scalar(f"val/{name}/{key}", m[key], step)
        for name, image in images.items():
            self.tb.add_image(f"val/{name}/rgb_true_predicted", image, step)
        self.flush()

    def flush(self) -> None:
        if self.enabled:
            self.log_file.flush()
            self.val_file.flush()
            self.tb.flush()

    def close(self) -> None:
        if self.enabled:
            self.log_file.close()
            self.val_file.close()
            self.tb.close()
