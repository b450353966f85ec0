"""Build the demo site: meshes/demo_site.{obj,mtl,jpg}, the mesh of the README's first run and figures.

A 600 m x 600 m farmland valley (Z-up, metres, like an OpenDroneMap or Pix4D OBJ export) whose texture
resolves at the paper's altitudes: 2.5 cm per texel everywhere, in one 2048 x 2048 atlas. The ground is a
patchwork of 12 m cells (50 x 50). Each cell maps, through its own UVs (OBJ's separate ``vt`` indices), onto
one of 16 detail patches of the atlas (480 x 480 px each, with a 16 px border), turned by a quarter turn or
mirrored as its field wants:

- fields (rectangles of 3-9 cells, split recursively between the roads and tracks): meadow, wheat, a row
  crop, ploughed soil, stubble, forest or a gravel yard, each field one kind, one orientation;
- two roads (asphalt, centre dashes, verges) and a few farm tracks (two ruts), straight across the site,
  with their crossings.

Each patch is periodic (made by circular filtering, FFT), so the cells of one field join without a seam,
and its 16 px border holds the patch's own continuation, so interpolated texture reads across a cell's edge
what lies beyond it. A kind has two patches that share their border (one adds features inside), so fields
do not repeat one 12 m tile exactly. The colours carry their own light, as photogrammetry textures do.

Deterministic: running it again writes the same files. Usage: python meshes/make_site.py [--out DIR]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

SIZE_M = 600.0
CELL_M = 12.0
CELLS = int(SIZE_M / CELL_M)  # 50 cells per side
QUADS = 2  # grid quads per cell side: a vertex every 6 m
PATCH_PX = 480  # a patch's texels: 12 m / 480 = 2.5 cm
BORDER_PX = 16  # each side of a patch: its periodic continuation
SLOT_PX = PATCH_PX + 2 * BORDER_PX  # 512
SLOTS = 4  # slots per atlas side: 16 patches
ATLAS_PX = SLOT_PX * SLOTS  # 2048
JPEG_QUALITY = 88
SEED = 20261222
HERE = Path(__file__).resolve().parent
NAME = "demo_site"

# Slot of each patch in the atlas (row-major from the atlas's bottom-left, v up).
PATCHES = [
    "meadow",
    "meadow_b",
    "wheat",
    "wheat_b",
    "rowcrop",
    "rowcrop_b",
    "ploughed",
    "ploughed_b",
    "forest",
    "forest_b",
    "stubble",
    "gravel",
    "road",
    "road_cross",
    "track",
    "track_cross",
]
FIELD_KINDS = ["meadow", "wheat", "rowcrop", "ploughed", "stubble"]


# --------------------------------------------------------------------------- periodic patches


def noise(
    rng: np.random.Generator, scale_px: float, n: int = PATCH_PX, aniso: tuple[float, float] = (1.0, 1.0)
) -> np.ndarray:
    """Periodic Gaussian noise (n x n, zero mean, unit std) with features of about ``scale_px``."""
    white = rng.standard_normal((n, n))
    f = np.fft.fftfreq(n)
    fy, fx = np.meshgrid(f, f, indexing="ij")
    sx, sy = scale_px * aniso[0], scale_px * aniso[1]
    gain = np.exp(-2.0 * np.pi**2 * ((fx * sx) ** 2 + (fy * sy) ** 2))
    out = np.fft.ifft2(np.fft.fft2(white) * gain).real
    return (out - out.mean()) / (out.std() + 1e-12)


def fbm(rng: np.random.Generator, scales: tuple[float, ...], n: int = PATCH_PX) -> np.ndarray:
    total = sum(noise(rng, s, n) * (0.6**k) for k, s in enumerate(scales))
    return total / np.std(total)


def blur(img: np.ndarray, sigma: float) -> np.ndarray:
    """Circular Gaussian blur of an (n, n) or (n, n, c) array."""
    n = img.shape[0]
    f = np.fft.fftfreq(n)
    fy, fx = np.meshgrid(f, f, indexing="ij")
    gain = np.exp(-2.0 * np.pi**2 * sigma**2 * (fx**2 + fy**2))
    if img.ndim == 2:
        return np.fft.ifft2(np.fft.fft2(img) * gain).real
    return np.stack([np.fft.ifft2(np.fft.fft2(img[..., c]) * gain).real for c in range(img.shape[2])], -1)


def blobs(rng: np.random.Generator, count: int, r_px: tuple[float, float], n: int = PATCH_PX, margin: int = 0):
    """Periodic hemispheres: the height in px of the highest of ``count`` domes of radius ``r_px`` (0 outside)."""
    height = np.zeros((n, n))
    for _ in range(count):
        cy, cx = rng.uniform(margin, n - margin, 2)
        r = rng.uniform(*r_px)
        y0, y1, x0, x1 = int(cy - r) - 1, int(cy + r) + 2, int(cx - r) - 1, int(cx + r) + 2
        rows, cols = np.arange(y0, y1) % n, np.arange(x0, x1) % n
        dy = np.arange(y0, y1)[:, None] - cy
        dx = np.arange(x0, x1)[None, :] - cx
        dome = r * np.sqrt(np.clip(1.0 - (dx**2 + dy**2) / r**2, 0.0, None))
        block = height[np.ix_(rows, cols)]
        height[np.ix_(rows, cols)] = np.maximum(block, dome)
    return height


def shade(height: np.ndarray, strength: float) -> np.ndarray:
    """Baked light from the south-east (a morning sun) on a periodic height map: a factor around 1."""
    gy = (np.roll(height, -1, 0) - np.roll(height, 1, 0)) / 2  # rows run north (v up)
    gx = (np.roll(height, -1, 1) - np.roll(height, 1, 1)) / 2
    return 1.0 + strength * (-gx * 0.7071 + gy * 0.7071)


def mix(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> np.ndarray:
    return a * (1 - w[..., None]) + b * w[..., None]


def colour(rgb: tuple[float, float, float], n: int = PATCH_PX) -> np.ndarray:
    return np.broadcast_to(np.asarray(rgb, np.float64), (n, n, 3)).copy()


def inner_window(n: int = PATCH_PX, edge: int = 40) -> np.ndarray:
    """1 inside, 0 within ``edge`` px of the patch's border: where a variant may differ from its base."""
    r = np.minimum(np.arange(n), n - 1 - np.arange(n)).astype(np.float64)
    w = np.clip((r - edge / 2) / (edge / 2), 0, 1)
    return np.outer(w, w)


