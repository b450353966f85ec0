"""A labelled site as an ODM project has one: hills with flat-roofed blocks (the mesh in ``odm_texturing/``, its
origin in ``odm_georeferencing/coords.txt``), a classified LAZ in absolute UTM, the blocks' footprints as GeoJSON
in WGS84 and random classes per triangle; with each face's true class and block from the site's own geometry.
Used by tests/test_labels.py and benchmarks/labels_figure.py."""

from __future__ import annotations

import json
from pathlib import Path

import laspy
import numpy as np
import trimesh
from pyproj import Transformer

from tests.conftest import grid_terrain, noise_texture, write_textured_obj

SITE_M, GRID = 40.0, 61  # 0.67 m grid: 7,200 triangles
OFFSET = (500_000.0, 5_200_000.0)  # the site's origin in UTM 32N (ODM's coords.txt)
# Flat-roofed blocks on the hills: centre x, y, half sizes x, y, height (m)
BLOCKS = ((-9.0, 6.0, 4.0, 3.0, 6.0), (8.0, -7.0, 3.0, 5.0, 9.0), (6.0, 10.0, 3.0, 3.0, 4.0))
RIVER_Y, RIVER_HALF_M, RIVER_DEPTH_M = -16.0, 1.5, 2.0  # a channel along x, 3 m wide, 2 m deep
# A bridge deck across it, its own faces above the channel and its banks: x0, x1, y0, y1 (m), its top 0.6 m above
# the highest ground beneath it, 0.4 m thick.
DECK = (-4.0, 0.0, -19.0, -13.0)


def ground(X, Y):
    return 1.2 * np.sin(X / 6.0) + 0.9 * np.cos(Y / 7.0)


def height(X, Y):
    Z = ground(X, Y) - RIVER_DEPTH_M * (np.abs(Y - RIVER_Y) <= RIVER_HALF_M)
    for cx, cy, hx, hy, h in BLOCKS:
        Z = Z + h * ((np.abs(X - cx) <= hx) & (np.abs(Y - cy) <= hy))
    return Z


def deck() -> tuple[np.ndarray, np.ndarray]:
    """The bridge deck's vertices and faces: a 0.5 m grid on top and four sides (no underside)."""
    x0, x1, y0, y1 = DECK
    xs, ys = np.arange(x0, x1 + 1e-9, 0.5), np.arange(y0, y1 + 1e-9, 0.5)
    X, Y = np.meshgrid(xs, ys)
    top = float(ground(X, Y).max()) + 0.6
    nx, ny = len(xs), len(ys)
    vertices = [np.column_stack([X.ravel(), Y.ravel(), np.full(X.size, top)])]
    faces = []
    for j in range(ny - 1):
        for i in range(nx - 1):
            a = j * nx + i
            faces += [(a, a + 1, a + nx + 1), (a, a + nx + 1, a + nx)]
    ring = (
        [(x, y0) for x in xs]
        + [(x1, y) for y in ys[1:]]
        + [(x, y1) for x in xs[::-1][1:]]
        + [(x0, y) for y in ys[::-1][1:]]
    )
    base = nx * ny
    rim = np.array(ring)
    vertices.append(np.column_stack([rim, np.full(len(rim), top)]))
    vertices.append(np.column_stack([rim, np.full(len(rim), top - 0.4)]))
    k = len(rim)
    for i in range(k):
        a, b = base + i, base + (i + 1) % k
        faces += [(a, b, b + k), (a, b + k, a + k)]
    return np.concatenate(vertices), np.array(faces)


def site_mesh() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vertices, faces, which faces are the deck's): the hills, blocks and channel, then the bridge deck."""
    vertices, faces = grid_terrain(SITE_M, GRID, height)
    dv, df = deck()
    is_deck = np.concatenate([np.zeros(len(faces), bool), np.ones(len(df), bool)])
    return np.concatenate([vertices, dv]), np.concatenate([faces, df + len(vertices)]), is_deck


