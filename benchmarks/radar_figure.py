"""The radar figure of docs/radar.md: per-frame return counts and range histograms of the simulated radar
against the paper's corner heuristic over a demo dataset, beside the real sensor's counts (paper, Table 1).

Counted is what the network's radar channel would hold: simulated returns that project into the image
(``project_radar``'s rule), and the corners ``synthetic_radar`` keeps; ranges are the painted values,
planar depth along the camera axis. One draw per frame and source, seeded by the frame's index.

    synthgen render --mesh meshes/demo_site.obj --n 100 --out /tmp/radar_demo --device cpu
    python benchmarks/radar_figure.py /tmp/radar_demo --png docs/radar.png
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from synthgen import open_dataset  # noqa: E402
from synthgen.sensors.radar import DEFAULT_PRESET, T_CAM_FROM_RADAR, camera_of, load_model, simulate  # noqa: E402
from synthgen.train.radar import sample_corner_points  # noqa: E402

PAPER = {"Industrial Hall": 2.96, "Agricultural Field": 1.07, "Rhône Glacier": 2.37}  # Table 1, real radar


def painted_depths(dataset: Path, preset: str) -> tuple[list[np.ndarray], list[np.ndarray], list[float]]:
    """Per frame: the depths simulated returns and corners paint, and the frame's altitude."""
    model = load_model(preset)
    simulated, corners, altitude = [], [], []
    for i, s in enumerate(open_dataset(dataset).iter_samples()):
        height, width = s.depth.shape
        returns = simulate(s.depth, s.K, s.normal, model, None, np.random.default_rng([0, i]))
        cam = returns[:, :3].astype(np.float64) @ T_CAM_FROM_RADAR[:3, :3].T + T_CAM_FROM_RADAR[:3, 3]
        cam = cam[cam[:, 2] > 0]
        u, v = camera_of(width, height, tuple(s.K.ravel())).project(cam).T
        inside = (np.rint(u) >= 0) & (np.rint(u) < width) & (np.rint(v) >= 0) & (np.rint(v) < height)
        simulated.append(cam[inside, 2])
        corners.append(sample_corner_points(s.rgb, s.depth, np.random.default_rng([0, i]))[:, 2])
        altitude.append(s.meta["altitude_m"])
    return simulated, corners, altitude


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dataset", type=Path)
    parser.add_argument("--png", type=Path, default=REPO / "docs" / "radar.png")
    parser.add_argument("--radar", default=DEFAULT_PRESET, help="preset or YAML file")
    args = parser.parse_args()
    simulated, corners, altitude = painted_depths(args.dataset, args.radar)
    n_sim, n_cor = np.array([len(d) for d in simulated]), np.array([len(d) for d in corners])
    print(
        f"{len(n_sim)} frames; returns per frame: simulated {n_sim.mean():.2f} (0: {np.mean(n_sim == 0):.0%}, "
        f"max {n_sim.max()}), corners {n_cor.mean():.2f}; paper (real): "
        + ", ".join(f"{k} {v}" for k, v in PAPER.items())
    )

    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4), dpi=80)
    top = max(n_sim.max(), n_cor.max()) + 1
    bins = np.arange(top + 1) - 0.5
    axes[0].hist(
        [n_sim, n_cor],
        bins=bins,
        label=[f"simulated ({args.radar}), mean {n_sim.mean():.2f}", f"corners, mean {n_cor.mean():.2f}"],
        color=["C0", "C1"],
    )
    for j, (name, mean) in enumerate(PAPER.items()):
        axes[0].axvline(mean, color="k", ls=("-", "--", ":")[j], lw=1, label=f"real: {name} {mean}")
    counts = np.histogram(n_cor, bins=bins)[0].max(initial=0), np.histogram(n_sim, bins=bins)[0].max(initial=0)
    axes[0].set(xlabel="returns per frame", ylabel="frames", title="returns per frame", ylim=(0, 1.9 * max(counts)))
    axes[0].legend(fontsize=7, loc="upper left")
    sim_d, cor_d = np.concatenate(simulated), np.concatenate(corners)
    edges = np.linspace(0, max(sim_d.max(initial=1), cor_d.max(initial=1)), 30)
    axes[1].hist([sim_d, cor_d], bins=edges, label=["simulated", "corners"], color=["C0", "C1"])
    axes[1].set(xlabel="painted depth (m)", ylabel="returns", title="range of the returns")
    axes[1].legend(fontsize=7)
    axes[2].scatter(altitude, n_sim + 0.1, s=8, label="simulated", color="C0")
    axes[2].scatter(altitude, n_cor - 0.1, s=8, label="corners", color="C1")
    axes[2].set(xlabel="camera altitude (m)", ylabel="returns in the frame", title="returns against altitude")
    axes[2].legend(fontsize=7)
    fig.suptitle(f"{args.dataset.name}: {len(n_sim)} frames, one draw each", fontsize=9)
    fig.tight_layout()
    args.png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.png)
    print(f"wrote {args.png} ({args.png.stat().st_size / 1024:.0f} KB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