def meadow(rng: np.random.Generator) -> np.ndarray:
    tone = fbm(rng, (60, 20, 6, 2))
    blades = noise(rng, 0.8)
    rgb = mix(colour((78, 104, 50)), colour((112, 128, 62)), np.clip(0.5 + 0.22 * tone, 0, 1))
    rgb *= (1.0 + 0.10 * blades)[..., None]
    flowers = noise(rng, 1.2) > 2.6
    rgb[flowers] = (205, 200, 150)
    clover = noise(rng, 6) > 1.6
    rgb[clover] *= 0.85
    return rgb


def wheat(rng: np.random.Generator) -> np.ndarray:
    x = np.arange(PATCH_PX)[None, :].repeat(PATCH_PX, 0).astype(np.float64)
    rows = 0.5 + 0.5 * np.cos(2 * np.pi * x / 6.0)  # drill rows every 15 cm (80 per patch)
    tone = fbm(rng, (50, 12, 3))
    ears = noise(rng, 0.7)
    rgb = mix(colour((170, 146, 82)), colour((206, 182, 112)), np.clip(0.5 + 0.2 * tone + 0.15 * rows, 0, 1))
    rgb *= (1.0 + 0.09 * ears)[..., None]
    tram = (np.abs(x - 150) < 7) | (np.abs(x - 222) < 7)  # a tramline pair (wheel tracks) every 12 m
    rgb[tram] = rgb[tram] * 0.72 + np.array([120, 100, 70]) * 0.28
    return rgb


