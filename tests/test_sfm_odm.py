"""An OpenDroneMap project written as ODM lays it out (opensfm/reconstruction.json topocentric,
opensfm/geocoords_transformation.txt, odm_georeferencing/coords.txt) over a terrain mesh in each
convention the textured model may use: the sparse points pick the right one, or none fits."""

from __future__ import annotations

import numpy as np
import pytest

from synthgen.errors import SynthgenError
from synthgen.mesh.raycast import RayCaster
from synthgen.poses.sfm import read_poses
from tests.conftest import grid_terrain, wavy
from tests.sfm_writers import assert_same_pose, random_poses
from tests.test_sfm_readers import OPENSFM_CAMERAS, write_opensfm

EAST, NORTH = 465_000.0, 5_247_000.0  # coords.txt
GAMMA = np.radians(0.8)  # grid convergence
K_UTM = 0.99962  # UTM point scale, horizontal only
ROT = np.array([[np.cos(GAMMA), -np.sin(GAMMA), 0], [np.sin(GAMMA), np.cos(GAMMA), 0], [0, 0, 1.0]])
A = ROT @ np.diag([K_UTM, K_UTM, 1.0])  # topocentric -> UTM, as export_geocoords' columns are
B = np.array([EAST + 37.25, NORTH - 21.5, 412.0])  # where the topocentric origin lands in UTM


@pytest.fixture(scope="module")
def terrain():
    v, f = grid_terrain(200.0, 41, wavy)
    return v, f, RayCaster(v, f)


def surface_points(v, f, n, seed):
    """Points on the mesh's triangles (random barycentric), inside its middle."""
    rng = np.random.default_rng(seed)
    tri = v[f[rng.integers(0, len(f), n)]]
    w = rng.dirichlet([1, 1, 1], n)
    pts = np.einsum("ni,nij->nj", w, tri)
    return pts[np.abs(pts[:, :2]).max(1) < 90]


def write_project(d, world_from_topo_b, mesh_points, poses):
    """The project whose mesh frame is world = A x + world_from_topo_b; poses and points given in the mesh frame."""
    (d / "opensfm").mkdir(parents=True)
    (d / "odm_georeferencing").mkdir()
    (d / "images").mkdir()
    (d / "odm_georeferencing" / "coords.txt").write_text(f"WGS84 UTM 32N\n{EAST:.0f} {NORTH:.0f}\n")
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = A, B
    (d / "opensfm" / "geocoords_transformation.txt").write_text("\n".join(" ".join(map(str, r)) for r in M) + "\n")
    Ainv = np.linalg.inv(A)
    topo_points = (mesh_points - world_from_topo_b) @ Ainv.T
    topo_poses = []
    for T in poses:  # the camera that, moved by A (rotation ROT) and the offset, is T
        P = np.eye(4)
        P[:3, :3] = ROT.T @ T[:3, :3]
        P[:3, 3] = Ainv @ (T[:3, 3] - world_from_topo_b)
        topo_poses.append(P)
    names = [f"DJI_{i:04d}.JPG" for i in range(len(poses))]
    write_opensfm(d / "opensfm" / "reconstruction.json", topo_poses, names, OPENSFM_CAMERAS, topo_points.tolist())
    (d / "images" / names[0]).write_bytes(b"jpeg")
    return names


@pytest.mark.parametrize("convention", ["coords", "origin"])
def test_the_sparse_points_choose_the_frame(tmp_path, terrain, capsys, convention):
    v, f, caster = terrain
    b = B - [EAST, NORTH, 0.0] if convention == "coords" else np.zeros(3)
    poses = random_poses(7, 5)
    names = write_project(tmp_path, b, surface_points(v, f, 400, 1), poses)
    rec = read_poses(tmp_path, caster)
    err = capsys.readouterr().err
    chosen = "coords.txt" if convention == "coords" else "transformation's origin"
    assert "using UTM minus" in err and chosen in err.splitlines()[-1]
    if convention == "coords":  # the topocentric frame is 412 m below this mesh
        assert "reconstruction.json as written: 0%" in err
    else:  # 0.8 degrees and 0.04 % apart: the points still tell
        assert "reconstruction.json as written: " in err
    assert [s.name for s in rec.shots] == names
    assert rec.shots[0].image == tmp_path / "images" / names[0] and rec.shots[1].image is None
    for shot, T in zip(rec.shots, poses):
        assert_same_pose(shot.T_world_from_cam, T)
    assert len(rec.points) > 300


def test_a_recentred_mesh_fits_through_its_offset(tmp_path, terrain):
    """The mesh loaded recentred (world = local + offset): the same project fits through mesh_offset."""
    v, f, _ = terrain
    offset = np.array([EAST, NORTH, 0.0])
    # a mesh whose file holds absolute UTM, recentred by offset as synthgen loads it
    poses = random_poses(8, 3, centre=(EAST, NORTH, 80.0))
    write_project(tmp_path, B, surface_points(v, f, 300, 2) + offset, poses)
    rec = read_poses(tmp_path, RayCaster(v, f), mesh_offset=offset)
    for shot, T in zip(rec.shots, poses):
        assert_same_pose(shot.T_world_from_cam, T)


