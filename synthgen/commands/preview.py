"""One picture to judge a dataset by, before rendering (poses only) and after (samples too).

Rejection sampling biases where cameras end up (low, level cameras survive more often on small
meshes), and a wrong up-axis or scale shows at a glance on a map but not in a log line. So the
figure shows: a top-down map of the mesh with every camera position and heading, histograms of
altitude above ground, tilt and depth, and (for a rendered dataset) a contact sheet of random
samples: RGB with the synthetic radar disks the trainer would draw, and depth with a metre scale.
The dry run draws the same map and histograms from ``PoseSearch`` alone, the poses a render
with the same settings would use.

A sequence dataset (``kind: "sequence"``) draws every sequence's trajectory on the height map (a
polyline each, a dot per frame, the start circled), the altitude profile against time, and per sample
shown RGB | depth | flow to the next frame (Middlebury colours, masked, one ``max_flow`` per figure; a
sequence's last frame has no flow); its dry run plans the sequences as the render does
(``SequenceSource.plan``), and ``--video`` writes one sequence as RGB | depth | flow frames.

Each kind of dataset owns its figure, its dry run and the dry run's line: ``KINDS``, keyed by the kind's
spec (``synthgen.dataset.kinds``). Nothing else here branches on the kind.
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from synthgen.camera.alignment import MISREGISTERED_PX, misregistration_px, subpixel_shift_px
from synthgen.camera.model import Distortion, Intrinsics, rays_through
from synthgen.camera.pose import Pose
from synthgen.config import RenderConfig, checked, intrinsics_of
from synthgen.dataset.codec import eight_bit
from synthgen.dataset.kinds import SEQUENCE, STILLS, TWIN, DatasetKind, kind_named
from synthgen.dataset.kinds import kind_of as kind_of_manifest
from synthgen.dataset.members import classes_of
from synthgen.dataset.reader import (
    Dataset,
    Sample,
    decode_sample,
    iter_shard_members,
    iter_shard_meta,
    open_dataset,
    read_manifest,
)
from synthgen.dataset.writer import key_of
from synthgen.errors import SynthgenError
from synthgen.job.progress import Progress
from synthgen.mesh.load import Mesh, load_mesh
from synthgen.mesh.raycast import RayCaster
from synthgen.poses.logs.imu_check import imu_check_lines
from synthgen.poses.sequence import SequenceSource, past_mesh_words, replay_line
from synthgen.poses.source import configured
from synthgen.poses.stills import PoseSearch
from synthgen.poses.twin import TwinSource
from synthgen.render.session import View
from synthgen.rigid import world_pose
from synthgen.sensors.flow import VALID, flow_to_color
from synthgen.sensors.lidar import project as project_lidar
from synthgen.sensors.plugins import load_recorded
from synthgen.sensors.rig import Rejections, twin_distribution
from synthgen.train.radar import project_radar, synthetic_radar

DPI = 100
WIDTH_IN = 16.0  # the PNG is 1600 px wide
TOP_IN = 4.5  # map + histograms
ROW_IN = 2.0  # one contact-sheet row
SAMPLES_PER_ROW = 4  # two panels each: RGB + radar, depth (three with a LiDAR scan: + from above)
MAP_CELLS = 200  # ray-cast heights per side of the terrain map
MAX_ARROWS = 200  # headings drawn; more would hide the map
DEPTH_GRID = (16, 12)  # dry run: rays per pose for the depth histogram (columns, rows)
RADAR_RGB = (255, 40, 40)
Terrain = tuple[np.ndarray, tuple[float, float, float, float]]  # heights (rows = +y up), world extent x0 x1 y0 y1


@dataclass(frozen=True)
class PoseRow:
    """What the map and histograms need of one camera, from a rendered sample or a sampled pose."""

    T_world_from_cam: np.ndarray
    altitude_m: float
    tilt_x_deg: float
    tilt_y_deg: float
    off_nadir_deg: float

    @classmethod
    def from_meta(cls, meta: dict[str, Any]) -> PoseRow:
        return cls(
            np.asarray(meta["T_world_from_cam"], dtype=np.float64),
            meta["altitude_m"],
            meta["tilt_x_deg"],
            meta["tilt_y_deg"],
            meta["off_nadir_deg"],
        )

    @classmethod
    def from_pose(cls, pose: Pose, offset: np.ndarray) -> PoseRow:
        """A sampled pose is in the mesh's local frame; the map, like the samples' JSON, is in the world."""
        T = world_pose(pose.T_local_from_cam, offset)
        return cls(T, pose.altitude_m, pose.tilt_x_deg, pose.tilt_y_deg, pose.off_nadir_deg)


@dataclass(frozen=True)
class Overview:
    """Everything above the contact sheet."""

    title: str
    poses: list[PoseRow]
    depths_m: np.ndarray  # depth values for the histogram
    depth_label: str
    altitude_range: tuple[float, float]
    tilt: float
    terrain: Terrain | None  # heights (rows = +y up), extent
    map_note: str = ""


def terrain_map(mesh: Mesh, caster: RayCaster, cells: int = MAP_CELLS) -> Terrain:
    """World height of the uppermost surface on a cells x cells grid over the mesh's x/y bounds (NaN = none),
    and the grid's world extent (the caster works in the mesh's local frame: world = local + offset)."""
    (x0, y0), (x1, y1) = mesh.bounds[:, :2]
    xs = np.linspace(x0, x1, cells)
    ys = np.linspace(y1, y0, cells)  # image rows run from +y down to -y
    X, Y = np.meshgrid(xs, ys)
    heights = caster.surface_height(np.column_stack([X.ravel(), Y.ravel()])).reshape(cells, cells)
    ox, oy, oz = (float(v) for v in mesh.offset)
    return heights + oz, (float(x0) + ox, float(x1) + ox, float(y0) + oy, float(y1) + oy)


def heading_xy(T_world_from_cam: np.ndarray) -> np.ndarray:
    """Where the top of the image points, on the map: the camera's -y axis, projected and normalised."""
    up = -T_world_from_cam[:2, 1]
    return up / max(float(np.linalg.norm(up)), 1e-12)


def radar_overlay(sample: Sample, rng: np.random.Generator) -> tuple[np.ndarray, list[tuple[float, float, float]]]:
    """RGB with radar disks painted in as the trainer paints them, and each disk's (u, v, depth): the
    sample's stored returns (``--radar``) where it has them, else the paper's corners drawn afresh."""
    if sample.radar is not None:
        lens = sample.meta["distortion"]
        radar = project_radar(
            [sample.radar],
            sample.K,
            np.asarray(sample.meta["radar"]["T_cam_from_radar"]),
            sample.depth.shape[0],
            sample.depth.shape[1],
            num_frames=1,
            distortion=Distortion(lens["model"], tuple(lens["coeffs"])),
        )
    else:
        radar = synthetic_radar(sample.rgb, sample.depth, rng)
    rgb = sample.rgb.copy()
    rgb[radar > 0] = RADAR_RGB
    _, labels, _, centroids = cv2.connectedComponentsWithStats((radar > 0).astype(np.uint8))
    disks = [(float(u), float(v), float(radar[labels == i].max())) for i, (u, v) in enumerate(centroids) if i > 0]
    return rgb, disks


LABEL_ALPHA = 0.55  # how much of a labelled pixel's colour is its class's (over the image's grey)
LEGEND_MAX = 16  # classes named in a figure's legend (the most a row or two holds)


def label_overlay(rgb: np.ndarray, codes: np.ndarray | None) -> np.ndarray:
    """RGB with each labelled pixel's class colour blended into its grey (``synthgen.sensors.labels.class_colour``):
    the classes read at a glance over any texture, the image's detail still under them. ``codes``: a sample's
    segmentation (``Sample.segmentation``), or None."""
    if codes is None:
        return rgb
    from synthgen.sensors.labels import class_colour

    held = np.unique(codes)
    lut = np.zeros((int(held.max()) + 1, 3), dtype=np.float32)
    for code in held[held > 0]:
        lut[code] = class_colour(int(code))
    colour = lut[codes]
    grey = rgb.astype(np.float32) @ np.array([0.299, 0.587, 0.114], dtype=np.float32)
    blend = grey[..., None] * (1 - LABEL_ALPHA) + colour * LABEL_ALPHA
    return np.where((codes > 0)[..., None], np.rint(blend), rgb).astype(np.uint8)