def rowcrop(rng: np.random.Generator) -> np.ndarray:
    """Maize-like rows every 75 cm over brown soil, one plant every 20 cm along each row."""
    n = PATCH_PX
    soil = mix(colour((112, 90, 66)), colour((138, 112, 84)), np.clip(0.5 + 0.25 * fbm(rng, (30, 6, 1.5)), 0, 1))
    yy, xx = np.mgrid[0:n, 0:n].astype(np.float64)
    period_x, period_y = 30.0, 8.0  # px: 16 rows and 60 plants per row in a patch
    jitter = noise(rng, 3) * 1.5
    dx = (xx + jitter) % period_x - period_x / 2
    dy = (yy + 0.5 * jitter) % period_y - period_y / 2
    leaf = np.exp(-(dx**2) / (2 * 5.5**2) - dy**2 / (2 * 4.5**2))
    leaf = np.clip(leaf * (0.8 + 0.35 * noise(rng, 2)), 0, 1)
    green = mix(colour((54, 96, 40)), colour((96, 140, 58)), np.clip(0.5 + 0.3 * noise(rng, 1.2), 0, 1))
    rgb = mix(soil, green, np.clip(leaf * 1.6 - 0.25, 0, 1))
    return rgb * shade(leaf * 6, 0.35)[..., None]


def ploughed(rng: np.random.Generator) -> np.ndarray:
    x = np.arange(PATCH_PX)[None, :].repeat(PATCH_PX, 0).astype(np.float64)
    wobble = noise(rng, 25) * 2.0
    furrow = np.sin(2 * np.pi * (x + wobble) / 12.0)  # furrows every 30 cm
    clods = fbm(rng, (4, 1.5))
    height = furrow * 2.0 + clods * 0.8
    base = mix(colour((96, 74, 55)), colour((128, 100, 74)), np.clip(0.5 + 0.25 * fbm(rng, (60, 15)), 0, 1))
    return base * shade(height, 0.28)[..., None] * (1.0 + 0.06 * clods)[..., None]


def stubble(rng: np.random.Generator) -> np.ndarray:
    x = np.arange(PATCH_PX)[None, :].repeat(PATCH_PX, 0).astype(np.float64)
    straw = noise(rng, 1.0, aniso=(0.5, 4.0))
    swath = np.exp(-(((x - 240) % 120 - 60) ** 2) / (2 * 12.0**2))  # straw swaths every 3 m
    tone = fbm(rng, (40, 10))
    rgb = mix(colour((162, 146, 108)), colour((196, 180, 136)), np.clip(0.45 + 0.18 * tone + 0.35 * swath, 0, 1))
    rgb *= (1.0 + 0.10 * straw)[..., None]
    weeds = noise(rng, 3) > 2.0
    rgb[weeds] = rgb[weeds] * 0.6 + np.array([80, 100, 50]) * 0.4
    return rgb


def forest(rng: np.random.Generator) -> np.ndarray:
    """Canopy from above: crowns of 1-2.5 m radius, each lit from the south-east, dark gaps between."""
    crowns = blobs(rng, 55, (40, 100))
    crowns = np.maximum(crowns, blobs(rng, 40, (22, 45)))
    leaves = fbm(rng, (3, 1.2))
    height = crowns + leaves * 1.5
    tint = mix(colour((34, 54, 28)), colour((66, 92, 44)), np.clip(0.5 + 0.35 * noise(rng, 30), 0, 1))
    lit = np.clip(shade(blur(height, 1.0), 0.55), 0.35, 1.6)
    rgb = tint * lit[..., None] * (1 + 0.12 * leaves)[..., None]
    rgb *= (0.55 + 0.45 * np.clip(crowns / 15.0, 0, 1))[..., None]  # deep shade between crowns
    return rgb


