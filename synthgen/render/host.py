"""The host renderer (``--renderer host``): baked shading's pixels without Blender, by casting the camera's rays
with Embree on the host.

Baked shading is one texture lookup at the first hit through each pixel centre (the worker's emission
material, zero bounces, one sample, a 0.01 px box filter), so the host can make the same pixels:

- rays: the camera model's own (``Intrinsics.pixel_rays``: every lens synthgen knows, radtan and equidistant
  exact), from the pose's centre, cast with Embree (``embreex``) against the triangles in float32, as Cycles
  casts them;
- depth: the hit's distance again in float64 from the hit triangle's plane, times the ray's z (planar, stored
  float32): within float32's rounding of the exact depth, where Cycles' own float32 hit is up to ~0.03 mm off
  at 40 m (``tests/test_host_render.py`` measures both against a float64 reference);
- colour: the hit's UV from its barycentrics, looked up as Cycles looks up an 8-bit sRGB image (Linear
  interpolation; the REPEAT extension, or a glTF sampler's EXTEND or MIRROR as Blender's importer sets them):
  bilinear between the four nearest texel centres on the bytes, texel
  (i, j) at ((i + 0.5) / W, (j + 0.5) / H) from the image's bottom row, the result turned linear
  afterwards; vertex colours interpolated linear; a material's colour as it is. Then, as for Cycles'
  Combined pass, ``linear_to_srgb8``;
- normals: each hit triangle's geometric normal (Cycles' True Normal), turned into the OpenCV camera frame and
  facing the camera (n . ray < 0), as the session's ``camera_normals`` makes Cycles' AOV.

Frames come in the Blender session's terms (``Frame``: 8-bit sRGB, planar depth with 1e10 where nothing is
hit, normals in the OpenCV camera frame), so every sensor downstream works unchanged. The casting runs on
every core the process may use (Embree releases the GIL; the frame is cut into bands).
"""

from __future__ import annotations

import dataclasses
import functools
import os
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from synthgen.camera.model import Intrinsics
from synthgen.dataset.codec import srgb8_of
from synthgen.errors import SynthgenError
from synthgen.files import file_sha256
from synthgen.mesh.blender import blender_polygons, polygon_ids
from synthgen.mesh.surface import WRAPS, Surface, load_surface
from synthgen.render.embree import GEOM_ID, INVALID_ID, MASK, PRIM_ID, RAYHIT_WORDS, TFAR, TriangleScene, intersect1
from synthgen.render.session import Frame, RayCache, SceneSpec, View

NO_HIT = 1e10  # what Cycles' Z pass holds where a ray hits nothing
BAND_ROWS = 32  # rows per band of work: small enough to share out, large enough to keep Embree busy
WRAP_REPEAT, WRAP_EXTEND, WRAP_MIRROR = (WRAPS.index(w) for w in ("repeat", "extend", "mirror"))