def class_legend(fig: Figure, samples: list[Sample], classes: dict[str, str] | None) -> None:
    """A legend of the classes the samples' segmentations hold, named by the dataset's class table."""
    if not classes:
        return
    from matplotlib.patches import Patch

    from synthgen.sensors.labels import class_colour

    seg = [s.segmentation for s in samples]
    held = sorted({int(c) for v in seg if v is not None for c in np.unique(v) if c > 0})

    def rgb(c: int) -> tuple[float, float, float]:
        r, g, b = class_colour(c)
        return r / 255, g / 255, b / 255

    handles = [Patch(color=rgb(c), label=f"{c} {classes.get(str(c), '?')}") for c in held[:LEGEND_MAX]]
    if handles:
        fig.legend(
            handles=handles,
            loc="upper right",
            bbox_to_anchor=(0.998, 0.999),
            fontsize=6,
            ncol=min(8, len(handles)),
            frameon=False,
        )


def lidar_overlay(sample: Sample) -> np.ndarray:
    """The sample's stored LiDAR points (``--lidar``) in its image: M x 3 ``u v depth`` of those in view,
    through the sample's lens (``synthgen.sensors.lidar.project``); empty where the sample has no scan."""
    if sample.lidar is None or "lidar" not in sample.meta:
        return np.zeros((0, 3))
    lens = sample.meta["distortion"]
    height, width = sample.depth.shape
    K = sample.K
    camera = Intrinsics(
        width, height, K[0, 0], K[1, 1], K[0, 2], K[1, 2], distortion=Distortion(lens["model"], tuple(lens["coeffs"]))
    )
    uvz = project_lidar(sample.lidar, camera, np.asarray(sample.meta["lidar"]["T_cam_from_lidar"]))
    return uvz[np.isfinite(uvz[:, 0])]


def draw_lidar_over(ax: Any, sample: Sample, lo: float, hi: float) -> str:
    """Paint the sample's scan over its RGB panel ``ax``, coloured by depth on the depth panel's scale
    (``lo``..``hi`` m); returns the title's note ("; lidar: N of M points in view"), "" without a scan."""
    if sample.lidar is None:
        return ""
    uvz = lidar_overlay(sample)
    ax.scatter(uvz[:, 0], uvz[:, 1], c=uvz[:, 2], s=0.5, cmap="viridis", vmin=lo, vmax=hi, linewidths=0)
    return f"; lidar: {len(uvz)} of {len(sample.lidar)} points in view"


def lidar_from_above(sample: Sample) -> np.ndarray:
    """The sample's whole stored scan in world axes, N x 3 ``x y z`` in metres (``T_world_from_cam @
    T_cam_from_lidar`` on the LiDAR-frame points), for the bird's-eye panel; empty without a scan.
    A sequence's points are in the LiDAR frame at their own time: this places them all by the frame's
    pose (the sweep's motion, a few cm at drone speeds, is not undone)."""
    if sample.lidar is None or "lidar" not in sample.meta:
        return np.zeros((0, 3))
    T_world_from_lidar = sample.T_world_from_cam @ np.asarray(sample.meta["lidar"]["T_cam_from_lidar"])
    return sample.lidar[:, :3].astype(np.float64) @ T_world_from_lidar[:3, :3].T + T_world_from_lidar[:3, 3]


def _draw_lidar_top(fig: Figure, ax: Any, sample: Sample) -> None:
    """The whole scan seen from above (world x right, y up), coloured by world height, the sensor a cross."""
    xyz = lidar_from_above(sample)
    im = ax.scatter(xyz[:, 0], xyz[:, 1], c=xyz[:, 2], s=0.3, cmap="terrain", linewidths=0, rasterized=True)
    bar = fig.colorbar(im, ax=ax, fraction=0.05, pad=0.02)
    bar.set_label("height m", fontsize=6)
    bar.ax.tick_params(labelsize=5)
    origin = (sample.T_world_from_cam @ np.asarray(sample.meta["lidar"]["T_cam_from_lidar"]))[:3, 3]
    ax.plot([origin[0]], [origin[1]], "k+", ms=6)
    ax.set_aspect("equal", adjustable="box")
    ax.tick_params(labelsize=5)
    ax.set_title(f"from above (world x/y m)\n{len(xyz)} points", fontsize=6)


def _box(fig: Figure, ax: Any) -> tuple[int, int, int, int]:
    """An axes' pixel box in the saved PNG: (left, top, right, bottom), rows counted from the top."""
    b = ax.get_window_extent()
    height = fig.bbox.height
    return (round(b.x0), round(height - b.y1), round(b.x1), round(height - b.y0))


def _save(fig: Figure, png: str | Path, panels: dict[str, Any]) -> dict[str, tuple[int, int, int, int]]:
    """Write the figure; returns each panel's pixel box in the PNG."""
    fig.canvas.draw()
    boxes = {name: _box(fig, ax) for name, ax in panels.items()}
    try:
        fig.savefig(png, dpi=DPI, format="png")
    except OSError as exc:
        raise SynthgenError(f"cannot write {png}: {exc.strerror or exc}") from None
    return boxes