def gravel(rng: np.random.Generator) -> np.ndarray:
    stones = np.clip(noise(rng, 1.5) - 0.6, 0, None) + 0.5 * np.clip(noise(rng, 3.0) - 1.0, 0, None)
    tone = fbm(rng, (30, 8, 2))
    rgb = mix(colour((128, 124, 116)), colour((164, 160, 150)), np.clip(0.5 + 0.2 * tone + 0.2 * stones, 0, 1))
    rgb = rgb * shade(stones * 3, 0.4)[..., None]
    puddle = blur((noise(rng, 30) > 1.7) * 1.0, 4)
    return mix(rgb, rgb * 0.8, puddle)


def road(rng: np.random.Generator) -> np.ndarray:
    """An asphalt road along x (5.5 m, a dashed centre line, gravel shoulders) between mown verges."""
    y = np.arange(PATCH_PX)[:, None].repeat(PATCH_PX, 1).astype(np.float64)
    x = np.arange(PATCH_PX)[None, :].repeat(PATCH_PX, 0).astype(np.float64)
    rgb = meadow(rng) * 0.95
    c = PATCH_PX / 2
    shoulder = np.abs(y - c) < 130 + 4 * noise(rng, 8)
    rgb[shoulder] = mix(colour((120, 112, 98)), colour((150, 142, 126)), np.clip(0.5 + 0.3 * noise(rng, 1.5), 0, 1))[
        shoulder
    ]
    asphalt = np.abs(y - c) < 110
    tar = mix(colour((66, 66, 70)), colour((88, 88, 92)), np.clip(0.5 + 0.2 * fbm(rng, (20, 3, 0.8)), 0, 1))
    rgb[asphalt] = tar[asphalt]
    dash = (np.abs(y - c) < 3) & ((x % 240) < 120)  # 3 m dashes, 3 m gaps
    rgb[dash] = (214, 214, 206)
    edge = (np.abs(np.abs(y - c) - 104) < 2.5) & asphalt
    rgb[edge] = (200, 200, 194)
    return rgb


def track(rng: np.random.Generator) -> np.ndarray:
    """A farm track along x: two dirt ruts 40 cm wide, 1.6 m apart, grass between them and beside."""
    y = np.arange(PATCH_PX)[:, None].repeat(PATCH_PX, 1).astype(np.float64)
    rgb = meadow(rng)
    c = PATCH_PX / 2
    wobble = noise(rng, 40) * 3
    rut = np.abs(np.abs(y - c + wobble) - 32) < 8 + 1.5 * noise(rng, 2)
    dirt = mix(colour((124, 104, 78)), colour((160, 138, 104)), np.clip(0.5 + 0.3 * fbm(rng, (6, 1.5)), 0, 1))
    rgb[rut] = dirt[rut]
    worn = np.abs(y - c + wobble) < 44
    rgb[worn & ~rut] = rgb[worn & ~rut] * 0.8 + np.array([120, 110, 80]) * 0.2
    return rgb


def variant(rng: np.random.Generator, base: np.ndarray, kind: str) -> np.ndarray:
    """Features a kind's second patch adds inside its border band: blooms, lodged wheat, gaps, wet soil."""
    w = inner_window(edge=120)
    if kind == "meadow":
        spot = blur(np.clip(blobs(rng, 6, (20, 60), margin=80) / 8, 0, 1) * (noise(rng, 6) > -0.3), 4) * w
        return mix(base, base * np.array([1.15, 1.05, 0.8]), spot)
    if kind == "wheat":
        lodged = np.clip((noise(rng, 25) > 0.9) * 1.0, 0, 1) * w  # flattened (lodged) patches
        return mix(base, base * np.array([0.86, 0.84, 0.82]), blur(lodged, 3))
    if kind == "rowcrop":
        gap = np.clip(blobs(rng, 5, (25, 50), margin=80) / 6, 0, 1) * (noise(rng, 8) > -0.2) * w  # no plants
        return mix(base, colour((124, 100, 74)), blur(gap, 2))
    if kind == "ploughed":
        wet = np.clip(noise(rng, 35) * 0.8, 0, 1) * w
        return mix(base, base * 0.78, wet)
    if kind == "forest":  # its own crowns are variety enough: a clearing repeated in every such cell is not
        return base
    raise ValueError(kind)


