"""Loading an official Depth Anything V2 checkpoint (the original repo's ``DepthAnythingV2`` state dict,
e.g. depth_anything_v2_metric_vkitti_vits.pth) from a local file into a ``DepthNet``.

The key mapping follows transformers' ``convert_depth_anything_to_hf.py``. For the radar network the
pretrained tensors fill the RGB part of the patch embedding and the first output channel; the radar
channel's and w's weights keep their small random initialisation.
"""

from __future__ import annotations

import pickle
import zipfile
from pathlib import Path

import torch

from synthgen.errors import SynthgenError
from synthgen.train.model import ENCODERS, HEAD_OUT_KEY, RADAR_PATCH_KEY, DepthNet

REFINENET_TO_FUSION = {1: 3, 2: 2, 3: 1, 4: 0}  # the official head fuses refinenet4 first


def _attention_names(model_keys: set[str]) -> tuple[str, str, str, str]:
    """transformers renamed DINOv2's attention layers in v5; accept either layout."""
    if "net.backbone.encoder.layer.0.attention.q_proj.weight" in model_keys:
        return "attention.q_proj", "attention.k_proj", "attention.v_proj", "attention.o_proj"
    return "attention.attention.query", "attention.attention.key", "attention.attention.value", "attention.output.dense"


def convert_official_state_dict(official: dict[str, torch.Tensor], model: DepthNet) -> dict[str, torch.Tensor]:
    """Rename (and split the fused qkv of) an official state dict into this model's key names."""
    src = dict(official)
    model_keys = set(model.state_dict())
    q, k, v, o = _attention_names(model_keys)
    hidden = ENCODERS[model.spec.encoder].hidden_size
    out: dict[str, torch.Tensor] = {}

    def take(old: str, new: str) -> None:
        if old not in src:
            raise SynthgenError(f"not a Depth Anything V2 {model.spec.encoder} checkpoint: it lacks {old!r}")
        out["net." + new] = src.pop(old)

    for name in ("cls_token", "mask_token"):
        take(f"pretrained.{name}", f"backbone.embeddings.{name}")
    take("pretrained.pos_embed", "backbone.embeddings.position_embeddings")
    for p in ("weight", "bias"):
        take(f"pretrained.patch_embed.proj.{p}", f"backbone.embeddings.patch_embeddings.projection.{p}")
        take(f"pretrained.norm.{p}", f"backbone.layernorm.{p}")
    for i in range(ENCODERS[model.spec.encoder].num_layers):
        block, layer = f"pretrained.blocks.{i}", f"backbone.encoder.layer.{i}"
        take(f"{block}.ls1.gamma", f"{layer}.layer_scale1.lambda1")
        take(f"{block}.ls2.gamma", f"{layer}.layer_scale2.lambda1")
        for p in ("weight", "bias"):
            for part in ("norm1", "norm2", "mlp.fc1", "mlp.fc2"):
                take(f"{block}.{part}.{p}", f"{layer}.{part}.{p}")
            take(f"{block}.attn.proj.{p}", f"{layer}.{o}.{p}")
            if f"{block}.attn.qkv.{p}" not in src:
                raise SynthgenError(f"not a Depth Anything V2 checkpoint: it lacks {block}.attn.qkv.{p!r}")
            qkv = src.pop(f"{block}.attn.qkv.{p}")
            if qkv.shape[0] != 3 * hidden:
                raise SynthgenError(
                    f"checkpoint's {block}.attn.qkv.{p} has shape {tuple(qkv.shape)}, "
                    f"the {model.spec.encoder} encoder needs {3 * hidden} rows: wrong encoder size?"
                )
            for j, name in enumerate((q, k, v)):
                out[f"net.{layer}.{name}.{p}"] = qkv[j * hidden : (j + 1) * hidden]
    for p in ("weight", "bias"):
        for i in range(4):
            take(f"depth_head.projects.{i}.{p}", f"neck.reassemble_stage.layers.{i}.projection.{p}")
            if i != 2:  # resize layer 2 is an identity
                take(f"depth_head.resize_layers.{i}.{p}", f"neck.reassemble_stage.layers.{i}.resize.{p}")
        for i, j in REFINENET_TO_FUSION.items():
            ref, fus = f"depth_head.scratch.refinenet{i}", f"neck.fusion_stage.layers.{j}"
            take(f"{ref}.out_conv.{p}", f"{fus}.projection.{p}")
            for unit in (1, 2):
                for conv in (1, 2):
                    take(f"{ref}.resConfUnit{unit}.conv{conv}.{p}", f"{fus}.residual_layer{unit}.convolution{conv}.{p}")
        take(f"depth_head.scratch.output_conv1.{p}", f"head.conv1.{p}")
        take(f"depth_head.scratch.output_conv2.0.{p}", f"head.conv2.{p}")
        take(f"depth_head.scratch.output_conv2.2.{p}", f"head.conv3.{p}")
    for i in range(4):
        take(f"depth_head.scratch.layer{i + 1}_rn.weight", f"neck.convs.{i}.weight")
    if src:
        extra = sorted(src)
        raise SynthgenError(
            f"checkpoint has {len(extra)} keys a Depth Anything V2 {model.spec.encoder} model lacks, e.g. {extra[:3]}"
        )
    return out


def read_state_dict(path: str | Path) -> dict[str, torch.Tensor]:
    """A state dict from a local .pth (tensors only: ``weights_only=True``, no arbitrary pickle)."""
    try:
        sd = torch.load(Path(path), map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise SynthgenError(f"weights file {path} does not exist") from None
    except (pickle.UnpicklingError, RuntimeError, zipfile.BadZipFile, EOFError, OSError) as exc:
        raise SynthgenError(f"cannot read weights {path} as a tensors-only PyTorch file: {exc}") from None
    if not isinstance(sd, dict) or not all(isinstance(v, torch.Tensor) for v in sd.values()):
        raise SynthgenError(f"{path} does not hold a plain state dict of tensors")
    return sd


def load_official_weights(model: DepthNet, path: str | Path) -> None:
    """Fill ``model`` from an official checkpoint; the radar model's new weights are kept as initialised."""
    converted = convert_official_state_dict(read_state_dict(path), model)
    target = model.state_dict()
    for key, value in converted.items():
        have = target[key]
        if key.startswith(HEAD_OUT_KEY) and model.spec.radar:
            have = have[:1]  # the depth channel; the w channel is new
        if have.shape != value.shape:
            raise SynthgenError(
                f"weights {path}: {key} has shape {tuple(value.shape)}, the {model.spec.encoder} model needs "
                f"{tuple(have.shape)}: a checkpoint of another encoder size?"
            )
        with torch.no_grad():
            have.copy_(value)
    missing = set(target) - set(converted) - {RADAR_PATCH_KEY}
    if missing:
        raise SynthgenError(f"weights {path} lack {len(missing)} tensors, e.g. {sorted(missing)[:3]}")
