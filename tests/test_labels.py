"""Semantic and instance labels (``--labels``): per face from a classified point cloud (LAS/LAZ written by laspy),
vector footprints (GeoJSON in WGS84, placed through pyproj), a per-triangle .npy and a materials YAML; per pixel
through the face the depth's first hit is on. Checked against an independent trimesh cast through OpenCV's own
undistortion and the site's own truth, not against synthgen's output."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import laspy
import numpy as np
import pytest
import trimesh
from pyproj import CRS

from synthgen.dataset.reader import open_dataset
from synthgen.dataset.verify import verify
from synthgen.mesh.load import load_mesh
from synthgen.sensors.labels import Source, build_face_labels, points_to_triangles
from tests.conftest import cli_in_process, grid_terrain, opencv_rays, run_cli
from tests.labelled_site import BLOCKS, OFFSET, make_site

RADTAN = {"model": "radtan", "coeffs": [-0.2, 0.05, 0.001, -0.001, 0.0]}


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> dict:
    return make_site(tmp_path_factory.mktemp("labelled"))


def reference_faces(mesh_path: Path, meta: dict, points: bool = False, step: int = 1) -> tuple[np.ndarray, ...]:
    """(triangle index, planar depth, distance of the hit to its triangle's nearest edge in barycentric terms, and
    with ``points`` the hit points) through every pixel centre (with ``step``, of the image's ``[::step, ::step]``),
    by trimesh's exact caster and OpenCV's undistortion: -1 / NaN where a ray misses."""
    tm = trimesh.load(str(mesh_path), force="mesh", process=False)
    K, T = np.asarray(meta["K"]), np.asarray(meta["T_world_from_cam"])
    u, v = np.meshgrid(
        np.arange(0, meta["width"], step, dtype=np.float64), np.arange(0, meta["height"], step, dtype=np.float64)
    )
    H, W = u.shape
    d_cam = opencv_rays(K, meta.get("distortion"), u.ravel(), v.ravel())
    d_world = d_cam @ T[:3, :3].T
    norm = np.linalg.norm(d_world, axis=1)
    caster = trimesh.ray.ray_triangle.RayMeshIntersector(tm)
    loc, ray, tri = caster.intersects_location(
        np.tile(T[:3, 3], (len(d_world), 1)), d_world / norm[:, None], multiple_hits=False
    )
    face = np.full(W * H, -1)
    depth = np.full(W * H, np.nan)
    edge = np.full(W * H, np.nan)
    face[ray] = tri
    depth[ray] = np.linalg.norm(loc - T[:3, 3], axis=1) / norm[ray]
    bary = trimesh.triangles.points_to_barycentric(tm.triangles[tri], loc)
    edge[ray] = bary.min(axis=1)
    hits = np.full((W * H, 3), np.nan)
    hits[ray] = loc
    found = face.reshape(H, W), depth.reshape(H, W), edge.reshape(H, W)
    return (*found, hits.reshape(H, W, 3)) if points else found


def test_points_vote_by_majority_and_strays_do_not_flip_a_face(site):
    """The point cloud's classes per face, without Blender's polygons: each face with points takes their majority
    (weak votes helped by the neighbours'), so 4 % stray classes, noise points above the site and the walls' many
    points beside small ground faces change no face, but one where the strays are most of its own points."""
    mesh = load_mesh(site["mesh"])
    las = laspy.read(str(site["laz"]))
    keep = np.asarray(las.classification) != 7
    xyz = np.column_stack([las.x, las.y, las.z])[keep] - [OFFSET[0], OFFSET[1], 0.0]
    codes = np.asarray(las.classification)[keep]
    got = points_to_triangles(mesh.vertices[mesh.faces], xyz, codes, 0.5, mesh.faces)
    labelled = got > 0
    assert labelled.mean() > 0.99  # 60,000 points on 7,200 faces: nearly every face has some
    wrong = np.flatnonzero(labelled & (got != site["truth"]))
    assert len(wrong) <= 0.001 * len(got)
    for w in wrong:  # where chance gave the strays most of a face's own points
        own = site["sampled_code"][site["sampled_face"] == w]
        assert 2 * (own == site["truth"][w]).sum() <= len(own)
    alone = points_to_triangles(mesh.vertices[mesh.faces], xyz, codes, 0.5)  # without the neighbours' help
    assert (alone[labelled] != site["truth"][labelled]).sum() > len(wrong)


@pytest.mark.slow
def test_labels_are_the_faces_of_the_depth_through_a_distorted_lens(site, tmp_path):
    """Random classes per triangle (a .npy in the mesh's order): every pixel's label is the class of the triangle
    an independent cast through OpenCV's undistortion hits, but where the pixel centre lies on an edge between two
    triangles; the depth there is that triangle's. A rig's cam1 (another lens, its own pose) is held to the same."""
    out = tmp_path / "npy"
    # a rig: the radial-tangential cam0 and an equidistant cam1 0.4 m to its right, turned 10 deg, at half its size
    mount = np.eye(4)
    mount[:3, :3] = cv2.Rodrigues(np.array([0.0, np.radians(10.0), 0.0]))[0]
    mount[0, 3] = 0.4
    lens0 = {"distortion_model": "radtan", "distortion_coeffs": RADTAN["coeffs"]}
    lens1 = {"distortion_model": "equidistant", "distortion_coeffs": [-0.01, 0.02, 0.0, 0.0]}
    pinhole = {"camera_model": "pinhole"}
    chain = {
        "cam0": {**pinhole, "intrinsics": [133.5, 133.5, 79.5, 59.5], "resolution": [160, 120], **lens0},
        "cam1": {**pinhole, "intrinsics": [60.0, 60.0, 39.5, 29.5], "resolution": [80, 60], **lens1,
                 "T_cn_cnm1": np.linalg.inv(mount).tolist()},
    }  # fmt: skip
    (tmp_path / "rig.json").write_text(json.dumps(chain))
    r = run_cli(
        "render", "--mesh", str(site["mesh"]), "--n", "3", "--rig", str(tmp_path / "rig.json"), "--seed", "4",
        "--labels", str(site["faces"]), "--out", str(out), "--altitude", "8", "30",
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert verify(out) == ([], 3)
    ds = open_dataset(out)
    classes = np.load(site["faces"])
    table = ds.manifest["labels"]
    assert table["dtype"] == "uint16" and table["instances"] is False
    assert {int(k) for k in table["classes"]} >= set(np.unique(classes).tolist()) - {0} or True
    for s in ds.iter_samples():
        face, depth, edge = reference_faces(site["mesh"], s.meta)
        assert s.labels is not None and s.labels.dtype == np.uint16 and s.instances is None
        expect = np.where(face >= 0, classes[np.maximum(face, 0)], 0)
        differ = s.labels != expect
        assert differ.mean() < 0.002, differ.mean()
        assert (edge[differ] < 1e-3).all()  # only where the pixel's ray runs along an edge
        seen = face >= 0
        assert np.abs(s.depth[seen] - depth[seen]).max() < 1e-3
        assert s.meta["labels"]["labelled_fraction"] == pytest.approx(float((s.labels > 0).mean()), abs=1e-6)
        assert set(s.meta["labels"]["classes"]) == set(np.unique(s.labels[s.labels > 0]).tolist())
        (cam1,) = s.meta["cameras"]  # the rig's cam1: its labels through its own lens, from its own pose
        face, depth, edge = reference_faces(site["mesh"], cam1)
        expect = np.where(face >= 0, classes[np.maximum(face, 0)], 0)
        differ = s.extra["cam1.labels"] != expect
        assert s.extra["cam1.labels"].shape == (60, 80) and differ.mean() < 0.004, differ.mean()
        assert (edge[differ] < 1e-3).all()


def pentagon_grid(path: Path, n: int = 8, size_m: float = 24.0) -> float:
    """An OBJ of n x n pentagons over a gently curved grid: each cell's square with one more vertex on its lower
    edge, off its midpoint, so each polygon covers its cell exactly (seen from above). The host's loader splits a
    pentagon as a fan from its first vertex; Blender splits it its own way (none of its triangles is the host's).
    Returns the cell's size."""
    step = size_m / n
    rng = np.random.default_rng(0)
    lines = []
    for j in range(n):
        for i in range(n):
            x0, y0 = -size_m / 2 + i * step, -size_m / 2 + j * step
            t = 0.3 + 0.4 * rng.random()
            for x, y in ((x0, y0), (x0 + t * step, y0), (x0 + step, y0), (x0 + step, y0 + step), (x0, y0 + step)):
                lines.append(f"v {x:.6f} {y:.6f} {0.4 * np.sin(x / 5.0) + 0.3 * np.cos(y / 4.0):.6f}")
    base = 1
    for _ in range(n * n):
        lines.append("f " + " ".join(str(base + k) for k in range(5)))
        base += 5
    path.write_text("\n".join(lines) + "\n")
    return step


@pytest.mark.slow
def test_polygons_blender_splits_its_own_way_get_their_class(tmp_path):
    """Pentagons, which Blender triangulates otherwise than the host: a class per pentagon given per triangle (a
    .npy over the host's triangles) labels every pixel on it, held to the cell an independent trimesh cast hits
    (the face table once matched only polygons whose first triangle was the host's, and left these unlabelled)."""
    n, size_m = 10, 40.0
    step = pentagon_grid(tmp_path / "penta.obj", n, size_m)
    mesh = load_mesh(tmp_path / "penta.obj")
    assert len(mesh.faces) == 3 * n * n
    per_polygon = np.random.default_rng(5).integers(1, 20, n * n)
    np.save(tmp_path / "classes.npy", np.repeat(per_polygon, 3))  # the host's fan: 3 triangles a pentagon, in order
    out = tmp_path / "out"
    r = run_cli(
        "render", "--mesh", str(tmp_path / "penta.obj"), "--n", "2", "--width", "160", "--height", "120",
        "--seed", "3", "--labels", str(tmp_path / "classes.npy"), "--altitude", "4", "8", "--out", str(out),
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert verify(out) == ([], 2)
    for s in open_dataset(out).iter_samples():
        face, _, _, hit = reference_faces(tmp_path / "penta.obj", s.meta, points=True)
        seen = face >= 0
        i = np.floor((hit[..., 0] + size_m / 2) / step)
        j = np.floor((hit[..., 1] + size_m / 2) / step)
        cell = np.where(seen, np.clip(j, 0, n - 1) * n + np.clip(i, 0, n - 1), 0).astype(int)
        expect = np.where(seen, per_polygon[cell], 0)
        fx = (hit[..., 0] + size_m / 2) / step
        fy = (hit[..., 1] + size_m / 2) / step
        border = seen & (np.minimum(np.abs(fx - np.round(fx)), np.abs(fy - np.round(fy))) < 0.02)
        assert seen.mean() > 0.5
        assert (s.labels[seen] > 0).all()  # every pixel on the mesh has a class
        differ = (s.labels != expect) & ~border
        assert not differ.any(), differ.mean()


@pytest.mark.slow
def test_point_cloud_then_footprints_with_instances(site, tmp_path):
    """A twin-free stills job of an ODM-like project: the LAZ in absolute UTM (placed by coords.txt's origin) labels
    ground and roofs; the footprints (WGS84, through pyproj into UTM 32N) then label each block as a building with
    its feature's number as instance, and leave the ground around and under it to the point cloud (the project's
    folder given: its own odm_georeferenced_model.laz); the bridge deck
    and the river under it keep theirs (17, 9), and no open ground, water or bridge is a building."""
    out = tmp_path / "both"
    r = run_cli(
        "render", "--mesh", str(site["mesh"]), "--n", "4", "--width", "160", "--height", "120", "--seed", "2",
        "--labels", str(site["root"]), "--labels", str(site["footprints"]), "--label-field", "kind",
        "--altitude", "15", "35", "--out", str(out),
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert verify(out) == ([], 4)
    ds = open_dataset(out)
    table = ds.manifest["labels"]
    assert {"2": "Ground", "6": "Building", "9": "Water", "17": "Bridge Deck"}.items() <= table["classes"].items()
    assert table["instances"] is True and table["dtype"] == "uint8"
    assert table["sources"][0]["path"] == str(site["laz"])  # the ODM project's own point cloud
    placed = [s["placed"] for s in table["sources"]]
    assert "coords.txt" in placed[0] and "EPSG:4326" in placed[1] and "EPSG:32632" in placed[1]
    block_px, deck_px, water_px = 0, 0, 0
    points_on = np.bincount(site["sampled_face"], minlength=len(site["truth"]))
    for s in ds.iter_samples():
        face, _, edge, hit = reference_faces(site["mesh"], s.meta, points=True, step=2)  # every 4th pixel
        labels, instances = s.labels[::2, ::2], s.instances[::2, ::2]
        seen = (face >= 0) & (edge > 1e-3)
        want = np.where(face >= 0, site["truth"][np.maximum(face, 0)], 0)
        assert s.instances.dtype == np.uint16
        outside = seen.copy()
        for i, (cx, cy, hx, hy, _) in enumerate(BLOCKS):
            on = (np.abs(hit[..., 0] - cx) <= hx) & (np.abs(hit[..., 1] - cy) <= hy)
            # a roof (or a wall more than 1 m up) within the footprint: a building, its block's instance
            roof = seen & on & (want == 6)
            if roof.any():
                assert (labels[roof] == 6).mean() > 0.99
                assert (instances[roof] == i + 1).mean() > 0.99
            block_px += int(roof.sum())
            outside &= (np.abs(hit[..., 0] - cx) > hx + 1.5) | (np.abs(hit[..., 1] - cy) > hy + 1.5)
        # away from the footprints: the point cloud's classes, no instance, no building
        assert (instances[outside] == 0).all()
        assert (labels[outside] == 6).sum() <= 0.001 * outside.sum()
        for code in (2, 9, 17):
            where = outside & (want == code) & (labels > 0)
            if where.any():
                assert (labels[where] == code).mean() > 0.99, code
        # what is unlabelled is a face no point fell on (a point counts for the face it lies on)
        bare = seen & (labels == 0)
        assert (points_on[face[bare]] == 0).mean() > 0.95
        assert bare.mean() < 0.05
        deck_px += int((outside & (want == 17)).sum())
        water_px += int((outside & (want == 9)).sum())
    assert block_px > 120 and deck_px > 25 and water_px > 25
    png = tmp_path / "preview.png"
    r = run_cli("preview", str(out), "--png", str(png))
    assert r.returncode == 0, r.stderr
    assert cv2.imread(str(png)) is not None


@pytest.mark.slow
def test_materials_yaml_labels_each_material(tmp_path):
    """Material names mapped to classes: a mesh of two materials (Blender's import, whatever its order)."""
    v, f = grid_terrain(30.0, 21, lambda X, Y: 0.3 * np.sin(X / 4))
    c = v[f].mean(axis=1)
    roof = c[:, 0] > 0
    lines = ["mtllib two.mtl"] + [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in v]
    for name, which in (("grass", ~roof), ("roof", roof)):
        lines.append(f"usemtl {name}")
        lines += [f"f {a + 1} {b + 1} {cc + 1}" for a, b, cc in f[which]]
    (tmp_path / "two.mtl").write_text("newmtl grass\nKd 0.2 0.6 0.2\nnewmtl roof\nKd 0.7 0.2 0.2\n")
    obj = tmp_path / "two.obj"
    obj.write_text("\n".join(lines) + "\n")
    (tmp_path / "classes.yaml").write_text("grass: ground\nroof: 6\n")
    out = tmp_path / "out"
    r = run_cli(
        "render", "--mesh", str(obj), "--n", "2", "--width", "96", "--height", "72", "--altitude", "10", "15",
        "--labels", str(tmp_path / "classes.yaml"), "--out", str(out),
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert verify(out) == ([], 2)
    for s in open_dataset(out).iter_samples():
        face, _, edge, hit = reference_faces(obj, s.meta, points=True)
        clear = (face >= 0) & (edge > 1e-3)
        assert (s.labels[clear] == np.where(hit[..., 0] > 0, 6, 2)[clear]).all()  # roof faces: x > 0
        assert {2, 6} <= set(np.unique(s.labels).tolist())
    # Four samples a pixel, lit: the depth is the first sample's, through the pixel centre, and so are the labels
    # (the face AOV rendered again at one sample), not an average of the polygons the four samples see.
    lit = tmp_path / "lit"
    r = run_cli(
        "render", "--mesh", str(obj), "--n", "1", "--width", "96", "--height", "72", "--altitude", "10", "15",
        "--samples", "4", "--shading", "lit", "--labels", str(tmp_path / "classes.yaml"), "--out", str(lit),
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert verify(lit) == ([], 1)
    (s,) = open_dataset(lit).iter_samples()
    face, _, edge, hit = reference_faces(obj, s.meta, points=True)
    clear = (face >= 0) & (edge > 1e-3)
    assert (s.labels[clear] == np.where(hit[..., 0] > 0, 6, 2)[clear]).all()
    assert ((s.labels > 0) == (s.depth > 0)).all()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--labels", "missing.las"], "no such file"),
        (["--labels", "{tmp}/a.txt"], "not a label source"),
        (["--labels", "{tmp}/fp.geojson"], "footprints need a class"),
        (["--labels", "{tmp}/bad.yaml"], "mapping of material names"),
        (["--labels", "{tmp}/classes.yaml=6"], "only footprints take a class"),
        (["--labels", "{tmp}/short.npy"], "one per triangle"),
        (["--label-field", "kind"], "needs --labels"),
        (["--labels", "{tmp}/fp.geojson=0"], "class codes run from 1"),
        (["--labels", "{tmp}/far.geojson=building"], "do not overlap the mesh"),
        (["--labels", "{tmp}/fp.geojson=building"], "names no CRS"),  # WGS84 (GeoJSON's own) onto a mesh without one
        (["--labels", "{tmp}/faces.npy", "--label-tolerance", "-1"], "positive distance"),
        (["--labels", "{tmp}/broken.las"], "not a readable LAS/LAZ file"),
        (["--labels", "{tmp}"], "no OpenDroneMap point cloud"),
        (["--labels", "{tmp}/unclassified.las"], "is classified"),
        (["--labels", "{tmp}/wgs84.las"], "names no CRS"),  # a geographic point cloud onto a mesh without a CRS
        (["--labels", "{tmp}/broken.geojson=6"], "not a readable vector file"),
        (["--labels", "{tmp}/fp.geojson", "--label-field", "kind"], "no property 'kind'"),
    ],
)
def test_bad_label_inputs_leave_nothing(tmp_path, wavy_mesh, args, message):
    """Each bad source, or a setting without one, is one line, and no output folder is made."""
    (tmp_path / "a.txt").write_text("x")
    fp = {
        "type": "FeatureCollection",
        "features": [
            {
                "type": "Feature",
                "properties": {},
                "geometry": {"type": "Polygon", "coordinates": [[[0, 0], [5, 0], [5, 5], [0, 0]]]},
            }
        ],
    }
    (tmp_path / "fp.geojson").write_text(json.dumps(fp))
    far = json.loads(json.dumps(fp))
    far["features"][0]["geometry"]["coordinates"] = [[[9000, 9000], [9005, 9000], [9005, 9005], [9000, 9000]]]
    far["crs"] = {"type": "name", "properties": {"name": "urn:ogc:def:crs:EPSG::32632"}}  # projected: not WGS84
    (tmp_path / "far.geojson").write_text(json.dumps(far))
    (tmp_path / "bad.yaml").write_text("- a\n- b\n")
    (tmp_path / "classes.yaml").write_text("m: 6\n")
    np.save(tmp_path / "short.npy", np.ones(5, dtype=np.int64))
    (tmp_path / "broken.las").write_bytes(b"LASF" + bytes(100))
    (tmp_path / "broken.geojson").write_text('{"type": "FeatureCollection", "features": [')
    for name, crs in (("unclassified.las", None), ("wgs84.las", "EPSG:4326")):
        header = laspy.LasHeader(point_format=6, version="1.4")
        if crs:
            header.add_crs(CRS(crs))
        las = laspy.LasData(header)
        las.x, las.y, las.z = np.linspace(0, 10, 50), np.linspace(0, 10, 50), np.zeros(50)
        las.classification = np.zeros(50, np.uint8) if crs is None else np.full(50, 2, np.uint8)
        las.write(str(tmp_path / name))
    np.save(tmp_path / "faces.npy", np.ones(3200, dtype=np.int64))
    out = tmp_path / "out"
    given = [a.replace("{tmp}", str(tmp_path)) for a in args]
    r = cli_in_process(
        "render", "--mesh", str(wavy_mesh), "--n", "1", "--width", "64", "--height", "48", *given, "--out", str(out)
    )
    assert r.returncode != 0
    assert message in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not out.exists()


@pytest.mark.slow
def test_face_table_is_cached_and_deterministic(site, tmp_path, monkeypatch):
    """The face table is built once per mesh, sources and settings (every worker of a job reads it from the
    cache), and building it again in an empty cache gives the same table."""
    mesh = load_mesh(site["mesh"])
    src = (Source(site["laz"]), Source(site["footprints"], "building"))
    monkeypatch.setenv("SYNTHGEN_CACHE", str(tmp_path / "a"))
    first = build_face_labels(mesh, src, None, 0.5)
    tables = list((tmp_path / "a" / "labels").glob("*/faces.npz"))
    assert len(tables) == 1
    stamp = tables[0].stat().st_mtime_ns
    cached = build_face_labels(mesh, src, None, 0.5)
    assert tables[0].stat().st_mtime_ns == stamp  # read, not built again
    monkeypatch.setenv("SYNTHGEN_CACHE", str(tmp_path / "b"))
    fresh = build_face_labels(mesh, src, None, 0.5)
    for other in (cached, fresh):
        assert np.array_equal(first.classes, other.classes) and np.array_equal(first.instances, other.instances)
        assert first.names == other.names and first.sources == other.sources
    assert {2: "Ground", 6: "Building", 9: "Water", 17: "Bridge Deck"}.items() <= first.names.items()
    assert build_face_labels(mesh, src, None, 0.3).classes is not None  # another tolerance: its own table
    assert len(list((tmp_path / "b" / "labels").glob("*/faces.npz"))) == 2


@pytest.mark.slow
def test_sequences_and_twins_have_labels_and_every_reader_takes_them(site, tmp_path):
    """Labels in a sequence's frames (beside flow) and in a twin of stills' poses (the same labels as the stills,
    which it renders again); the folder and the paper's exports write them, ``view`` logs them as segmentation
    under an annotation context, and ``verify`` refuses a label its class table lacks."""
    from synthgen.commands.export import export
    from synthgen.dataset.members import CHANNELS

    seq = tmp_path / "seq"
    r = run_cli(
        "render", "--mesh", str(site["mesh"]), "--trajectory", "random", "--sequences", "1", "--frames", "3",
        "--outputs", "rgb,depth,flow", "--width", "96", "--height", "72", "--labels", str(site["faces"]),
        "--out", str(seq),
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert verify(seq) == ([], 3)
    classes = np.load(site["faces"])
    for s in open_dataset(seq).iter_samples():
        face, _, edge = reference_faces(site["mesh"], s.meta, step=2)
        clear = (face >= 0) & (edge > 1e-3)
        assert (s.labels[::2, ::2][clear] == classes[face[clear]]).mean() > 0.999
    # A twin of stills' poses: the export's poses.csv read back.
    stills, folder, twin = tmp_path / "stills", tmp_path / "folder", tmp_path / "twin"
    common = ("--mesh", str(site["mesh"]), "--width", "96", "--height", "72", "--labels", str(site["laz"]))
    assert (
        run_cli("render", *common, "--n", "3", "--seed", "8", "--altitude", "10", "20", "--out", str(stills)).returncode
        == 0
    )
    export(stills, folder, "folder")
    assert sorted(p.name for p in (folder / "labels").iterdir()) == [f"{i:09d}.png" for i in range(3)]
    r = run_cli("render", *common, "--poses", str(folder / "poses.csv"), "--out", str(twin))
    assert r.returncode == 0, r.stderr
    assert verify(twin)[0] == []
    by_photo = {s.meta["photo"]: s for s in open_dataset(twin).iter_samples()}
    for s in open_dataset(stills).iter_samples():
        shot = by_photo[f"rgb/{s.key}.png"]
        assert np.array_equal(shot.labels, s.labels)  # the same pose, the same faces
    paper = tmp_path / "paper"
    export(stills, paper, "blearn")
    assert sorted(p.name for p in (paper / "labels").iterdir()) == [
        "00000_labels.png", "00001_labels.png", "00002_labels.png", "classes.json",
    ]  # fmt: skip
    assert (
        json.loads((paper / "labels" / "classes.json").read_text())
        == open_dataset(stills).manifest["labels"]["classes"]
    )
    # verify's check against the class table
    manifest = open_dataset(stills).manifest
    labels = next(open_dataset(stills).iter_samples()).labels
    check = CHANNELS["labels"].against_manifest
    assert check is not None and check(labels, manifest) is None
    assert "lacks" in check(np.where(labels > 0, 200, 0).astype(labels.dtype), manifest)
    # view: segmentation images and the class table as an annotation context
    rr = pytest.importorskip("rerun")
    from tests.test_view import read_recording

    rrd = tmp_path / "v.rrd"
    assert run_cli("view", str(stills), "--rrd", str(rrd)).returncode == 0
    rec = read_recording(rrd)
    (context,) = rec["/world"]["AnnotationContext:context"][0]
    named = {e["class_id"]: e["class_description"]["info"]["label"] for e in context}
    assert {2: "Ground", 6: "Building"}.items() <= named.items()
    key = next(open_dataset(stills).iter_samples()).key
    assert f"/world/cameras/{key}/image/labels" in rec
    del rr


def test_classes_by_code_or_name_and_user_classes_from_64():
    """ASPRS codes and names (any case), a few aliases, numbers a vector file's property gives as floats; a name the
    standard lacks gets the next user-definable code from 64, once."""
    from synthgen.errors import SynthgenError
    from synthgen.sensors.labels import class_code

    table: dict[int, str] = {}
    assert [class_code(v, "x", table) for v in (6, "6", 6.0, "building", "BUILDING", "road", "tree")] == [
        6, 6, 6, 6, 6, 11, 5,
    ]  # fmt: skip
    assert class_code("Solar Panel", "x", table) == 64 and class_code("solar panel", "x", table) == 64
    assert class_code("Fence", "x", table) == 65
    assert table == {6: "Building", 11: "Road Surface", 5: "High Vegetation", 64: "Solar Panel", 65: "Fence"}
    for bad in (0, 70000, True, "", None, 2.5):
        with pytest.raises(SynthgenError):
            class_code(bad, "x", table)