def view(a: np.ndarray, turn: int, flip: bool) -> np.ndarray:
    """A patch as a cell shows it (``cell_uv``'s map): out[t, s] = a at the cell point (s, t) mapped."""
    n = a.shape[0]
    t, s = np.mgrid[0:n, 0:n]
    src_s, src_t = _orient_index(s, t, n, turn, flip)
    return a[src_t, src_s]


def _orient_index(s: np.ndarray, t: np.ndarray, n: int, turn: int, flip: bool) -> tuple[np.ndarray, np.ndarray]:
    if flip:
        s = n - 1 - s
    for _ in range(turn % 4):
        s, t = n - 1 - t, s
    return s, t


def orient(s: np.ndarray, t: np.ndarray, turn: int, flip: bool) -> tuple[np.ndarray, np.ndarray]:
    """Where a cell's point (s, t) in [0, 1]^2 (s east, t north) samples its patch (the same map as ``view``)."""
    if flip:
        s = 1.0 - s
    for _ in range(turn % 4):
        s, t = 1.0 - t, s
    return s, t


def crossing(straight: np.ndarray) -> np.ndarray:
    """A crossing of ``straight`` (running along x) with itself turned to run along y: each edge of the
    crossing shows what a straight cell turned that way shows there."""
    n = straight.shape[0]
    turned = view(straight, 1, False)
    t, s = np.mgrid[0:n, 0:n].astype(np.float64) - (n - 1) / 2
    w = np.clip((np.abs(t) - np.abs(s)) / 12.0 + 0.5, 0, 1)  # 1 where the y arm is nearer its edge
    return mix(straight, turned, w)


