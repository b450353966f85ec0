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
from torch.utils.data import DataLoader, RandomSampler
from tqdm import tqdm

from synthgen.errors import SynthgenError
from synthgen.train.checkpoint import load_checkpoint_weights, save_checkpoint
from synthgen.train.data import SampleConfig, SampleDataset, Source, open_source
from synthgen.train.loss import silog_loss
from synthgen.train.metrics import average, per_sample_metrics
from synthgen.train.model import DepthNet, ModelSpec
from synthgen.train.official import load_official_weights

BEST = "best.safetensors"
LAST = "last.safetensors"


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
    results = {}
    for source in sources:
        loader = DataLoader(SampleDataset([source], cfg, train=False, seed=seed), batch_size=batch_size, num_workers=workers)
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


def _prepare_run_dir(out: Path) -> None:
    if out.exists() and any(out.iterdir()):
        raise SynthgenError(f"run directory {out} is not empty; choose a new --out")
    out.mkdir(parents=True, exist_ok=True)


def train(cfg: TrainConfig) -> TrainResult:
    """Train, validating after each epoch; the checkpoint with the lowest mean validation AbsRel is kept."""
    cfg.validate()
    spec = ModelSpec(encoder=cfg.encoder, method=cfg.method, max_depth=cfg.max_depth)
    sample_cfg = SampleConfig(input_size=cfg.input_size, min_depth=cfg.min_depth, max_depth=cfg.max_depth)
    train_sources = [open_source(d) for d in cfg.data]
    val_sources = [open_source(d) for d in cfg.val]
    out = Path(cfg.out)
    _prepare_run_dir(out)
    (out / "config.json").write_text(json.dumps(asdict(cfg), indent=2) + "\n")

    torch.manual_seed(cfg.seed)
    device = pick_device(cfg.device)
    model = DepthNet(spec)
    if cfg.weights:
        init_weights(model, cfg.weights)
    model.to(device).train()
    optimizer = build_optimizer(model, cfg)
    total = cfg.epochs * cfg.steps_per_epoch
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, poly_decay(total, cfg.poly_power))

    dataset = SampleDataset(train_sources, sample_cfg, train=True, seed=cfg.seed)
    generator = torch.Generator().manual_seed(cfg.seed)
    loader = DataLoader(
        dataset,
        batch_size=cfg.batch_size,
        sampler=RandomSampler(dataset, num_samples=total * cfg.batch_size, generator=generator),
        num_workers=cfg.workers,
        pin_memory=device.type == "cuda",
        drop_last=True,
        persistent_workers=cfg.workers > 0,
    )
    result = TrainResult(best_path=out / BEST, best_abs_rel=math.inf)
    with open(out / "log.csv", "w", newline="") as log_file, open(out / "val.csv", "w", newline="") as val_file:
        log = csv.writer(log_file)
        log.writerow(["step", "epoch", "loss", "lr_pretrained", "lr_new"])
        val_log = csv.writer(val_file)
        val_log.writerow(["epoch", "dataset", "abs_rel", "delta1", "rmse", "samples"])
        bar = tqdm(total=total, desc="train", unit="step", disable=not cfg.progress)
        batches = iter(loader)
        for epoch in range(cfg.epochs):
            for _ in range(cfg.steps_per_epoch):
                batch = {k: v.to(device, non_blocking=True) for k, v in next(batches).items()}
                out_depth = model(batch["image"], batch["radar"]).depth
                loss = silog_loss(out_depth, batch["depth"], batch["mask"], cfg.silog_lambda)
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                lrs = [g["lr"] for g in optimizer.param_groups]
                optimizer.step()
                scheduler.step()
                result.losses.append(loss.item())
                log.writerow([len(result.losses), epoch, f"{loss.item():.6f}", f"{lrs[0]:.3e}", f"{lrs[1]:.3e}"])
                bar.update()
                bar.set_postfix(loss=f"{loss.item():.4f}", lr=f"{lrs[0]:.2e}")
            log_file.flush()
            metrics = evaluate(model, val_sources, sample_cfg, device, workers=cfg.workers, seed=cfg.seed)
            result.validation.append(metrics)
            for name, m in metrics.items():
                val_log.writerow([epoch, name, m["abs_rel"], m["delta1"], m["rmse"], int(m["samples"])])
            val_file.flush()
            abs_rel = float(np.nanmean([m["abs_rel"] for m in metrics.values()]))
            info = {"epoch": epoch, "step": len(result.losses), "val_abs_rel": abs_rel, "validation": metrics}
            save_checkpoint(model, out / LAST, info)
            if abs_rel < result.best_abs_rel:
                result.best_abs_rel = abs_rel
                save_checkpoint(model, out / BEST, info)
            bar.write(f"epoch {epoch + 1}/{cfg.epochs}: validation AbsRel {abs_rel:.4f} (best {result.best_abs_rel:.4f})")
        bar.close()
    if not result.best_path.exists():  # every validation AbsRel was NaN: no valid ground truth at all
        raise SynthgenError("validation sets have no valid ground-truth pixel; no best checkpoint was chosen")
    return result