def test_points_fitting_no_frame_are_refused_with_the_figures(tmp_path, terrain):
    v, f, caster = terrain
    points = surface_points(v, f, 300, 3) + [0.0, 0.0, 25.0]  # 25 m above the surface in every frame
    write_project(tmp_path, B - [EAST, NORTH, 0.0], points, random_poses(9, 2))
    with pytest.raises(
        SynthgenError,
        match=r"does not fit the mesh in any frame .*coords.txt: 0% of \d+ sparse points "
        r"within 1 m of the mesh \(median \|dz\| 2\d\.\d\d m",
    ) as err:
        read_poses(tmp_path, caster)
    assert "\n" not in str(err.value)
    with pytest.raises(SynthgenError, match="may be in 4 frames .*give the mesh"):
        read_poses(tmp_path)


def test_undistorted_reconstruction_when_only_it_exists(tmp_path, terrain):
    v, f, caster = terrain
    poses = random_poses(10, 2)
    names = write_project(tmp_path, B - [EAST, NORTH, 0.0], surface_points(v, f, 200, 4), poses)
    undistorted = tmp_path / "opensfm" / "undistorted"
    (undistorted / "images").mkdir(parents=True)
    (tmp_path / "opensfm" / "reconstruction.json").rename(undistorted / "reconstruction.json")
    (undistorted / "images" / f"{names[1]}.tif").write_bytes(b"tif")
    rec = read_poses(tmp_path / "opensfm" / "undistorted" / "reconstruction.json", caster)
    assert "undistorted" in rec.source and rec.shots[1].image == undistorted / "images" / f"{names[1]}.tif"
    for shot, T in zip(rec.shots, poses):
        assert_same_pose(shot.T_world_from_cam, T)


def test_an_empty_images_folder_gives_way_to_the_undistorted_photos(tmp_path, terrain):
    """A project whose images/ was emptied (ODM's --optimize-disk-space, or photos moved away) but whose
    undistorted photos are there: the twin takes the undistorted reconstruction and its photos, not the
    original with none."""
    v, f, caster = terrain
    poses = random_poses(12, 2)
    names = write_project(tmp_path, B - [EAST, NORTH, 0.0], surface_points(v, f, 200, 5), poses)
    (tmp_path / "images" / names[0]).unlink()  # images/ stays, empty
    undistorted = tmp_path / "opensfm" / "undistorted"
    (undistorted / "images").mkdir(parents=True)
    (undistorted / "reconstruction.json").write_bytes((tmp_path / "opensfm" / "reconstruction.json").read_bytes())
    for name in names:
        (undistorted / "images" / f"{name}.tif").write_bytes(b"tif")
    rec = read_poses(tmp_path, caster)
    assert "undistorted" in rec.source, rec.source
    assert [s.image for s in rec.shots] == [undistorted / "images" / f"{n}.tif" for n in names]
    for shot, T in zip(rec.shots, poses):
        assert_same_pose(shot.T_world_from_cam, T)
    (tmp_path / "images" / names[1]).write_bytes(b"jpeg")  # with a photo in images/, the original wins again
    assert "undistorted" not in read_poses(tmp_path, caster).source


def test_current_odm_layout(tmp_path, terrain, capsys):
    """Current ODM: reconstruction.json already in the coords.txt frame, reconstruction.topocentric.json
    beside it. Without the transformation the written one is all there is; with it, the topocentric
    poses are moved by it here (rotations orthonormal), and the frame 'as written' is not offered."""
    v, f, caster = terrain
    poses = random_poses(11, 3)
    points = surface_points(v, f, 300, 5)
    names = write_project(tmp_path, B - [EAST, NORTH, 0.0], points, poses)
    opensfm = tmp_path / "opensfm"
    (opensfm / "reconstruction.json").rename(opensfm / "reconstruction.topocentric.json")
    write_opensfm(opensfm / "reconstruction.json", poses, names, OPENSFM_CAMERAS, points.tolist())
    rec = read_poses(tmp_path, caster)
    assert "reconstruction.topocentric.json" in rec.source and "as written" not in capsys.readouterr().err
    for shot, T in zip(rec.shots, poses):
        assert_same_pose(shot.T_world_from_cam, T)
    (opensfm / "geocoords_transformation.txt").unlink()
    rec = read_poses(tmp_path, caster)
    assert "using opensfm/reconstruction.json as written" in capsys.readouterr().err
    for shot, T in zip(rec.shots, poses):
        assert_same_pose(shot.T_world_from_cam, T)
    with pytest.raises(SynthgenError, match="topocentric.json as written: 0% of"):  # named, it is what is read
        read_poses(opensfm / "reconstruction.topocentric.json", caster)