def patches(rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Every patch by name. A kind's two patches share a band along their border (its ``edge`` texture,
    periodic) and differ inside it (each its own texture of that kind; the second with extra features), so
    cells of one field join without a seam in any order and the field does not repeat one tile."""
    w = inner_window()
    out: dict[str, np.ndarray] = {}
    kinds = (("meadow", meadow), ("wheat", wheat), ("rowcrop", rowcrop), ("ploughed", ploughed), ("forest", forest))
    for kind, make in kinds:
        edge = make(rng)
        out[kind] = mix(edge, make(rng), w)
        out[kind + "_b"] = mix(edge, variant(rng, make(rng), kind), w)
    out["stubble"] = stubble(rng)
    out["gravel"] = gravel(rng)
    out["road"] = road(rng)
    out["road_cross"] = crossing(out["road"])
    out["track"] = track(rng)
    out["track_cross"] = crossing(out["track"])
    return out


def atlas(rng: np.random.Generator) -> np.ndarray:
    """The atlas in UV order (row 0 at v = 0), uint8 RGB: each patch wrapped into its border."""
    made = patches(rng)
    img = np.zeros((ATLAS_PX, ATLAS_PX, 3), np.float64)
    for k, name in enumerate(PATCHES):
        r, c = divmod(k, SLOTS)
        slot = np.pad(made[name], ((BORDER_PX, BORDER_PX), (BORDER_PX, BORDER_PX), (0, 0)), mode="wrap")
        img[r * SLOT_PX : (r + 1) * SLOT_PX, c * SLOT_PX : (c + 1) * SLOT_PX] = slot
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


# --------------------------------------------------------------------------- the site's layout


def value_noise(n: int, cells: int, rng: np.random.Generator) -> np.ndarray:
    lattice = rng.random((cells, cells)).astype(np.float32)
    big = cv2.resize(lattice, (n, n), interpolation=cv2.INTER_LINEAR)
    return cv2.GaussianBlur(big, (0, 0), sigmaX=0.5 * n / cells, borderType=cv2.BORDER_REFLECT).astype(np.float64)


def heightfield(rng: np.random.Generator) -> np.ndarray:
    """A valley with rolling hills, (CELLS*QUADS + 1)^2 heights in metres (row j along +y)."""
    n = CELLS * QUADS + 1
    h = sum(value_noise(n, 3 * 2**o, rng) * 0.5**o for o in range(4))
    x = np.linspace(-1, 1, n)
    valley = 14.0 * x[None, :] ** 2 + 4.0 * x[:, None]
    return 40.0 * (h - h.min()) / (h.max() - h.min()) + valley


def split(rng: np.random.Generator, r0: int, r1: int, c0: int, c1: int, out: list[tuple[int, int, int, int]]) -> None:
    """Cut the block [r0, r1) x [c0, c1) into fields of 3-9 cells a side."""
    h, w = r1 - r0, c1 - c0
    if h <= 9 and w <= 9 and (h * w <= 30 or rng.random() < 0.5):
        out.append((r0, r1, c0, c1))
        return
    if (h >= w and h >= 6) or w < 6:
        cut = int(rng.integers(r0 + 3, r1 - 2))
        split(rng, r0, cut, c0, c1, out)
        split(rng, cut, r1, c0, c1, out)
    else:
        cut = int(rng.integers(c0 + 3, c1 - 2))
        split(rng, r0, r1, c0, cut, out)
        split(rng, r0, r1, cut, c1, out)


def segments(lines: list[int]) -> list[tuple[int, int]]:
    edges = [-1] + sorted(lines) + [CELLS]
    return [(a + 1, b) for a, b in zip(edges, edges[1:]) if b - a - 1 > 0]


def layout(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per cell (row j north, column i east): its patch's slot, its quarter turns, whether it is mirrored."""
    slot = np.full((CELLS, CELLS), -1, np.int64)
    turn = np.zeros((CELLS, CELLS), np.int64)
    flip = np.zeros((CELLS, CELLS), bool)
    index = {name: k for k, name in enumerate(PATCHES)}
    road_rows, road_cols = [17], [31]
    track_rows, track_cols = [6, 38], [9, 44]
    rows, cols = road_rows + track_rows, road_cols + track_cols
    for j in rows:
        kind = "road" if j in road_rows else "track"
        slot[j, :], turn[j, :] = index[kind], 0
    for i in cols:
        kind = "road" if i in road_cols else "track"
        for j in range(CELLS):
            if slot[j, i] < 0:
                slot[j, i], turn[j, i] = index[kind], 1
            elif j in road_rows and i in road_cols:
                slot[j, i] = index["road_cross"]
            elif (j in road_rows) != (i in road_cols):  # a track meets a road: the road goes on
                if i in road_cols:
                    slot[j, i], turn[j, i] = index["road"], 1
            else:
                slot[j, i] = index["track_cross"]
    woods = value_noise(CELLS, 5, rng)
    fields: list[tuple[int, int, int, int]] = []
    for r0, r1 in segments(rows):
        for c0, c1 in segments(cols):
            split(rng, r0, r1, c0, c1, fields)
    yard = None
    for r0, r1, c0, c1 in fields:
        cr, cc = (r0 + r1) // 2, (c0 + c1) // 2
        if woods[cr, cc] > 0.68:
            names = ["forest", "forest_b"]
        elif yard is None and r0 == road_rows[0] + 1 and c1 == road_cols[0] and (r1 - r0) * (c1 - c0) <= 30:
            yard, names = (r0, c0), ["gravel"]
        else:
            kind = FIELD_KINDS[int(rng.integers(len(FIELD_KINDS)))]
            names = [kind, kind + "_b"] if kind + "_b" in index else [kind]
        t, f = int(rng.integers(4)), bool(rng.integers(2))
        if names[0] in ("forest", "gravel"):  # their light is baked from the south-east: keep it there
            t, f = 0, False
        for j in range(r0, r1):
            for i in range(c0, c1):
                slot[j, i] = index[names[int(rng.integers(len(names)))]]
                turn[j, i], flip[j, i] = t, f
    assert (slot >= 0).all()
    return slot, turn, flip