def cores() -> int:
    """The cores this process may run on (a SLURM or container limit included)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def _kernels() -> Any:
    """The compiled shading loop (numba, compiled once and cached on disk)."""
    try:
        import numba
    except ImportError:
        raise SynthgenError("--renderer host needs numba (pip install 'synthgen[host]')") from None
    return _compile(numba)


@functools.lru_cache(maxsize=1)
def _compile(numba: Any) -> Any:
    @numba.njit(nogil=True, cache=True, fastmath=False)
    def cast(intersect1, scene, rays, R, origin, tri):
        """Each ray's first triangle (-1: none) by Embree: from the centre along d = R ray, both in float32 as Cycles
        casts them; one RTCRayHit (embree.RAYHIT_WORDS, 16-byte aligned) reused ray after ray."""
        scratch = np.empty(RAYHIT_WORDS + 16, np.float32)
        at = ((64 - scratch.ctypes.data % 64) % 64) // 4
        ray = scratch[at : at + RAYHIT_WORDS]
        word = ray.view(np.uint32)
        address = np.uint64(ray.ctypes.data)
        for i in range(rays.shape[0]):
            for k in range(3):
                ray[k] = np.float32(origin[k])
                ray[4 + k] = np.float32(R[k, 0] * rays[i, 0] + R[k, 1] * rays[i, 1] + R[k, 2] * rays[i, 2])
            ray[3] = 0.0  # tnear
            ray[7] = 0.0  # time
            ray[TFAR] = np.inf
            word[MASK] = INVALID_ID
            word[MASK + 1] = 0  # id
            word[MASK + 2] = 0  # flags
            word[PRIM_ID] = INVALID_ID
            word[GEOM_ID] = INVALID_ID
            intersect1(np.uint64(scene), address, np.uint64(0))
            tri[i] = -1 if word[GEOM_ID] == INVALID_ID else np.int64(word[PRIM_ID])

    @numba.njit(nogil=True, cache=True, fastmath=False)
    def _mirror(x, width):  # Cycles' wrap_mirror: ... 1 0 | 0 1 ... W-1 | W-1 W-2 ...
        m = abs(x + (1 if x < 0 else 0)) % (2 * width)
        return 2 * width - m - 1 if m >= width else m

    @numba.njit(nogil=True, cache=True, fastmath=False)
    def shade(tri, origin, rays, R, plane, uv, material, mat_tex, tex_off, tex_w, tex_h, tex_wrap, texels, colour8,
              vc, polygon, rgb, depth, normal, face):  # fmt: skip
        with_normals = normal.shape[0] > 0
        with_faces = face.shape[0] > 0
        for i in range(tri.shape[0]):
            t = tri[i]
            if with_faces:  # the polygon (1-based, 0: none) of the triangle the depth is of
                face[i] = polygon[t] if t >= 0 else 0
            if t < 0:
                depth[i] = NO_HIT
                for c in range(3):
                    rgb[i, c] = 0
                    if with_normals:
                        normal[i, c] = 0.0
                continue
            if with_normals:  # the camera's terms, n_cam = R^T n, facing the camera: n . ray < 0
                n0 = plane[t, 3] * R[0, 0] + plane[t, 4] * R[1, 0] + plane[t, 5] * R[2, 0]
                n1 = plane[t, 3] * R[0, 1] + plane[t, 4] * R[1, 1] + plane[t, 5] * R[2, 1]
                n2 = plane[t, 3] * R[0, 2] + plane[t, 4] * R[1, 2] + plane[t, 5] * R[2, 2]
                flip = -1.0 if n0 * rays[i, 0] + n1 * rays[i, 1] + n2 * rays[i, 2] > 0 else 1.0
                length = np.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
                scale = flip / length if length > 0 else 0.0
                normal[i, 0] = np.float32(n0 * scale)
                normal[i, 1] = np.float32(n1 * scale)
                normal[i, 2] = np.float32(n2 * scale)
            # The distance again in float64 from the triangle's plane; the barycentrics of that point.
            d0 = R[0, 0] * rays[i, 0] + R[0, 1] * rays[i, 1] + R[0, 2] * rays[i, 2]  # the ray, as aim() cast it
            d1 = R[1, 0] * rays[i, 0] + R[1, 1] * rays[i, 1] + R[1, 2] * rays[i, 2]
            d2 = R[2, 0] * rays[i, 0] + R[2, 1] * rays[i, 1] + R[2, 2] * rays[i, 2]
            dn = d0 * plane[t, 3] + d1 * plane[t, 4] + d2 * plane[t, 5]
            on = 0.0
            for k in range(3):
                on += (plane[t, k] - origin[k]) * plane[t, 3 + k]
            s = on / dn
            depth[i] = np.float32(s * rays[i, 2])
            bu = 0.0
            bv = 0.0
            for k in range(3):
                rel = origin[k] + s * (d0 if k == 0 else d1 if k == 1 else d2) - plane[t, k]
                bu += rel * plane[t, 6 + k]
                bv += rel * plane[t, 9 + k]
            m = material[t]
            j = mat_tex[m]
            if j >= 0:  # Cycles' Linear lookup: texel centres at (i + 0.5) / W from the bottom row
                fu = np.float32(bu)
                fv = np.float32(bv)
                tu = uv[t, 0] + fu * (uv[t, 2] - uv[t, 0]) + fv * (uv[t, 4] - uv[t, 0])
                tv = uv[t, 1] + fu * (uv[t, 3] - uv[t, 1]) + fv * (uv[t, 5] - uv[t, 1])
                W = tex_w[j]
                H = tex_h[j]
                x = tu * np.float32(W) - np.float32(0.5)
                y = tv * np.float32(H) - np.float32(0.5)
                fx = np.floor(x)
                fy = np.floor(y)
                ax = x - fx
                ay = y - fy
                x0 = int(fx)
                y0 = int(fy)
                wrap = tex_wrap[m]
                if wrap == WRAP_REPEAT:
                    if x0 < 0 or x0 >= W:  # wrapped only where it must be: a division costs what the rest does
                        x0 %= W
                    if y0 < 0 or y0 >= H:
                        y0 %= H
                    x1 = x0 + 1 if x0 + 1 < W else 0
                    y1 = y0 + 1 if y0 + 1 < H else 0
                elif wrap == WRAP_EXTEND:  # Cycles' wrap_clamp of both taps
                    x1 = min(max(x0 + 1, 0), W - 1)
                    y1 = min(max(y0 + 1, 0), H - 1)
                    x0 = min(max(x0, 0), W - 1)
                    y0 = min(max(y0, 0), H - 1)
                else:  # MIRROR: Cycles' wrap_mirror of both taps
                    x1 = _mirror(x0 + 1, W)
                    y1 = _mirror(y0 + 1, H)
                    x0 = _mirror(x0, W)
                    y0 = _mirror(y0, H)
                r0 = tex_off[j] + (H - 1 - y0) * W  # the file's rows run from the top
                r1 = tex_off[j] + (H - 1 - y1) * W
                for c in range(3):
                    p00 = np.float32(texels[r0 + x0, c])
                    p01 = np.float32(texels[r0 + x1, c])
                    p10 = np.float32(texels[r1 + x0, c])
                    p11 = np.float32(texels[r1 + x1, c])
                    value = (np.float32(1) - ay) * ((np.float32(1) - ax) * p00 + ax * p01) + ay * (
                        (np.float32(1) - ax) * p10 + ax * p11
                    )
                    rgb[i, c] = np.uint8(min(255.0, max(0.0, np.floor(value + 0.5))))
            elif vc.shape[0] > 0:  # vertex colours, linear, interpolated; then the sRGB transfer function
                for c in range(3):
                    lin = vc[t, c] + bu * (vc[t, 3 + c] - vc[t, c]) + bv * (vc[t, 6 + c] - vc[t, c])
                    lin = min(1.0, max(0.0, lin))
                    e = 12.92 * lin if lin <= 0.0031308 else 1.055 * lin ** (1.0 / 2.4) - 0.055
                    rgb[i, c] = np.uint8(np.floor(e * 255.0 + 0.5))
            else:
                for c in range(3):
                    rgb[i, c] = colour8[m, c]

    @numba.njit(nogil=True, cache=True, fastmath=False)
    def planes(vertices, faces, out):
        """Per triangle, one row of ``out`` (F, 12): its first corner, its unit normal and the dual basis (a, b)
        of its edges, so a point p of its plane has barycentrics u = (p - v0) . a, v = (p - v0) . b (p = v0 +
        u e1 + v e2): a = (e2 x n) / |n|^2, b = (n x e1) / |n|^2 with n = e1 x e2; zeros for a degenerate one."""
        for f in range(faces.shape[0]):
            i0, i1, i2 = faces[f, 0], faces[f, 1], faces[f, 2]
            e10 = vertices[i1, 0] - vertices[i0, 0]
            e11 = vertices[i1, 1] - vertices[i0, 1]
            e12 = vertices[i1, 2] - vertices[i0, 2]
            e20 = vertices[i2, 0] - vertices[i0, 0]
            e21 = vertices[i2, 1] - vertices[i0, 1]
            e22 = vertices[i2, 2] - vertices[i0, 2]
            n0 = e11 * e22 - e12 * e21
            n1 = e12 * e20 - e10 * e22
            n2 = e10 * e21 - e11 * e20
            nn = n0 * n0 + n1 * n1 + n2 * n2
            length = np.sqrt(nn)
            for k in range(3):
                out[f, k] = vertices[i0, k]
                out[f, 3 + k] = 0.0
                out[f, 6 + k] = 0.0
                out[f, 9 + k] = 0.0
            if length > 0:
                out[f, 3], out[f, 4], out[f, 5] = n0 / length, n1 / length, n2 / length
            if nn > 0:
                out[f, 6] = (e21 * n2 - e22 * n1) / nn
                out[f, 7] = (e22 * n0 - e20 * n2) / nn
                out[f, 8] = (e20 * n1 - e21 * n0) / nn
                out[f, 9] = (n1 * e12 - n2 * e11) / nn
                out[f, 10] = (n2 * e10 - n0 * e12) / nn
                out[f, 11] = (n0 * e11 - n1 * e10) / nn

    return cast, shade, planes


class HostRenderer:
    """A surface's triangles in an Embree scene, and its look: renders frames of any camera and pose."""

    def __init__(self, surface: Surface, threads: int | None = None, polygons: np.ndarray | None = None) -> None:
        """``polygons``: each triangle's polygon id (F,), 1-based as Blender's face AOV numbers them (0: none), for
        each frame's ``face``; None: frames without it."""
        if not surface.triangles:
            raise SynthgenError("--renderer host: the mesh has no triangles")
        self._cast, self._shade, planes = _kernels()
        self._intersect1 = intersect1()
        self.surface = surface
        threads = threads or cores()
        self._scene = TriangleScene(surface.vertices, surface.faces, threads)  # and its BVH, built now
        self._plane = np.empty((surface.triangles, 12), dtype=np.float64)  # see planes(): one row a triangle
        planes(
            np.ascontiguousarray(surface.vertices, dtype=np.float64),
            np.ascontiguousarray(surface.faces, dtype=np.int64),
            self._plane,
        )
        self._uv = np.ascontiguousarray(surface.uv.reshape(-1, 6), dtype=np.float32)  # u0 v0 u1 v1 u2 v2
        vc = surface.vertex_colour_linear
        self._vc = np.zeros((0, 9)) if vc is None else np.ascontiguousarray(vc.reshape(-1, 9), dtype=np.float64)
        self._material = np.ascontiguousarray(surface.material, dtype=np.int64)
        slots = [m.texture for m in surface.materials]
        self._mat_tex = np.array([-1 if t is None else i for i, t in enumerate(slots)], dtype=np.int64)
        self._tex_off = np.array([t[0] if t else 0 for t in slots], dtype=np.int64)
        self._tex_w = np.array([t[1] if t else 1 for t in slots], dtype=np.int64)
        self._tex_h = np.array([t[2] if t else 1 for t in slots], dtype=np.int64)
        self._tex_wrap = np.array([WRAPS.index(m.wrap) for m in surface.materials], dtype=np.int64)
        self._colour8 = srgb8_of(np.array([m.colour_linear for m in surface.materials]))
        self._texels = surface.texels if len(surface.texels) else np.zeros((1, 3), np.uint8)
        if polygons is not None and len(polygons) != surface.triangles:
            raise ValueError(f"{len(polygons)} polygon ids for {surface.triangles} triangles")
        self.polygons = polygons
        self._polygon = np.zeros(1, np.int64) if polygons is None else np.ascontiguousarray(polygons, dtype=np.int64)
        self._pool = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="synthgen-host")
        self.rays = RayCache()  # the lens rays of the cameras in use
        self._band(np.array([[0.0, 0.0, 1.0]]), np.eye(4), True)  # compiles (or loads) the loops now

    def _band(self, rays: np.ndarray, T_local_from_cam: np.ndarray, normals: bool) -> tuple[np.ndarray | None, ...]:
        """One band of rays (N, 3): 8-bit sRGB (N, 3), planar depth (N,) float32, with ``normals`` unit normals
        (N, 3) float32 in the camera's frame, and with the renderer's ``polygons`` each ray's polygon id (N,)."""
        R, origin = np.ascontiguousarray(T_local_from_cam[:3, :3]), np.ascontiguousarray(T_local_from_cam[:3, 3])
        tri = np.empty(len(rays), dtype=np.int64)
        self._cast(self._intersect1, self._scene.pointer, rays, R, origin, tri)
        rgb = np.empty((len(rays), 3), dtype=np.uint8)
        depth = np.empty(len(rays), dtype=np.float32)
        normal = np.empty((len(rays) if normals else 0, 3), dtype=np.float32)
        face = np.empty(len(rays) if self.polygons is not None else 0, dtype=np.int64)
        self._shade(
            tri, origin, rays, R, self._plane, self._uv, self._material, self._mat_tex, self._tex_off, self._tex_w,
            self._tex_h, self._tex_wrap, self._texels, self._colour8, self._vc, self._polygon, rgb, depth, normal,
            face,
        )  # fmt: skip
        return rgb, depth, normal if normals else None, face if self.polygons is not None else None

    def render(
        self,
        intr: Intrinsics,
        T_local_from_cam: np.ndarray,
        normals: bool = False,
        T_ref_from_row: np.ndarray | None = None,
    ) -> Frame:
        """A frame through ``intr`` from ``T_local_from_cam`` (4x4, OpenCV camera axes, local frame).

        ``T_ref_from_row`` (H, 4, 4): a rolling shutter, each row cast from its own pose in the camera's frame
        (``camera_shader``'s rows): its depth planar and its normals in that row's frame, as the Blender session
        makes them."""
        rays = self.rays(intr)
        H, W = intr.height, intr.width
        flat = rays.reshape(-1, 3)
        T = np.asarray(T_local_from_cam, dtype=np.float64)
        if T_ref_from_row is None:
            step = BAND_ROWS * W
            bands = list(self._pool.map(lambda s: self._band(flat[s : s + step], T, normals), range(0, H * W, step)))
        else:
            rows = np.asarray(T_ref_from_row, dtype=np.float64)
            if rows.shape != (H, 4, 4):
                raise ValueError(f"row poses must be ({H}, 4, 4), got {rows.shape}")
            T_rows = T @ rows  # T_local_from_row

            def band(r0: int) -> tuple[np.ndarray | None, ...]:
                parts = [self._band(rays[r], T_rows[r], normals) for r in range(r0, min(r0 + BAND_ROWS, H))]
                return tuple(None if parts[0][k] is None else np.concatenate([p[k] for p in parts]) for k in range(4))

            bands = list(self._pool.map(band, range(0, H, BAND_ROWS)))

        def whole(k: int, *shape: int) -> np.ndarray | None:
            return None if bands[0][k] is None else np.concatenate([b[k] for b in bands]).reshape(H, W, *shape)

        return Frame(rgb=whole(0, 3), depth=whole(1), normal=whole(2, 3), face=whole(3))  # type: ignore[arg-type]

    def close(self) -> None:
        self._pool.shutdown(wait=True)
        self._scene.close()


