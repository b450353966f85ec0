"""The standard monocular-depth metrics, per sample then averaged (as in the paper's Table 3).

Plain NumPy so evaluation results do not depend on the device or on torch's reductions.
"""

from __future__ import annotations

from typing import Any

import numpy as np

METRICS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "log10", "silog", "delta1", "delta2", "delta3")


def _as_numpy(x: Any) -> np.ndarray:
    if hasattr(x, "detach"):  # a torch tensor, without importing torch here
        x = x.detach().cpu().numpy()
    return np.asarray(x)


def sample_metrics(pred: np.ndarray, target: np.ndarray) -> dict[str, float]:
    """Metrics of one sample over its valid pixels (1-D arrays of positive depths)."""
    pred = pred.astype(np.float64)
    target = target.astype(np.float64)
    diff = pred - target
    diff_log = np.log(pred) - np.log(target)
    ratio = np.maximum(pred / target, target / pred)
    return {
        "abs_rel": float(np.mean(np.abs(diff) / target)),
        "sq_rel": float(np.mean(diff**2 / target)),
        "rmse": float(np.sqrt(np.mean(diff**2))),
        "rmse_log": float(np.sqrt(np.mean(diff_log**2))),
        "log10": float(np.mean(np.abs(np.log10(pred) - np.log10(target)))),
        "silog": float(np.sqrt(max(np.mean(diff_log**2) - 0.5 * np.mean(diff_log) ** 2, 0.0))),
        "delta1": float(np.mean(ratio < 1.25)),
        "delta2": float(np.mean(ratio < 1.25**2)),
        "delta3": float(np.mean(ratio < 1.25**3)),
    }


def per_sample_metrics(pred: Any, target: Any, mask: Any) -> list[dict[str, float]]:
    """One metrics dict per sample of a HxW or BxHxW batch; samples with no valid pixel are skipped."""
    pred, target, mask = _as_numpy(pred), _as_numpy(target), _as_numpy(mask).astype(bool)
    if not (pred.shape == target.shape == mask.shape):
        raise ValueError(f"pred {pred.shape}, target {target.shape} and mask {mask.shape} must match")
    if pred.ndim == 2:
        pred, target, mask = pred[None], target[None], mask[None]
    out = []
    for p, t, m in zip(pred, target, mask):
        m = m & np.isfinite(t) & (t > 0)
        if m.any():
            out.append(sample_metrics(np.maximum(p[m], 1e-6), t[m]))
    return out


def average(samples: list[dict[str, float]]) -> dict[str, float]:
    """Mean of per-sample metrics (NaN when there are none, so an empty set never looks perfect)."""
    return {k: float(np.mean([s[k] for s in samples])) if samples else float("nan") for k in METRICS}


def depth_metrics(pred: Any, target: Any, mask: Any) -> dict[str, float]:
    """AbsRel, delta1 (max ratio < 1.25), RMSE, SqRel, RMSE log, log10, SILog: per sample, then averaged."""
    return average(per_sample_metrics(pred, target, mask))