def figure_size_px(num_samples: int) -> tuple[int, int]:
    rows = -(-num_samples // SAMPLES_PER_ROW)
    return round(WIDTH_IN * DPI), round((TOP_IN + rows * ROW_IN) * DPI)


def _draw_map(fig: Figure, ax: Any, ov: Overview) -> None:
    if ov.terrain is not None:
        heights, extent = ov.terrain
        im = ax.imshow(heights, extent=extent, cmap="gist_earth", interpolation="bilinear")
        fig.colorbar(im, ax=ax, fraction=0.04, pad=0.02, label="ground height [m]")
    pos = np.array([p.T_world_from_cam[:3, 3] for p in ov.poses])
    many = len(pos) > MAX_ARROWS
    ax.scatter(
        pos[:, 0],
        pos[:, 1],
        s=2 if many else 8,
        c="red",
        alpha=0.4 if many else 1.0,
        edgecolors="none" if many else "white",
        linewidths=0.3,
        zorder=3,
    )
    pick = np.linspace(0, len(pos) - 1, min(len(pos), MAX_ARROWS)).round().astype(int)
    head = np.array([heading_xy(ov.poses[i].T_world_from_cam) for i in pick])
    ax.quiver(
        pos[pick, 0], pos[pick, 1], head[:, 0], head[:, 1], color="red", zorder=3, angles="xy", scale=25, width=0.003
    )
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    arrows = f"{len(pick)} arrows" if many else "arrows"
    ax.set_title(f"{len(ov.poses)} cameras, {arrows}: top of image{ov.map_note}", fontsize=9)


def _draw_histograms(axes: list[Any], ov: Overview) -> None:
    alt = np.array([p.altitude_m for p in ov.poses])
    lo, hi = ov.altitude_range
    ax = axes[0]
    ax.hist(alt, bins=np.linspace(0.0, hi * 1.05, 26), color="tab:blue")
    for x in (lo, hi):
        ax.axvline(x, color="k", ls="--", lw=0.8)
    ax.set_title(f"altitude above ground: mean {alt.mean():.1f} m\n(sampled uniform {lo:g}..{hi:g})", fontsize=9)
    ax.set_xlabel("m")

    ax = axes[1]
    bins = np.linspace(-ov.tilt * 1.6 - 1, ov.tilt * 1.6 + 1, 33)
    ax.hist([p.off_nadir_deg for p in ov.poses], bins=bins, color="tab:gray", alpha=0.6, label="off-nadir")
    ax.hist([p.tilt_x_deg for p in ov.poses], bins=bins, histtype="step", color="tab:orange", label="tilt x")
    ax.hist([p.tilt_y_deg for p in ov.poses], bins=bins, histtype="step", color="tab:green", label="tilt y")
    ax.axvline(-ov.tilt, color="k", ls="--", lw=0.8)
    ax.axvline(ov.tilt, color="k", ls="--", lw=0.8)
    ax.legend(fontsize=7)
    ax.set_title(f"tilt (sampled uniform +-{ov.tilt:g})", fontsize=9)
    ax.set_xlabel("deg")

    ax = axes[2]
    d = ov.depths_m[np.isfinite(ov.depths_m)]
    ax.hist(d, bins=40, color="tab:purple")
    ax.set_title(f"depth, {ov.depth_label}\nmedian {np.median(d):.1f} m, max {d.max():.1f} m", fontsize=9)
    ax.set_xlabel("m")


def _draw_sample(fig: Figure, ax_rgb: Any, ax_depth: Any, sample: Sample, rng: np.random.Generator) -> None:
    rgb, disks = radar_overlay(sample, rng)
    ax_rgb.imshow(label_overlay(rgb, sample.segmentation), interpolation="antialiased")
    for u, v, d in disks:
        ax_rgb.scatter([u], [v], s=60, facecolors="none", edgecolors=np.array(RADAR_RGB) / 255, linewidths=1.0)
        ax_rgb.annotate(
            f"{d:.1f} m",
            (u, v),
            xytext=(4, 4),
            textcoords="offset points",
            fontsize=6,
            color="white",
            bbox={"boxstyle": "round,pad=0.1", "fc": "black", "alpha": 0.5, "lw": 0},
        )
    lidar = draw_lidar_over(ax_rgb, sample, float(sample.depth.min()), float(sample.depth.max()))
    meta = sample.meta
    ax_rgb.set_title(
        f"{sample.key}\nalt {meta['altitude_m']:.1f} m, off-nadir {meta['off_nadir_deg']:.0f} deg", fontsize=7
    )  # two lines: one is wider than the panel
    radar = f"; radar: {len(disks)} of {len(sample.radar)} returns in view" if sample.radar is not None else ""
    im = ax_depth.imshow(sample.depth, cmap="viridis", interpolation="antialiased")
    fig.colorbar(im, ax=ax_depth, fraction=0.05, pad=0.02).set_label("m", fontsize=7)
    blur = f", blur {meta['blur_ratio']:.1f}x" if meta.get("blur_ratio") is not None else ""  # texel / pixel GSD
    # Members of sensors declared outside the package (--sensor): named, with their shape.
    added = "".join(
        f"; {name} {'x'.join(map(str, np.shape(value)))}"
        for name, value in sample.extra.items()
        if not RIG_MEMBER.fullmatch(name)  # a rig's other cameras have a panel of their own
    )
    ax_depth.set_title(
        f"depth {sample.depth.min():.1f}..{sample.depth.max():.1f} m{blur}{radar}{lidar}{added}", fontsize=7
    )
    for ax in (ax_rgb, ax_depth):
        ax.set_xticks([])
        ax.set_yticks([])


RIG_MEMBER = re.compile(r"(cam\d+|stereo)\..+")  # a rig's other cameras and its stereo pair


def rig_strip(sample: Sample) -> tuple[np.ndarray, list[tuple[float, str]]] | None:
    """A rig's other cameras' images side by side, each scaled to cam0's height (None without a rig), and
    where each one's name goes (x of its centre, name)."""
    views = [v for name, v in sample.cameras.items() if name != "cam0"]
    if not views:
        return None
    height = sample.rgb.shape[0]
    tiles, names, x = [], [], 0.0
    for view in views:
        h, w = view.rgb.shape[:2]
        width = max(1, round(w * height / h))
        tiles += [
            cv2.resize(view.rgb, (width, height), interpolation=cv2.INTER_AREA),
            np.zeros((height, 2, 3), np.uint8),
        ]
        names.append((x + width / 2, view.name))
        x += width + 2
    return np.concatenate(tiles[:-1], axis=1), names


def _draw_rig(ax: Any, sample: Sample) -> None:
    strip = rig_strip(sample)
    assert strip is not None
    image, names = strip
    ax.imshow(image, interpolation="antialiased")
    for x, name in names:
        ax.text(x, 2, name, fontsize=6, color="white", ha="center", va="top",
                bbox={"boxstyle": "round,pad=0.1", "fc": "black", "alpha": 0.5, "lw": 0})  # fmt: skip
    ax.set_title("the rig's other cameras", fontsize=7)
    ax.set_xticks([])
    ax.set_yticks([])


def draw(
    png: str | Path, ov: Overview, samples: list[Sample], seed: int = 0, classes: dict[str, str] | None = None
) -> dict[str, tuple[int, int, int, int]]:
    """Write the figure; returns each panel's pixel box in the PNG (left, top, right, bottom). ``classes``: a
    labelled dataset's class table, for the labels' legend."""
    fig, panels = build(ov, samples, seed)
    class_legend(fig, samples, classes)
    return _save(fig, png, panels)


def build(ov: Overview, samples: list[Sample], seed: int = 0) -> tuple[Figure, dict[str, Any]]:
    """The figure and its panels' axes by name (``map``, ``<key>.rgb``, ``<key>.depth``, and
    ``<key>.lidar`` for a sample with a scan), not yet saved."""
    width, height = figure_size_px(len(samples))
    fig = Figure(figsize=(width / DPI, height / DPI), dpi=DPI)
    FigureCanvasAgg(fig)
    h_in = height / DPI
    top_frac = TOP_IN / h_in
    top = fig.add_gridspec(
        1,
        4,
        width_ratios=[1.5, 1, 1, 1],
        left=0.045,
        right=0.985,
        wspace=0.4,
        bottom=1 - top_frac + 0.55 / h_in,
        top=1 - 0.8 / h_in,
    )
    fig.suptitle(ov.title, fontsize=11, y=1 - 0.1 / h_in, va="top")
    ax_map = fig.add_subplot(top[0])
    _draw_map(fig, ax_map, ov)
    ax_hist = [fig.add_subplot(top[i]) for i in (1, 2, 3)]
    _draw_histograms(ax_hist, ov)
    panels = {"map": ax_map, "altitude": ax_hist[0], "tilt": ax_hist[1], "depth": ax_hist[2]}
    if samples:
        rows = -(-len(samples) // SAMPLES_PER_ROW)
        lidar = any(s.lidar is not None for s in samples)
        rig = any(len(s.cameras) > 1 for s in samples)
        per = 2 + lidar + rig  # + the scan from above, + a rig's other cameras
        sheet = fig.add_gridspec(
            rows,
            per * SAMPLES_PER_ROW,
            left=0.01,
            right=0.965,  # the last colour bar's label inside the figure
            bottom=0.01,
            top=1 - top_frac - 0.05 / h_in,
            wspace=0.3 if per == 2 else 0.5,  # room for each depth's colour bar before the next sample
            hspace=0.3,
        )
        for i, sample in enumerate(samples):
            r, c = divmod(i, SAMPLES_PER_ROW)
            ax_rgb, ax_depth = fig.add_subplot(sheet[r, per * c]), fig.add_subplot(sheet[r, per * c + 1])
            _draw_sample(fig, ax_rgb, ax_depth, sample, np.random.default_rng([seed, int(sample.meta["index"])]))
            panels[f"{sample.key}.rgb"], panels[f"{sample.key}.depth"] = ax_rgb, ax_depth
            if sample.lidar is not None and "lidar" in sample.meta:
                ax_top = fig.add_subplot(sheet[r, per * c + 2])
                _draw_lidar_top(fig, ax_top, sample)
                panels[f"{sample.key}.lidar"] = ax_top
            if rig and len(sample.cameras) > 1:
                ax_rig = fig.add_subplot(sheet[r, per * c + 2 + lidar])
                _draw_rig(ax_rig, sample)
                panels[f"{sample.key}.cameras"] = ax_rig
    return fig, panels


def _load_map_mesh(path: str | Path, up_axis: str, sha256: str | None) -> tuple[Mesh | None, str]:
    """The mesh for the map background; a missing or different file only costs the background."""
    try:
        mesh = load_mesh(path, up_axis)
    except SynthgenError:
        return None, f"\n(no map: cannot load mesh {path}; pass --mesh)"
    if sha256 is not None and mesh.sha256 != sha256:
        return None, f"\n(no map: {path} is not the mesh this dataset was rendered from)"
    return mesh, ""


def _pick_samples(shards: Iterable[Path], keys: set[str]) -> list[Sample]:
    """Decode only the chosen samples, reading only the shards that hold them."""
    return [
        decode_sample(key, members, where=f"{shard.name}: ")
        for shard in sorted(set(shards))
        for key, members in iter_shard_members(shard)
        if key in keys
    ]


def shown(sample: Sample) -> Sample:
    """The sample as the figure draws it: a 16-bit photo as 8 bits (``codec.eight_bit``)."""
    return sample if sample.photo is None else dataclasses.replace(sample, photo=eight_bit(sample.photo))


def twin_overlay(photo: np.ndarray, render: np.ndarray) -> np.ndarray:
    """Photo in red, render in green and blue: where they line up the image is grey, a shift shows as
    colour fringes along every edge."""
    grey = [cv2.cvtColor(np.ascontiguousarray(x), cv2.COLOR_RGB2GRAY) for x in (photo, render)]
    return np.stack([grey[0], grey[1], grey[1]], axis=-1)


NAMED_SHOTS = 6  # misregistered shots the alignment panel names (by index, as the map labels them)


def shift_label(alignment: dict[str, Any]) -> str:
    """[dx, dy] of a shot's sub-pixel shift (the render's content right and down of the photo's)."""
    dx, dy = subpixel_shift_px(alignment)
    return f"[{dx:+.2f}, {dy:+.2f}]"


def alignment_title(metas: list[dict[str, Any]]) -> str:
    """The job's median sub-pixel shift and its misregistered shots by index, as the job's summary gives them."""
    stats = twin_distribution(metas)
    a = stats["alignment"]
    if a["subpixel_shift_median_px"] is None:
        return "no photo aligned"
    dx, dy = a["subpixel_shift_median_px"]
    off = a["misregistered"]
    named = ", ".join(map(str, off[:NAMED_SHOTS])) + (f" +{len(off) - NAMED_SHOTS}" if len(off) > NAMED_SHOTS else "")
    title = f"median shift [{dx:+.2f}, {dy:+.2f}] px\n{MISREGISTERED_PX:g}+ px off: {len(off)}" + (
        f" ({named})" if off else ""
    )
    refined = stats.get("refinement")  # --refine-poses: the registration before and after, medians
    if refined is not None:
        shift = refined["shift_median_px"]
        flagged = f", {len(refined['flagged'])} flagged" if refined["flagged"] else ""
        title += f"\nrefined: {shift['before']:.2f} -> {shift['after']:.2f} px{flagged}"
    return title


def draw_twin(
    png: str | Path,
    title: str,
    metas: list[dict[str, Any]],
    samples: list[Sample],
    terrain: Terrain | None,
    classes: dict[str, str] | None = None,
) -> dict[str, tuple[int, int, int, int]]:
    """A twin dataset's figure: the shots on the map, depth coverage and alignment, then one row per
    shot shown: photo | render (its labels blended in, where it has them) | depth | overlay."""
    width, height = round(WIDTH_IN * DPI), round((TOP_IN + len(samples) * ROW_IN * 1.3) * DPI)
    fig = Figure(figsize=(width / DPI, height / DPI), dpi=DPI)
    FigureCanvasAgg(fig)
    h_in = height / DPI
    top_frac = TOP_IN / h_in
    top = fig.add_gridspec(
        1,
        3,
        width_ratios=[1.5, 1, 1],
        left=0.045,
        right=0.985,
        wspace=0.35,
        bottom=1 - top_frac + 0.55 / h_in,
        top=1 - 0.8 / h_in,
    )
    fig.suptitle(title, fontsize=11, y=1 - 0.1 / h_in, va="top")
    panels: dict[str, Any] = {"map": fig.add_subplot(top[0])}
    ax = panels["map"]
    if terrain is not None:
        im = ax.imshow(terrain[0], extent=terrain[1], cmap="gist_earth", interpolation="bilinear")
        fig.colorbar(im, ax=ax, fraction=0.04, pad=0.02, label="ground height [m]")
    pos = np.array([np.asarray(m["T_world_from_cam"])[:3, 3] for m in metas])
    shifted = np.array(
        [m["alignment"] is not None and misregistration_px(m["alignment"]) >= MISREGISTERED_PX for m in metas]
    )
    ax.scatter(
        pos[~shifted, 0], pos[~shifted, 1], s=10, c="red", edgecolors="white", linewidths=0.3, zorder=3, label="shot"
    )
    if shifted.any():
        ax.scatter(
            pos[shifted, 0],
            pos[shifted, 1],
            s=30,
            marker="x",
            c="yellow",
            zorder=4,
            label=f"{MISREGISTERED_PX:g}+ px off its photo",
        )
        for m, (x, y) in zip((m for m, off in zip(metas, shifted) if off), pos[shifted, :2]):
            ax.annotate(
                str(m["index"]), (x, y), xytext=(3, 3), textcoords="offset points", fontsize=7, color="yellow", zorder=5
            )
    ax.legend(fontsize=7)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{len(metas)} shots", fontsize=9)
    panels["valid"] = ax = fig.add_subplot(top[1])
    ax.hist([100 * m["valid_fraction"] for m in metas], bins=np.linspace(0, 100, 21).tolist(), color="tab:purple")
    ax.set_title("pixels with depth per shot", fontsize=9)
    ax.set_xlabel("%")
    panels["alignment"] = ax = fig.add_subplot(top[2])
    ncc = [m["alignment"]["ncc"] for m in metas if m["alignment"] is not None]
    if not ncc:  # a dry run, or no photo found
        ax.text(0.5, 0.5, "no photo beside a render yet", ha="center", va="center", transform=ax.transAxes)
        ax.set_axis_off()
    ax.hist(ncc, bins=np.linspace(-0.2, 1.0, 25).tolist(), color="tab:green")
    ax.set_title(f"photo/render gradient NCC ({len(ncc)} photos)\n{alignment_title(metas)}", fontsize=9)
    if samples:
        sheet = fig.add_gridspec(
            len(samples),
            4,
            left=0.01,
            right=0.975,
            bottom=0.01,
            top=1 - top_frac - 0.05 / h_in,
            wspace=0.15,
            hspace=0.3,
        )
        for r, s in enumerate(samples):
            a = s.meta["alignment"]
            valid = s.depth[s.depth > 0]
            images = {
                "photo": (s.photo, f"{s.key} photo {s.meta['photo']}" if s.photo is not None else "no photo found"),
                "render": (
                    label_overlay(s.rgb, s.segmentation),
                    "render" + (", labels" if s.segmentation is not None else ""),
                ),
                "depth": (
                    np.where(s.depth > 0, s.depth, np.nan),
                    f"depth {valid.min():.1f}..{valid.max():.1f} m, {100 * s.meta['valid_fraction']:.0f}% valid"
                    if valid.size
                    else "no depth: the shot sees no mesh",
                ),
                "overlay": (
                    twin_overlay(s.photo, s.rgb) if s.photo is not None else None,
                    f"photo red, render cyan: NCC {a['ncc']:.2f}, shift {shift_label(a)} px" if a is not None else "",
                ),
            }
            for c, (name, (image, label)) in enumerate(images.items()):
                ax = panels[f"{s.key}.{name}"] = fig.add_subplot(sheet[r, c])
                if image is not None:
                    im = ax.imshow(image, cmap="viridis" if name == "depth" else None, interpolation="antialiased")
                    if name == "depth":
                        fig.colorbar(im, ax=ax, fraction=0.05, pad=0.02).set_label("m", fontsize=7)
                ax.set_title(label, fontsize=7)
                ax.set_xticks([])
                ax.set_yticks([])
    class_legend(fig, samples, classes)
    return _save(fig, png, panels)


@dataclass(frozen=True)
class Picked:
    """What every kind's figure draws from: the dataset, every sample's JSON, the samples shown, the map."""

    root: Path
    ds: Dataset
    metas: list[dict[str, Any]]
    samples: list[Sample]
    terrain: Terrain | None
    note: str  # why the map has no terrain, or ""
    seed: int


def preview_dataset(
    root: str | Path, png: str | Path, n: int = 8, seed: int = 0, mesh: str | Path | None = None
) -> dict[str, Any]:
    """Draw a rendered dataset: ``n`` random samples, every pose, and the figure its kind draws."""
    if n < 1:
        raise SynthgenError(f"--n must be at least 1 sample to show, got {n}")
    load_recorded(read_manifest(root))  # the channels of the job's own sensors (--sensor), if any
    ds = open_dataset(root)
    m = ds.manifest
    located = [(shard, meta) for shard in ds.shard_paths for meta in iter_shard_meta(shard)]
    if not located:
        raise SynthgenError(f"{root} holds no samples to preview")
    metas = [meta for _, meta in located]
    rng = np.random.default_rng(seed)
    chosen = sorted(rng.choice(len(metas), size=min(n, len(metas)), replace=False).tolist())
    samples = _pick_samples([located[i][0] for i in chosen], {key_of(int(metas[i]["index"])) for i in chosen})
    map_mesh, note = _load_map_mesh(
        mesh if mesh is not None else m["mesh"]["path"], m["mesh"]["up_axis"], m["mesh"]["sha256"]
    )
    terrain = terrain_map(map_mesh, RayCaster(map_mesh.vertices, map_mesh.faces)) if map_mesh is not None else None
    picked = Picked(Path(root), ds, metas, samples, terrain, note, seed)
    panels = kind_of(kind_of_manifest(m)).preview(png, picked)
    return {"png": str(png), "num_samples": len(metas), "shown": [s.key for s in samples], "panels": panels}


def preview_stills(png: str | Path, p: Picked) -> dict[str, tuple[int, int, int, int]]:
    """A stills dataset's figure: map, histograms of altitude, tilt and depth, and the contact sheet."""
    m, ds = p.ds.manifest, p.ds
    cfg, stats = m["config"], m["stats"]
    ov = Overview(
        title=(
            f"{p.root.name}: {len(p.metas)} samples {ds.width}x{ds.height}, seed {m['seed']}, "
            f"acceptance {100 * stats['acceptance_rate']:.1f}% of {stats['candidates']} candidates"
        ),
        poses=[PoseRow.from_meta(meta) for meta in p.metas],
        depths_m=np.concatenate([s.depth.ravel() for s in p.samples]),
        depth_label=f"all pixels of the {len(p.samples)} samples shown",
        altitude_range=(float(cfg["altitude"][0]), float(cfg["altitude"][1])),
        tilt=float(cfg["tilt"]),
        terrain=p.terrain,
        map_note=p.note,
    )
    return draw(png, ov, p.samples, p.seed, classes_of(m))


def preview_twin(png: str | Path, p: Picked) -> dict[str, tuple[int, int, int, int]]:
    """A twin dataset's figure (``draw_twin``)."""
    m, ds = p.ds.manifest, p.ds
    title = f"{p.root.name}: {len(p.metas)} shots of {m['poses']['path']} at {ds.width}x{ds.height}{p.note}"
    classes = classes_of(m)
    return draw_twin(png, title, p.metas, [shown(s) for s in p.samples], p.terrain, classes)


@dataclass(frozen=True)
class DryRun:
    poses: list[Pose]
    rejections: list[Rejections]
    seconds: float
    search: PoseSearch | None = dataclasses.field(default=None, repr=False)

    @property
    def candidates(self) -> int:
        return len(self.poses) + sum(sum(r.as_dict().values()) for r in self.rejections)


def sample_poses(config: RenderConfig) -> tuple[DryRun, Mesh, RayCaster]:
    """The poses ``render(config)`` would use, without rendering (bar the rare post-render rejection)."""
    t0 = time.monotonic()
    config = checked(config)
    mesh = load_mesh(config.mesh, config.up_axis)
    search = PoseSearch.for_mesh(config, mesh)  # as render builds it, so the poses are the same
    rejections = [search.new_rejections() for _ in range(config.n)]
    poses = [search.find(i, 0, rejections[i]) for i in range(config.n)]
    return DryRun(poses, rejections, time.monotonic() - t0, search), mesh, search.caster


def grid_depths(
    caster: RayCaster, intr: Intrinsics, poses: Sequence[View], grid: tuple[int, int] = DEPTH_GRID
) -> np.ndarray:
    """Planar depth on a coarse pixel grid of every pose, by ray cast: the dry run's depth histogram."""
    us, vs = np.meshgrid(np.linspace(0, intr.width - 1, grid[0]), np.linspace(0, intr.height - 1, grid[1]))
    rays_cam = rays_through(intr, us.ravel(), vs.ravel())  # z = 1: planar depth = distance / |ray|
    R = np.stack([p.T_local_from_cam[:3, :3] for p in poses])
    rays = np.einsum("pij,rj->pri", R, rays_cam).reshape(-1, 3)
    scale = np.linalg.norm(rays, axis=1)
    origins = np.repeat(np.stack([p.T_local_from_cam[:3, 3] for p in poses]), len(rays_cam), axis=0)
    loc, idx = caster.first_hits(origins, rays / scale[:, None])
    depth = np.full(len(rays), np.nan)
    depth[idx] = np.linalg.norm(loc - origins[idx], axis=1) / scale[idx]
    return depth


def dry_run(config: RenderConfig, png: str | Path) -> dict[str, Any]:
    """``render --dry-run``: the dry run of the job's kind (``KINDS``): its poses as a render would make
    them, drawn, and nothing rendered."""
    return kind_of(config.kind).dry_run(config, png)


def dry_run_stills(config: RenderConfig, png: str | Path) -> dict[str, Any]:
    """Sample every pose as a render would, draw map and histograms, no rendering."""
    try:
        run, mesh, caster = sample_poses(config)
    except SynthgenError as exc:  # with --max-blur: still draw which altitudes the mesh can serve
        if config.search.max_blur is None or "no usable camera pose" not in str(exc):
            raise
        from synthgen.commands.blur_curve import dry_run_blur, served_line

        resolved = checked(config)
        mesh = load_mesh(resolved.mesh, resolved.up_axis)
        blur = dry_run_blur(resolved, mesh, PoseSearch.for_mesh(resolved, mesh), png)
        raise SynthgenError(f"{exc}; {served_line(blur['served'][-1])}, drawn to {blur['png']}") from None
    rejected = {k: sum(r.as_dict()[k] for r in run.rejections) for k in run.rejections[0].as_dict()}
    config = config.resolved()
    intr = intrinsics_of(config)
    result: dict[str, Any] = {
        "png": str(png),
        "kind": STILLS.name,
        "num_samples": len(run.poses),
        "candidates": run.candidates,
        "acceptance_rate": len(run.poses) / run.candidates,
        "rejected": rejected,
        "seconds": run.seconds,
    }
    ov = Overview(
        title=(
            f"dry run of {Path(config.mesh).name}: {config.n} poses {intr.width}x{intr.height}, seed {config.seed}, "
            f"acceptance {100 * result['acceptance_rate']:.1f}% of {run.candidates} candidates (no rendering)"
        ),
        poses=[PoseRow.from_pose(p, mesh.offset) for p in run.poses],
        depths_m=grid_depths(caster, intr, run.poses),
        depth_label=f"ray cast, {DEPTH_GRID[0]}x{DEPTH_GRID[1]} px grid per pose",
        altitude_range=config.search.altitude,
        tilt=config.search.tilt,
        terrain=terrain_map(mesh, caster),
    )
    result["panels"] = draw(png, ov, [])
    if config.output.texture_gsd or config.search.max_blur is not None:  # the blur ratio against altitude, beside it
        from synthgen.commands.blur_curve import dry_run_blur

        assert run.search is not None
        result["blur"] = dry_run_blur(config, mesh, run.search, png)
    return result


def dry_run_flight(config: RenderConfig, png: str | Path) -> dict[str, Any]:
    """``render --poses SOURCE --dry-run``: the shots on the map and how much of each view the mesh fills
    (a ray-cast grid per shot), after the source's fit to the mesh is printed; no rendering."""
    t0 = time.monotonic()
    mesh = load_mesh(config.mesh, config.up_axis)
    config = checked(configured(config, mesh))
    source = TwinSource(config, mesh)
    metas = []
    for i in range(config.n):
        pose = source.first(i)
        T = world_pose(pose.T_local_from_cam, mesh.offset)
        hits = np.isfinite(grid_depths(source.caster, pose.intrinsics, [pose]))
        metas.append({"T_world_from_cam": T.tolist(), "valid_fraction": float(hits.mean()), "alignment": None})
    title = (
        f"dry run of {config.twin.poses}: {config.n} shots at {config.camera.width}x{config.camera.height} over "
        f"{Path(config.mesh).name} (no rendering: mesh coverage by a {DEPTH_GRID[0]}x{DEPTH_GRID[1]} ray grid)"
    )
    panels = draw_twin(png, title, metas, [], terrain_map(mesh, source.caster))
    coverage = np.array([m["valid_fraction"] for m in metas])
    return {
        "png": str(png),
        "kind": TWIN.name,
        "num_samples": config.n,
        "seconds": time.monotonic() - t0,
        "coverage_mean": float(coverage.mean()),
        "coverage_min": float(coverage.min()),
        "off_mesh": int((coverage == 0).sum()),
        "panels": panels,
    }


def format_dry_run(result: dict[str, Any]) -> str:
    """The dry run's one-line report for the terminal, as its kind words it."""
    return kind_of(kind_of_manifest(result)).format_dry_run(result)


def format_dry_run_twin(result: dict[str, Any]) -> str:
    off = f"; {result['off_mesh']} see no mesh at all" if result["off_mesh"] else ""
    return (
        f"dry run: {result['num_samples']} shots in {result['seconds']:.1f} s; the mesh fills "
        f"{100 * result['coverage_mean']:.0f}% of a view on average (min "
        f"{100 * result['coverage_min']:.0f}%){off}; wrote {result['png']}"
    )


def format_dry_run_stills(result: dict[str, Any]) -> str:
    rej = result["rejected"]
    blur = f", {rej['blur']} blurrier than --max-blur" if "blur" in rej else ""
    line = (
        f"dry run: {result['num_samples']} poses from {result['candidates']} candidates "
        f"in {result['seconds']:.1f} s, "
        f"accepted {100 * result['acceptance_rate']:.1f}% (rejected: {rej['no_surface']} no surface below, "
        f"{rej['precheck']} saw past the mesh{blur}); wrote {result['png']}"
    )
    if "blur" not in result:
        return line
    from synthgen.commands.blur_curve import served_line

    b = result["blur"]
    span = f"{b['blur_ratio'][0]:.2f}..{b['blur_ratio'][1]:.2f}" if b["blur_ratio"] else "unavailable"
    lines = [f"blur ratio (texture GSD / pixel GSD) of {b['poses']} candidate poses: {span}; wrote {b['png']}"]
    return "\n".join([line, *lines, *(served_line(s) for s in b["served"])])


# --- sequences (kind "sequence"): trajectories, altitude profile, flow; the dry run; --video ----------

SEQ_SAMPLES_PER_ROW = 2  # three panels each: RGB, depth, flow
MAX_TRACKS_LABELLED = 10  # sequences named in the map's legend
VIDEO_PROGRESS_FRAMES = 50  # a video of this many frames or more shows a progress bar
NO_FLOW = "no flow (last frame)"


def track_colour(s: int) -> tuple[float, float, float, float]:
    return tuple(colormaps["tab10"](s % 10))  # type: ignore[return-value]


def draw_tracks(fig: Figure, ax: Any, tracks: list[np.ndarray], terrain: Terrain | None, note: str) -> None:
    """Each sequence's camera positions (K x 3, world) as a polyline with a tick per frame; start: a circle."""
    if terrain is not None:
        im = ax.imshow(terrain[0], extent=terrain[1], cmap="gist_earth", interpolation="bilinear")
        fig.colorbar(im, ax=ax, fraction=0.04, pad=0.02, label="ground height [m]")
    for s, xyz in enumerate(tracks):
        c = track_colour(s)
        label = f"sequence {s}" if s < MAX_TRACKS_LABELLED else None
        ax.plot(xyz[:, 0], xyz[:, 1], "-", color=c, lw=1.2, zorder=3, label=label)
        ax.scatter(xyz[:, 0], xyz[:, 1], s=6, color=c, marker="o", edgecolors="none", zorder=4)  # frame ticks
        ax.scatter(
            [xyz[0, 0]], [xyz[0, 1]], s=50, facecolors="none", edgecolors=[c], linewidths=1.5, zorder=5
        )  # the start
    ax.legend(fontsize=7, loc="upper right")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    frames = sum(len(t) for t in tracks)
    ax.set_title(f"{len(tracks)} sequences, {frames} frames: a dot per frame, circle = start{note}", fontsize=9)


def draw_altitude(
    ax: Any, times: list[np.ndarray], altitudes: list[np.ndarray], band: tuple[float, float] | None
) -> None:
    """Height above the surface below against time, per sequence (dashed: the ``--altitude`` range)."""
    for s, (t, a) in enumerate(zip(times, altitudes)):
        ax.plot(t, a, "-", color=track_colour(s), lw=1.2, marker=".", ms=3)
    if band is not None:
        for y in band:
            ax.axhline(y, color="k", ls="--", lw=0.8)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("m")
    finite = np.concatenate([a[np.isfinite(a)] for a in altitudes]) if altitudes else np.zeros(0)
    span = f": {finite.min():.1f}..{finite.max():.1f} m" if finite.size else ""
    ax.set_title(f"altitude above ground{span}", fontsize=9)


def figure_max_flow(samples: list[Sample]) -> float:
    """One colour scale for every flow panel: the longest valid flow among the samples shown."""
    longest = [
        float(np.hypot(s.flow[..., 0], s.flow[..., 1])[s.flow_mask == VALID].max(initial=0.0))
        for s in samples
        if s.flow is not None and s.flow_mask is not None
    ]
    top = max(longest, default=0.0)
    return top if top > 0 else 1.0


def draw_sequence(
    png: str | Path,
    title: str,
    tracks: list[np.ndarray],
    times: list[np.ndarray],
    altitudes: list[np.ndarray],
    band: tuple[float, float] | None,
    terrain: Terrain | None,
    note: str = "",
    samples: list[Sample] | None = None,
    classes: dict[str, str] | None = None,
) -> dict[str, tuple[int, int, int, int]]:
    """Write the figure; returns each panel's pixel box (``trajectories``, ``altitude``, and per sample
    shown ``KEY.rgb``, ``KEY.depth``, ``KEY.flow``); ``classes``: a labelled dataset's, for the legend."""
    samples = samples or []
    rows = -(-len(samples) // SEQ_SAMPLES_PER_ROW)
    width, height = round(WIDTH_IN * DPI), round((TOP_IN + rows * ROW_IN) * DPI)
    fig = Figure(figsize=(width / DPI, height / DPI), dpi=DPI)
    FigureCanvasAgg(fig)
    h_in = height / DPI
    top_frac = TOP_IN / h_in
    top = fig.add_gridspec(
        1, 2, width_ratios=[1.2, 1], left=0.045, right=0.985, wspace=0.25,
        bottom=1 - top_frac + 0.55 / h_in, top=1 - 0.8 / h_in,
    )  # fmt: skip
    fig.suptitle(title, fontsize=11, y=1 - 0.1 / h_in, va="top")
    panels: dict[str, Any] = {"trajectories": fig.add_subplot(top[0]), "altitude": fig.add_subplot(top[1])}
    draw_tracks(fig, panels["trajectories"], tracks, terrain, note)
    draw_altitude(panels["altitude"], times, altitudes, band)
    if samples:
        max_flow = figure_max_flow(samples)
        sheet = fig.add_gridspec(
            rows, 3 * SEQ_SAMPLES_PER_ROW, left=0.01, right=0.975, bottom=0.01,
            top=1 - top_frac - 0.05 / h_in, wspace=0.2, hspace=0.3,
        )  # fmt: skip
        for i, s in enumerate(samples):
            r, c = divmod(i, SEQ_SAMPLES_PER_ROW)
            axes = [fig.add_subplot(sheet[r, 3 * c + j]) for j in range(3)]
            for name, ax in zip(("rgb", "depth", "flow"), axes):
                panels[f"{s.key}.{name}"] = ax
                ax.set_xticks([])
                ax.set_yticks([])
            meta = s.meta
            alt = meta.get("altitude_m")
            axes[0].imshow(label_overlay(s.rgb, s.segmentation), interpolation="antialiased")
            axes[0].set_title(
                f"{s.key} seq {meta['sequence']} frame {meta['frame']}, t {meta['t']:.2f} s"
                + (f", alt {alt:.1f} m" if alt is not None else ""),
                fontsize=7,
            )
            valid = s.depth[s.depth > 0]
            im = axes[1].imshow(np.where(s.depth > 0, s.depth, np.nan), cmap="viridis", interpolation="antialiased")
            fig.colorbar(im, ax=axes[1], fraction=0.05, pad=0.02).set_label("m", fontsize=7)
            lidar = draw_lidar_over(axes[0], s, *((float(valid.min()), float(valid.max())) if valid.size else (0, 1)))
            depth_title = f"depth {valid.min():.1f}..{valid.max():.1f} m" if valid.size else "no depth"
            axes[1].set_title(depth_title + lidar, fontsize=7)
            if s.flow is None:
                axes[2].imshow(np.zeros_like(s.rgb))
                axes[2].text(0.5, 0.5, NO_FLOW, color="white", ha="center", va="center", transform=axes[2].transAxes)
                axes[2].set_title("flow", fontsize=7)
            else:
                axes[2].imshow(flow_to_color(s.flow, s.flow_mask, max_flow), interpolation="antialiased")
                share = 100 * float((s.flow_mask == VALID).mean()) if s.flow_mask is not None else 100.0
                axes[2].set_title(f"flow (full colour {max_flow:.1f} px), {share:.0f}% valid", fontsize=7)
    class_legend(fig, samples, classes)
    return _save(fig, png, panels)


def _altitude_band(cfg: dict[str, Any]) -> tuple[float, float] | None:
    """The ``--altitude`` range a random flight keeps to (survey and orbit fly at a height of their own)."""
    return (float(cfg["altitude"][0]), float(cfg["altitude"][1])) if cfg.get("trajectory") == "random" else None


def preview_sequence(png: str | Path, p: Picked) -> dict[str, tuple[int, int, int, int]]:
    """A sequence dataset's figure, from every frame's JSON and the samples picked."""
    m = p.ds.manifest
    by_seq: dict[int, list[dict[str, Any]]] = {}
    for meta in p.metas:
        by_seq.setdefault(int(meta["sequence"]), []).append(meta)
    clips = [sorted(by_seq[s], key=lambda meta: int(meta["frame"])) for s in sorted(by_seq)]
    tracks = [np.array([np.asarray(meta["T_world_from_cam"])[:3, 3] for meta in c]) for c in clips]
    times = [np.array([meta["t"] for meta in c], dtype=np.float64) for c in clips]
    alts = [np.array([np.nan if meta["altitude_m"] is None else meta["altitude_m"] for meta in c]) for c in clips]
    seq = m["sequence"]
    title = (
        f"{p.root.name}: {len(clips)} sequences x {seq['frames']} frames at {seq['rate_hz']:g} Hz "
        f"({seq['trajectory']}), {p.ds.width}x{p.ds.height}, seed {m['seed']}"
    )
    samples = sorted(p.samples, key=lambda s: int(s.meta["index"]))
    band, classes = _altitude_band(m["config"]), classes_of(m)
    return draw_sequence(png, title, tracks, times, alts, band, p.terrain, p.note, samples, classes)


def dry_run_sequence(config: RenderConfig, png: str | Path) -> dict[str, Any]:
    """``render --trajectory ... --dry-run``: plan every sequence as the render would (same source, same
    seed), draw the tracks and the altitude profile; nothing is rendered."""
    t0 = time.monotonic()
    mesh = load_mesh(config.mesh, config.up_axis)
    config = checked(configured(config, mesh))
    source = SequenceSource.for_mesh(config, mesh)
    poses, times, alts, speeds = [], [], [], []
    attempts = replanned = 0
    rejected: dict[str, int] = {}
    for s in range(config.sequence.sequences):
        plan = source.plan(s)
        T = plan.poses()
        ground = source.caster.surface_height(T[:, :2, 3])
        world = T.copy()
        world[:, :3, 3] += mesh.offset
        poses.append(world)
        times.append(np.asarray(plan.times_s, dtype=np.float64))
        alts.append(T[:, 2, 3] - ground)
        speeds.append(np.linalg.norm(plan.trajectory.velocity(plan.times_s), axis=1))
        attempts += plan.stats.attempts
        replanned += plan.stats.replanned_segments
        for why, n in plan.stats.reasons.items():
            rejected[why] = rejected.get(why, 0) + n
    seq = config.sequence
    title = (
        f"dry run of {Path(config.mesh).name}: {seq.sequences} {seq.trajectory} sequences x {seq.frames} "
        f"frames at {seq.rate:g} Hz, seed {config.seed}; {attempts} candidates, {replanned} segments "
        "planned again (no rendering)"
    )
    band = config.search.altitude if config.sequence.trajectory == "random" else None
    tracks = [p[:, :3, 3] for p in poses]
    panels = draw_sequence(png, title, tracks, times, alts, band, terrain_map(mesh, source.caster))
    alt = np.concatenate(alts)
    alt = alt[np.isfinite(alt)]
    return {
        "png": str(png),
        "kind": SEQUENCE.name,
        "sequences": config.sequence.sequences,
        "frames": config.sequence.frames,
        "num_samples": config.sequence.sequences * config.sequence.frames,
        "attempts": attempts,
        "replanned_segments": replanned,
        "rejected": rejected,
        "altitude_m": (float(alt.min()), float(alt.max())) if alt.size else None,
        "speed_max_mps": float(np.concatenate(speeds).max()),
        "seconds": time.monotonic() - t0,
        "T_world_from_cam": poses,  # per sequence, K x 4 x 4: the poses the render will use
        "times_s": times,  # per sequence, K: the frames' times
        "panels": panels,
        "imu_check": source.plan(0).info.get("imu_check"),  # a flight log's: its IMU against the replay
        "replay": source.plan(0).info.get("span"),  # a replay's window and why (None: --frames from its start)
        "frames_past_mesh": sum(
            source.plan(s).info.get("frames_past_mesh", {}).get("count", 0) for s in range(config.sequence.sequences)
        ),
        "config": {"rate": config.sequence.rate, "at": config.log.at},
    }


def format_dry_run_sequence(result: dict[str, Any]) -> str:
    why = ", ".join(f"{n} {w}" for w, n in sorted(result["rejected"].items()))
    alt = result["altitude_m"]
    alt_words = f"altitude {alt[0]:.1f}..{alt[1]:.1f} m, " if alt is not None else ""
    return (
        f"dry run: {result['sequences']} sequences x {result['frames']} frames planned in {result['seconds']:.1f} s "
        f"from {result['attempts']} candidates, {result['replanned_segments']} segments planned again"
        + (f" ({why})" if why else "")
        + f"; {alt_words}speed up to {result['speed_max_mps']:.1f} m/s; wrote {result['png']}"
        + (
            "\n" + replay_line(result["replay"], result["config"], result["sequences"], result["num_samples"])
            if result.get("replay")
            else ""
        )
        + (
            f"\n{past_mesh_words(result['frames_past_mesh'], True, True, result['num_samples'])}"
            if result.get("frames_past_mesh")
            else ""
        )
        + ("".join("\n" + line for line in imu_check_lines(result["imu_check"])) if result.get("imu_check") else "")
    )


def _colour_depth(depth: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Depth in viridis on a fixed scale, black where there is none."""
    norm = np.clip((depth - lo) / max(hi - lo, 1e-9), 0.0, 1.0)
    rgb = (colormaps["viridis"](norm)[..., :3] * 255).astype(np.uint8)
    rgb[~(depth > 0)] = 0
    return rgb


def _no_flow(height: int, width: int) -> np.ndarray:
    panel = np.zeros((height, width, 3), np.uint8)
    (w1, _), _ = cv2.getTextSize(NO_FLOW, cv2.FONT_HERSHEY_SIMPLEX, 1.0, 1)
    scale = min(1.0, 0.9 * width / w1)  # the words fit the panel
    (tw, th), _ = cv2.getTextSize(NO_FLOW, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
    org = (max((width - tw) // 2, 0), (height + th) // 2)
    cv2.putText(panel, NO_FLOW, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 1, cv2.LINE_AA)
    return panel


def write_video(root: str | Path, out: str | Path, sequence: int = 0, progress: bool = True) -> dict[str, Any]:
    """``preview DIR --video FILE.mp4``: sequence ``sequence`` at the dataset's rate, each frame RGB |
    depth (one colour scale for the sequence) | flow (one ``max_flow`` for the sequence), mp4v."""
    ds = open_dataset(root)
    seq = ds.manifest["sequence"]
    count, K, rate = int(seq["sequences"]), int(seq["frames"]), float(seq["rate_hz"])
    if not 0 <= sequence < count:
        raise SynthgenError(f"{root} has sequences 0..{count - 1}; there is no sequence {sequence}")
    wanted = {key_of(i) for i in range(sequence * K, (sequence + 1) * K)}
    shards = [p for p in ds.shard_paths for meta in iter_shard_meta(p) if key_of(int(meta["index"])) in wanted]
    clip = sorted(_pick_samples(shards, wanted), key=lambda s: int(s.meta["frame"]))
    if len(clip) != K:
        raise SynthgenError(f"{root}: sequence {sequence} has {len(clip)} of its {K} frames")
    depths = np.concatenate([s.depth[s.depth > 0] for s in clip])
    lo, hi = (float(depths.min()), float(depths.max())) if depths.size else (0.0, 1.0)
    max_flow = figure_max_flow(clip)
    H, W = ds.height, ds.width
    writer = cv2.VideoWriter(str(out), cv2.VideoWriter.fourcc(*"mp4v"), rate, (3 * W, H))
    if not writer.isOpened():
        raise SynthgenError(f"cannot write {out}: OpenCV's mp4v writer did not open it (is the folder there?)")
    bar = Progress(K, desc="video", enabled=progress and K >= VIDEO_PROGRESS_FRAMES)
    try:
        for s in clip:
            flow = _no_flow(H, W) if s.flow is None else flow_to_color(s.flow, s.flow_mask, max_flow)
            frame = np.concatenate([s.rgb, _colour_depth(s.depth, lo, hi), flow], axis=1)
            writer.write(np.ascontiguousarray(frame[:, :, ::-1]))
            bar.report(1, 0)
    finally:
        writer.release()
        bar.close()
    return {
        "video": str(out),
        "sequence": sequence,
        "frames": K,
        "rate_hz": rate,
        "size": (3 * W, H),
        "depth_range_m": (lo, hi),
        "max_flow_px": max_flow,
    }


@dataclass(frozen=True)
class Kind:
    """What a kind of dataset (the manifest's ``kind``) owns of the preview: its figure, its dry run and
    the dry run's line. Nothing else in this module branches on the kind."""

    preview: Callable[[str | Path, Picked], dict[str, tuple[int, int, int, int]]]
    dry_run: Callable[[RenderConfig, str | Path], dict[str, Any]]
    format_dry_run: Callable[[dict[str, Any]], str]
    video: Callable[[str | Path, str | Path, int], dict[str, Any]] | None = None  # (DIR, FILE, sequence)


KINDS: dict[DatasetKind, Kind] = {  # by the kind's spec (a manifest's: ``kinds.kind_of``; a job's: ``config.kind``)
    STILLS: Kind(preview_stills, dry_run_stills, format_dry_run_stills),
    TWIN: Kind(preview_twin, dry_run_flight, format_dry_run_twin),
    SEQUENCE: Kind(preview_sequence, dry_run_sequence, format_dry_run_sequence, write_video),
}


def kind_of(kind: str | DatasetKind) -> Kind:
    """What the preview draws of a kind of dataset, by its spec or its name."""
    spec = kind if isinstance(kind, DatasetKind) else kind_named(kind)
    if spec not in KINDS:
        raise SynthgenError(
            f"cannot preview a dataset of kind {spec.name!r} (known: {', '.join(k.name for k in KINDS)})"
        )
    return KINDS[spec]


def preview_video(root: str | Path, video: str | Path, sequence: int = 0) -> dict[str, Any]:
    """``preview DIR --video FILE``: a kind that has clips writes one; others say they have none."""
    kind = open_dataset(root).kind
    write = kind_of(kind).video
    if write is None:
        raise SynthgenError(f"--video needs a sequence dataset (render --trajectory ...); {root} holds {kind}")
    return write(root, video, sequence)


def _cmd_preview(args: argparse.Namespace) -> int:
    if args.png is None and args.video is None:
        raise SynthgenError("preview needs --png FILE, --video FILE.mp4 or both")
    if args.sequence is not None and args.video is None:
        raise SynthgenError("--sequence picks the sequence of --video: give --video FILE.mp4")
    if args.video is not None:
        v = preview_video(args.dir, args.video, 0 if args.sequence is None else args.sequence)
        print(f"wrote {v['video']}: sequence {v['sequence']}, {v['frames']} frames at {v['rate_hz']:g} Hz")
    if args.png is not None:
        result = preview_dataset(args.dir, args.png, n=args.n, seed=args.seed, mesh=args.mesh)
        print(f"wrote {result['png']}: {len(result['shown'])} of {result['num_samples']} samples shown")
    return 0


def register(subparsers: Any) -> None:
    """Add ``synthgen preview`` to the CLI."""
    p = subparsers.add_parser(
        "preview",
        help="draw a dataset's samples, camera poses and histograms into a PNG",
        description=(
            "One PNG: a contact sheet of random samples (RGB with synthetic radar disks, "
            "depth with a metre scale), a top-down map of the mesh with every camera, and "
            "histograms of altitude above ground, tilt and depth; for sequences, the trajectories, "
            "the altitude profile and flow, and --video for one sequence."
        ),
    )
    p.add_argument("dir", metavar="DIR", help="a rendered synthgen dataset")
    p.add_argument("--png", metavar="FILE", help="where to write the picture")
    p.add_argument(
        "--video",
        metavar="FILE.mp4",
        help="a sequence dataset: write one sequence as RGB | depth | flow frames at its rate (mp4v)",
    )
    p.add_argument("--sequence", type=int, metavar="S", help="with --video: which sequence (0)")
    p.add_argument("--n", type=int, default=8, metavar="N", help="samples on the contact sheet (8)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="which random samples, and their radar (0)")
    p.add_argument("--mesh", metavar="PATH", help="the mesh, if not at the path the manifest records")
    p.set_defaults(func=_cmd_preview)