def truth(vertices: np.ndarray, faces: np.ndarray, is_deck: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(class, block) of each face from the site's own geometry: the deck's faces bridge deck (17); the channel's
    (more than half a metre below the ground beside it) water (9); what stands more than 1 m above the ground
    building (6); else ground (2); the block a building's face is of (1-based), 0 for the rest."""
    c = vertices[faces].mean(axis=1)
    above = c[:, 2] - ground(c[:, 0], c[:, 1])
    up = (above > 1.0) & ~is_deck
    water = (above < -0.5) & (np.abs(c[:, 1] - RIVER_Y) <= RIVER_HALF_M + 1.0) & ~is_deck
    block = np.zeros(len(faces), dtype=np.int64)
    for i, (cx, cy, hx, hy, _) in enumerate(BLOCKS):
        near = (np.abs(c[:, 0] - cx) <= hx + 1.0) & (np.abs(c[:, 1] - cy) <= hy + 1.0)
        block[up & near] = i + 1
    return np.select([is_deck, water, up], [17, 9, 6], 2), block


def make_site(root: Path, texture: np.ndarray | None = None) -> dict:
    """An ODM-like project: the mesh in odm_texturing/ (hills, flat-roofed blocks, a river channel and a bridge
    deck across it), its origin in odm_georeferencing/coords.txt, a classified LAZ in absolute UTM (points on the
    surface, 4 % of them misclassified at random, noise points above), block footprints as GeoJSON in WGS84."""
    (root / "odm_texturing").mkdir(parents=True)
    (root / "odm_georeferencing").mkdir()
    vertices, faces, is_deck = site_mesh()
    mesh = write_textured_obj(
        root / "odm_texturing" / "site.obj", vertices, faces, noise_texture(256, 3) if texture is None else texture
    )
    (root / "odm_georeferencing" / "coords.txt").write_text(f"WGS84 UTM 32N\n{OFFSET[0]:.0f} {OFFSET[1]:.0f}\n")
    cls, block = truth(vertices, faces, is_deck)
    rng = np.random.default_rng(7)
    tm = trimesh.Trimesh(vertices, faces, process=False)
    points, face_of = trimesh.sample.sample_surface(tm, 60_000, seed=11)
    codes = cls[face_of].astype(np.uint8)
    stray = rng.random(len(codes)) < 0.04  # a classifier's mistakes, scattered
    codes[stray] = rng.choice([3, 5, 9, 1], stray.sum())
    noise = np.column_stack([rng.uniform(-18, 18, (300, 2)), rng.uniform(20, 40, 300)])
    xyz = np.concatenate([points, noise])
    codes = np.concatenate([codes, np.full(300, 7, np.uint8)])
    header = laspy.LasHeader(point_format=3, version="1.4")
    header.scales = np.array([0.001, 0.001, 0.001])
    header.offsets = np.array([OFFSET[0], OFFSET[1], 0.0])
    las = laspy.LasData(header)
    las.x, las.y, las.z = xyz[:, 0] + OFFSET[0], xyz[:, 1] + OFFSET[1], xyz[:, 2]
    las.classification = codes
    laz = root / "odm_georeferencing" / "odm_georeferenced_model.laz"
    las.write(str(laz))
    to_wgs84 = Transformer.from_crs("EPSG:32632", "EPSG:4326", always_xy=True)
    features = []
    for i, (cx, cy, hx, hy, _) in enumerate(BLOCKS):
        ring = [(cx - hx, cy - hy), (cx + hx, cy - hy), (cx + hx, cy + hy), (cx - hx, cy + hy), (cx - hx, cy - hy)]
        lonlat = [list(to_wgs84.transform(x + OFFSET[0], y + OFFSET[1])) for x, y in ring]
        features.append(
            {
                "type": "Feature",
                "id": i,
                "properties": {"kind": "building"},
                "geometry": {"type": "Polygon", "coordinates": [lonlat]},
            }
        )
    footprints = root / "footprints.geojson"
    footprints.write_text(json.dumps({"type": "FeatureCollection", "features": features}))
    per_face = root / "faces.npy"
    np.save(per_face, rng.integers(1, 400, len(faces)))
    return {
        "root": root,
        "mesh": mesh,
        "laz": laz,
        "footprints": footprints,
        "faces": per_face,
        "vertices": vertices,
        "triangles": faces,
        "truth": cls,
        "block": block,
        "sampled_face": face_of,
        "sampled_code": codes[: len(face_of)],
    }
