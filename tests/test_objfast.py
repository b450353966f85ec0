"""The lean OBJ reader gives trimesh's triangles (and the OBJ specification's where trimesh reads relative indices
wrongly), and hands anything unusual back to trimesh."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from synthgen.mesh.objfast import read_triangles

VERTS = "v 0 0 0\nv 1 0 0.5\nv 1 1 0\nv 0 1 1\nv 5 5 5\n"  # the last one is used by no face


@pytest.mark.parametrize(
    "faces",
    [
        "f 1 2 3\nf 1 3 4\n",
        "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nf 1/1 2/2 3/3\nf 1/1 3/3 4/4\n",
        "vn 0 0 1\nf 1//1 2//1 3//1\nf 1//1 3//1 4//1\n",
        "vt 0 0\nvn 0 0 1\nusemtl a\nf 1/1/1 2/1/1 3/1/1\ns off\nf 1/1/1 3/1/1 4/1/1\n",
    ],
)
def test_same_triangles_as_trimesh(tmp_path, faces):
    path = tmp_path / "m.obj"
    path.write_text("# exported\no site\n" + VERTS + faces)
    v, f = read_triangles(path)
    ref = trimesh.load(str(path), force="mesh", process=False, skip_materials=True)
    np.testing.assert_array_equal(v[f], np.asarray(ref.vertices)[np.asarray(ref.faces)])
    assert len(v) == 4  # the unused vertex is dropped


def test_vertex_colours_are_ignored(tmp_path):
    path = tmp_path / "c.obj"
    path.write_text("v 0 0 0 1 0 0\nv 1 0 0 0 1 0\nv 0 1 0 0 0 1\nf 1 2 3\n")
    v, f = read_triangles(path)
    np.testing.assert_array_equal(v, [[0, 0, 0], [1, 0, 0], [0, 1, 0]])


def test_relative_indices_count_back_from_their_line(tmp_path):
    """The OBJ specification: "-1 references the last vertex defined" (at that line). Vertices defined
    between faces (as streaming exporters write them) move what a relative index means; trimesh 5.2
    counts from the file's last vertex instead, and got both faces below as the second one."""
    path = tmp_path / "r.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -2 -1\nv 1 1 0\nf -3 -2 -1\nv 2 2 2\nf 1 -3 -1\n")
    v, f = read_triangles(path)
    expected = [
        [[0, 0, 0], [1, 0, 0], [0, 1, 0]],  # vertices 1 2 3
        [[1, 0, 0], [0, 1, 0], [1, 1, 0]],  # 2 3 4: three back from the line after vertex 4
        [[0, 0, 0], [0, 1, 0], [2, 2, 2]],  # 1 3 5
    ]
    np.testing.assert_array_equal(v[f], expected)


def test_polygons_with_relative_indices_split_as_trimesh_splits_polygons(tmp_path):
    path = tmp_path / "q.obj"
    quad, pentagon = "f -5 -4 -3 -2\n", "v 2 0 1\nf -6 -5 -4 -3 -1\n"  # 1 2 3 4, then 1 2 3 4 6
    path.write_text(VERTS + quad + pentagon)
    v, f = read_triangles(path)
    positive = tmp_path / "positive.obj"
    positive.write_text(VERTS + "f 1 2 3 4\nv 2 0 1\nf 1 2 3 4 6\n")
    ref = trimesh.load(str(positive), force="mesh", process=False, skip_materials=True)
    np.testing.assert_array_equal(v[f], np.asarray(ref.vertices)[np.asarray(ref.faces)])


@pytest.mark.parametrize(
    "body",
    [
        "  v 0 0 0\n  v 1 0 0\n  v 0 1 0\nf 1 2 3\n",  # indented vertices
        VERTS + "f 1 2 3 4\n",  # a quad
        VERTS + "f 1 2 3\nf 1/1 3/1 4/1\nvt 0 0\n",  # mixed forms
        "v 0 0 0\n",  # no faces
        VERTS + "f 1 2 -9\n",  # a relative index before the first vertex
        VERTS + "f 1 2\n",  # a face of two corners
    ],
)
def test_unusual_files_go_to_trimesh(tmp_path, body):
    path = tmp_path / "u.obj"
    path.write_text(body)
    assert read_triangles(path) is None


def test_the_host_mesh_of_a_file_with_relative_indices(tmp_path):
    """What the pose checks and depth references cast against: the specification's triangles."""
    from synthgen.mesh.load import load_mesh

    path = tmp_path / "r.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -2 -1\nv 1 1 0\nf -3 -2 -1\n")
    mesh = load_mesh(path)
    world = mesh.vertices[mesh.faces] + mesh.offset
    np.testing.assert_allclose(world, [[[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[1, 0, 0], [0, 1, 0], [1, 1, 0]]])
