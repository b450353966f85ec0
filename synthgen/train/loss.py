"""Scale-invariant log loss, the training objective of Depth Anything V2's metric fine-tuning and the paper."""

from __future__ import annotations

import torch

EPS = 1e-6


def silog_loss(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor, lambd: float = 0.5) -> torch.Tensor:
    """sqrt(mean(g^2) - lambd * mean(g)^2), g = log target - log pred over all valid pixels of the batch.

    lambd = 0.5 keeps half of the global-scale error, so metric scale is still learnt.
    """
    mask = mask.detach().bool()
    if not mask.any():  # nothing to learn from; a zero that keeps the graph lets the step go on
        return pred.sum() * 0.0
    g = torch.log(target[mask].clamp_min(EPS)) - torch.log(pred[mask].clamp_min(EPS))
    return torch.sqrt((g.pow(2).mean() - lambd * g.mean().pow(2)).clamp_min(EPS))
