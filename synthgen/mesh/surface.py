"""What a mesh looks like under baked shading, read on the host: each triangle's corners, UVs and material, each
material's texture or colour, and the vertex colours, for the host renderer (``synthgen.render.host``).

The look is read as Blender's importers and synthgen's baked materials make it (``synthgen.blender.worker``):

- OBJ + MTL: a material's ``map_Kd`` image is its colour, else its ``Kd`` (linear, as Blender's importer puts it
  into Base Color), else Blender's default grey 0.8; a ``map_Kd`` image that cannot be read shows neutral grey
  0.5 (the worker's ``GREY``), with a warning. Corners without a ``vt`` have UV (0, 0), as in Blender.
- PLY: its vertex colours (8-bit sRGB, turned linear per vertex as Blender's importer does), else grey 0.8.

Coordinates are the file's, turned by ``local_from_file`` (the matrix that takes what Blender imports to the
job's local frame, ``SceneSpec.local_from_file``), in float64. An OBJ's geometry is parsed once and kept in the
cache (``synthgen.mesh.cache``, by the file's sha256 and the matrix); its materials and textures are read each
time, so an edited MTL or texture shows at once.
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from synthgen.errors import SynthgenError
from synthgen.files import file_sha256, publish, temp_name
from synthgen.mesh import obj
from synthgen.mesh.cache import cache_dir
from synthgen.mesh.texels import obj_indices

DEFAULT_LINEAR = (0.8, 0.8, 0.8)  # a Principled BSDF's Base Color when nothing sets it
MISSING_LINEAR = (0.5, 0.5, 0.5)  # a texture Blender could not load (the worker's GREY)
HOST_FORMATS = (".obj", ".ply", ".gltf", ".glb")  # what the host renderer reads (FBX and .blend: Cycles)
SURFACE_VERSION = 1  # of the cached geometry: bump when its parse changes


def srgb_to_linear(v: np.ndarray) -> np.ndarray:
    """The sRGB transfer function's inverse (IEC 61966-2-1), on values in 0..1, in the input's float type."""
    v = np.asarray(v)
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4).astype(v.dtype)


@dataclass(frozen=True)
class Material:
    """One material's colour: a texture (where its texels sit in ``Surface.texels``), else a colour."""

    name: str
    texture: tuple[int, int, int] | None = None  # (first texel, width, height) in ``Surface.texels``
    colour_linear: tuple[float, float, float] = DEFAULT_LINEAR
    wrap: str = "repeat"  # the texture's extension past 0..1, one of WRAPS (Blender's REPEAT, EXTEND, MIRROR)


@dataclass(frozen=True)
class Surface:
    """Triangles in the local frame with what colours them."""

    vertices: np.ndarray  # (V, 3) float64, local frame
    faces: np.ndarray  # (F, 3) int64 into ``vertices``
    uv: np.ndarray  # (F, 3, 2) float32 (0 where a corner has none)
    material: np.ndarray  # (F,) int64, index into ``materials``
    materials: tuple[Material, ...]
    # Every texture's 8-bit sRGB texels, one image after another, each with its rows from the top as files
    # store them: (P, 3) uint8
    texels: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.uint8))
    vertex_colour_linear: np.ndarray | None = None  # (F, 3, 3) float32 per corner; only where no material colours
    warnings: list[str] = field(default_factory=list)

    @property
    def triangles(self) -> int:
        return len(self.faces)