class HostSession:
    """The Blender session's part (``submit``, ``receive``, ``pending``, ``info``) played by the host renderer."""

    def __init__(self, spec: SceneSpec, log_path: Path | None = None, blender: str | None = None) -> None:
        if spec.shading != "baked" or spec.samples != 1:
            why = "lit shading" if spec.shading != "baked" else "more than one sample a pixel"
            raise SynthgenError(f"--renderer host renders baked shading at one sample a pixel, not {why}")
        self.spec = spec
        surface = load_surface(spec.mesh, spec.local_from_file)
        polygons = None
        if spec.faces:  # Blender's polygon ids (a labels table is by them), exported once per mesh and cached
            mesh = Path(spec.mesh)
            exported = blender_polygons(mesh, spec.mesh_sha256 or file_sha256(mesh), spec.local_from_file)
            polygons = polygon_ids(surface.vertices[surface.faces], exported)
        self.renderer = HostRenderer(surface, polygons=polygons)
        self.info: dict[str, Any] = {"warnings": list(surface.warnings), "renderer": "host", "faces": surface.triangles}
        self._pending: list[tuple[View, Future[Frame]]] = []
        self._runner = ThreadPoolExecutor(max_workers=1, thread_name_prefix="synthgen-host-frames")  # frames in order

    def submit(self, pose: View, row_poses: np.ndarray | None = None) -> None:
        """Queue a frame: it renders on a thread of its own (Embree and the shading loop leave the interpreter
        free), so the job prepares the next pose meanwhile, as it does while Blender renders."""
        intr = pose.intrinsics or self.spec.intrinsics
        if (intr.width, intr.height) != (self.spec.intrinsics.width, self.spec.intrinsics.height):
            raise ValueError(f"a pose of {intr.width}x{intr.height} in a scene of another size")
        self._pending.append((pose, self._runner.submit(self._render, pose, intr, row_poses)))

    def _render(self, pose: View, intr: Intrinsics, row_poses: np.ndarray | None) -> Frame:
        """The frame through the job's camera (each row from its own pose under a rolling shutter) and its views
        through the rig's other cameras (one pose each, as the Blender session renders them)."""
        frame = self.renderer.render(intr, pose.T_local_from_cam, self.spec.normals, row_poses)
        views = {
            c.name: self.renderer.render(c.calibration, pose.T_local_from_cam @ c.T_cam0_from_cam, self.spec.normals)
            for c in self.spec.cameras
        }
        return dataclasses.replace(frame, views=views)

    @property
    def pending(self) -> int:
        return len(self._pending)

    def receive(self) -> tuple[View, Frame]:
        """The oldest submitted frame, with its views through the rig's other cameras."""
        pose, frame = self._pending.pop(0)
        return pose, frame.result()

    def close(self) -> None:
        for _, frame in self._pending:
            frame.cancel()
        self._runner.shutdown(wait=True)
        self.renderer.close()

    def __enter__(self) -> HostSession:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