# --------------------------------------------------------------------------- the OBJ


def cell_uv(slot: int, turn: int, flip: bool) -> np.ndarray:
    """UVs of a cell's (QUADS + 1)^2 grid points (row-major, t then s) in the atlas."""
    g = np.linspace(0.0, 1.0, QUADS + 1)
    t, s = np.meshgrid(g, g, indexing="ij")
    a, b = orient(s, t, turn, flip)
    r, c = divmod(slot, SLOTS)
    u = (c * SLOT_PX + BORDER_PX + a * PATCH_PX) / ATLAS_PX
    v = (r * SLOT_PX + BORDER_PX + b * PATCH_PX) / ATLAS_PX
    return np.stack([u.ravel(), v.ravel()], axis=1)


def write_obj(out: Path, height: np.ndarray, slot: np.ndarray, turn: np.ndarray, flip: np.ndarray) -> None:
    n = CELLS * QUADS + 1
    coords = np.linspace(-SIZE_M / 2, SIZE_M / 2, n)
    lines = [
        f"# synthgen demo site, Z-up, metres: {CELLS} x {CELLS} cells of {CELL_M:g} m, "
        f"{CELL_M / PATCH_PX * 100:.1f} cm per texel (rebuild: python meshes/make_site.py)",
        f"mtllib {NAME}.mtl",
        "o site",
    ]
    for j in range(n):  # row j runs along +y
        for i in range(n):
            lines.append(f"v {coords[i]:.2f} {coords[j]:.2f} {height[j, i]:.3f}")
    per = (QUADS + 1) ** 2
    for j in range(CELLS):
        for i in range(CELLS):
            for u, v in cell_uv(int(slot[j, i]), int(turn[j, i]), bool(flip[j, i])):
                lines.append(f"vt {u:.6f} {v:.6f}")
    lines.append("usemtl site")
    for j in range(CELLS):
        for i in range(CELLS):
            t0 = (j * CELLS + i) * per + 1
            for qj in range(QUADS):
                for qi in range(QUADS):
                    a = (j * QUADS + qj) * n + i * QUADS + qi + 1
                    b, c, d = a + 1, a + n, a + n + 1
                    ta = t0 + qj * (QUADS + 1) + qi
                    tb, tc, td = ta + 1, ta + QUADS + 1, ta + QUADS + 2
                    lines.append(f"f {a}/{ta} {b}/{tb} {d}/{td}")
                    lines.append(f"f {a}/{ta} {d}/{td} {c}/{tc}")
    (out / f"{NAME}.obj").write_text("\n".join(lines) + "\n")
    (out / f"{NAME}.mtl").write_text(f"newmtl site\nKa 1 1 1\nKd 1 1 1\nKs 0 0 0\nillum 1\nmap_Kd {NAME}.jpg\n")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=HERE, help="folder to write into (default: meshes/)")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(SEED)
    height = heightfield(rng)
    slot, turn, flip = layout(rng)
    write_obj(args.out, height, slot, turn, flip)
    img = atlas(rng)[::-1]  # image row 0 is v = 1
    cv2.imwrite(
        str(args.out / f"{NAME}.jpg"), np.ascontiguousarray(img[:, :, ::-1]), [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY]
    )


if __name__ == "__main__":
    main()