def _apply(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    M = np.asarray(matrix, dtype=np.float64)
    return points @ M[:3, :3].T + M[:3, 3]


def _image_size(path: Path) -> tuple[int, int]:
    """(width, height) of an 8-bit image from its header; a deeper one is refused (Cycles would read it as linear
    float, which the host renderer does not reproduce)."""
    from PIL import Image

    with Image.open(path) as im:
        if im.mode.startswith("I") or im.mode == "F":
            raise SynthgenError(
                f"texture {path} is a {im.mode} image: --renderer host reads 8-bit textures (render it with cycles)"
            )
        return int(im.size[0]), int(im.size[1])


def _read_into(path: Path, out: np.ndarray) -> None:
    """An image's RGB bytes into ``out`` (width x height rows of 3)."""
    from PIL import Image

    with Image.open(path) as im:
        out[:] = np.asarray(im.convert("RGB"), dtype=np.uint8).reshape(-1, 3)


def _mtl_colours(mats: obj.ObjMaterials) -> dict[str, tuple[float, float, float]]:
    """Each material's ``Kd`` (the last one given), as Blender's importer reads it."""
    out: dict[str, tuple[float, float, float]] = {}
    for lib in mats.libraries:
        for line in lib.lines:
            parts = line.text.split()
            if line.material is not None and len(parts) >= 4 and parts[0] == "Kd":
                try:
                    out[line.material] = (float(parts[1]), float(parts[2]), float(parts[3]))
                except ValueError:
                    continue
    return out


def _obj_geometry(path: Path, local_from_file: np.ndarray) -> tuple[np.ndarray, ...]:
    """(vertices (V, 3) local, faces (F, 3), uv (F, 3, 2) float32, material (F,), material names in their order
    of first use) of an OBJ, parsed once and kept in the cache by the file's sha256 and the matrix: every later
    job and worker on the mesh loads it in a fraction of the parse."""
    d = cache_dir("surface", file_sha256(path), np.asarray(local_from_file).round(12).tolist(), SURFACE_VERSION)
    kept = d / "geometry.npz"
    if kept.exists():
        with np.load(kept) as z:
            return z["vertices"], z["faces"], z["uv"], z["material"], z["names"]
    read = obj_indices(path)
    positions, texcoords, v_idx, t_idx, mtl = read.positions, read.texcoords, read.v_idx, read.t_idx, read.material
    ok = (v_idx >= 0).all(axis=1) & (v_idx < len(positions)).all(axis=1)
    v_idx, t_idx, mtl = v_idx[ok], t_idx[ok], mtl[ok]
    vertices = _apply(local_from_file, positions)
    uv = np.zeros((len(t_idx), 3, 2), dtype=np.float32)
    has = (t_idx >= 0) & (t_idx < len(texcoords))
    if len(texcoords):
        uv[has] = texcoords[t_idx[has]]
    names = np.array(read.materials, dtype=str)
    tmp = temp_name(kept)
    try:
        with open(tmp, "wb") as f:
            np.savez(f, vertices=vertices, faces=v_idx, uv=uv, material=mtl, names=names)
        publish(tmp, kept)
    except OSError:  # a read-only cache: parse again next time
        tmp.unlink(missing_ok=True)
    return vertices, v_idx, uv, mtl, names


def obj_surface(path: Path, local_from_file: np.ndarray) -> Surface:
    """An OBJ's look (see the module's docstring)."""
    vertices, v_idx, uv, mtl, names = _obj_geometry(path, local_from_file)
    scanned = obj.scan_obj(path)
    textures = {t.material: t for t in scanned.textures if t.key.lower() == "map_kd"}
    colours = _mtl_colours(scanned)
    notes: list[str] = []
    materials: list[Material] = []
    found: list[tuple[int, Path, int, int]] = []  # (material, image, width, height)
    for k, name in enumerate(str(n) for n in names):
        ref = textures.get(name)
        size = None
        if ref is not None and ref.path is not None:
            try:
                size = _image_size(ref.path)
            except (OSError, ValueError) as exc:
                notes.append(f"material {name!r}: texture {ref.raw!r} could not be loaded ({exc}); shown neutral grey")
        elif ref is not None:
            notes.append(f"material {name!r}: texture {ref.raw!r} could not be loaded (not found); shown neutral grey")
        if ref is None:
            materials.append(Material(name, None, colours.get(name, DEFAULT_LINEAR)))
        elif size is None:
            materials.append(Material(name, None, MISSING_LINEAR))
        else:
            assert ref.path is not None
            found.append((k, ref.path, *size))
            materials.append(Material(name))
    texels = np.empty((sum(w * h for *_, w, h in found), 3), dtype=np.uint8)  # one buffer: no copy at its peak
    at = 0
    for k, image, w, h in found:
        _read_into(image, texels[at : at + w * h])
        materials[k] = Material(materials[k].name, (at, w, h))
        at += w * h
    return Surface(vertices, v_idx, uv, mtl, tuple(materials), texels, None, notes)


def ply_surface(path: Path, local_from_file: np.ndarray) -> Surface:
    """A PLY's look: its vertex colours (sRGB bytes, linear per vertex), else grey."""
    import trimesh

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        loaded = trimesh.load(str(path), process=False, force="mesh", skip_materials=True)  # colours, not UVs
    vertices = np.asarray(getattr(loaded, "vertices", np.zeros((0, 3))), dtype=np.float64).reshape(-1, 3)
    faces = np.asarray(getattr(loaded, "faces", np.zeros((0, 3))), dtype=np.int64).reshape(-1, 3)
    visual = getattr(loaded, "visual", None)
    colours = getattr(visual, "vertex_colors", None)
    corner = None
    if getattr(visual, "kind", None) == "vertex" and colours is not None and len(colours) == len(vertices):
        linear = srgb_to_linear(np.asarray(colours, dtype=np.float32)[:, :3] / np.float32(255.0))
        corner = linear[faces]
    material = np.zeros(len(faces), dtype=np.int64)
    uv = np.zeros((len(faces), 3, 2), dtype=np.float32)
    local = _apply(local_from_file, vertices)
    return Surface(local, faces, uv, material, (Material("ply"),), vertex_colour_linear=corner)


WRAPS = ("repeat", "extend", "mirror")  # a texture's extensions the host renders (Blender's image node's)
# A glTF sampler's wrapS / wrapT and the extension Blender's importer gives the image node for it
GLTF_REPEAT = 10497  # a sampler's wrapS / wrapT where it names none
GLTF_WRAPS = {GLTF_REPEAT: "repeat", 33071: "extend", 33648: "mirror"}  # REPEAT, CLAMP_TO_EDGE, MIRRORED_REPEAT


def _gltf_wrap(doc: dict, path: Path) -> str:
    """The extension of the glTF's textures, as Blender's importer sets it on their image nodes: the samplers'
    (REPEAT where a texture names none). One SynthgenError line where a sampler wraps its two axes differently
    (the importer then builds a node chain the baked material does not keep) or the textures wrap in more than
    one way (trimesh, which reads the primitives, does not say which texture is whose)."""
    samplers = doc.get("samplers", [])
    modes = set()
    for texture in doc.get("textures", []):
        index = texture.get("sampler")
        sampler = samplers[index] if isinstance(index, int) and 0 <= index < len(samplers) else {}
        s, t = (GLTF_WRAPS.get(sampler.get(k, GLTF_REPEAT)) for k in ("wrapS", "wrapT"))
        if s is None or s != t:
            raise SynthgenError(
                f"--renderer host renders glTF textures that wrap both axes alike (repeat, clamp or mirror); "
                f"{path.name} has a sampler with wrapS {sampler.get('wrapS')} and wrapT {sampler.get('wrapT')}: "
                "use --renderer cycles"
            )
        modes.add(s)
    if len(modes) > 1:
        raise SynthgenError(
            f"--renderer host renders glTF textures that all wrap alike; {path.name}'s wrap in "
            f"{len(modes)} ways ({', '.join(sorted(modes))}): use --renderer cycles"
        )
    return modes.pop() if modes else "repeat"


def gltf_surface(path: Path, local_from_file: np.ndarray) -> Surface:
    """A glTF's look as Blender's importer and the worker's baked materials make it: every primitive of the scene
    with its node's transform, turned Z-up as the importer turns it ((x, y, z) -> (x, -z, y)); a primitive's
    base colour texture (the worker bakes the texture alone, Linear, as the sampler wraps it: ``_gltf_wrap``), else
    its vertex colours (COLOR_0, linear), else its base colour factor. UVs with v up, as Blender holds them."""
    import trimesh

    from synthgen.mesh import gltf

    doc, _ = gltf.read_document(path)
    wrap = _gltf_wrap(doc, path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scene = trimesh.load(str(path), force="scene", process=False)
    parts = scene.dump() if hasattr(scene, "dump") else [scene]
    turn = np.asarray(local_from_file, dtype=np.float64) @ gltf.WORLD_FROM_GLTF
    vertices, faces, uvs, material, colours = [], [], [], [], []
    materials: list[Material] = []
    images: list[np.ndarray] = []
    base = 0
    any_colours = False
    for part in parts:
        V = np.asarray(getattr(part, "vertices", np.zeros((0, 3))), dtype=np.float64).reshape(-1, 3)
        F = np.asarray(getattr(part, "faces", np.zeros((0, 3))), dtype=np.int64).reshape(-1, 3)
        if not len(F):
            continue
        visual = getattr(part, "visual", None)
        mat = getattr(visual, "material", None)
        uv = getattr(visual, "uv", None)
        texture = getattr(mat, "baseColorTexture", None)
        factor = getattr(mat, "baseColorFactor", None)
        corner = np.zeros((len(F), 3, 2), dtype=np.float32)
        corner_colour = None
        name = getattr(mat, "name", None) or f"material {len(materials)}"
        if texture is not None and uv is not None and len(uv) == len(V):
            rgb = np.asarray(texture.convert("RGB"), dtype=np.uint8)
            images.append(rgb)
            materials.append(Material(name, (-len(images), rgb.shape[1], rgb.shape[0]), wrap=wrap))  # offset below
            corner = np.asarray(uv, dtype=np.float32)[F]
        else:
            vc = getattr(visual, "vertex_colors", None) if getattr(visual, "kind", None) == "vertex" else None
            if vc is not None and len(vc) == len(V):
                corner_colour = np.asarray(vc, dtype=np.float32)[:, :3][F] / np.float32(255.0)
                any_colours = True
            r, g, b = (0.8, 0.8, 0.8) if factor is None else (float(c) / 255.0 for c in np.asarray(factor)[:3])
            colour = (r, g, b)
            materials.append(Material(name, None, colour))
        vertices.append(_apply(turn, V))
        faces.append(F + base)
        uvs.append(corner)
        material.append(np.full(len(F), len(materials) - 1, dtype=np.int64))
        colours.append(corner_colour)
        base += len(V)
    if not faces:
        raise SynthgenError(f"--renderer host: {path.name} has no triangles")
    texels = np.concatenate([im.reshape(-1, 3) for im in images]) if images else np.zeros((0, 3), np.uint8)
    offsets = np.concatenate([[0], np.cumsum([im.shape[0] * im.shape[1] for im in images])])
    materials = [
        m
        if m.texture is None
        else dataclasses.replace(m, texture=(int(offsets[-m.texture[0] - 1]), m.texture[1], m.texture[2]))
        for m in materials
    ]
    vertex_colour = None
    if any_colours:
        # A primitive without colours among ones with them shows its material's colour through the same path.
        fill = [
            c if c is not None else np.broadcast_to(np.float32(materials[int(m[0])].colour_linear), (len(m), 3, 3))  # type: ignore[arg-type]
            for c, m in zip(colours, material, strict=True)
        ]
        vertex_colour = np.ascontiguousarray(np.concatenate(fill), dtype=np.float32)
    return Surface(
        np.concatenate(vertices), np.concatenate(faces), np.concatenate(uvs), np.concatenate(material),
        tuple(materials), texels, vertex_colour,
    )  # fmt: skip


def load_surface(path: str | Path, local_from_file: np.ndarray) -> Surface:
    """The look of the mesh file Blender would import (``SceneSpec.mesh``), in the local frame."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in HOST_FORMATS:
        raise SynthgenError(
            f"--renderer host reads {' and '.join(s[1:].upper() for s in HOST_FORMATS)} meshes, not {p.name}: "
            "render it with --renderer cycles"
        )
    if suffix in (".gltf", ".glb"):
        return gltf_surface(p, local_from_file)
    return obj_surface(p, local_from_file) if suffix == ".obj" else ply_surface(p, local_from_file)
