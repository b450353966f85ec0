"""Ground sample distances of a view: the texture's (texels on the visible surface) and the camera's.

A render whose texels are larger than its pixels is blurrier than the real camera would be. For a pose,
on a strided pixel grid (``GSD_STRIDE_PX``) cast against the host mesh:

- ``texture_gsd_m``: the median over the grid's hits of the texel footprint of the triangle each sees
  (``Mesh.texels``; triangles without a texture are skipped);
- ``pixel_gsd_m``: the median of planar depth / f, f = sqrt(fx * fy) the pinhole focal length (the
  square root of a pixel's area at unit depth; the lens' distortion is left out);
- ``blur_ratio`` = texture_gsd_m / pixel_gsd_m: 1 means one texel per pixel, 4 a texel over 4 x 4 pixels.

Both are measured across the line of sight as the issue defines them (pixel: depth / f); on a tilted
surface a pixel covers 1 / cos(incidence) more of it than depth / f, so the ratio is the nadir-equivalent.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from synthgen.camera.model import Intrinsics, rays_through
from synthgen.config import RenderConfig
from synthgen.errors import SynthgenError
from synthgen.mesh import warn
from synthgen.mesh.load import Mesh
from synthgen.mesh.raycast import RayCaster

GSD_STRIDE_PX = 8  # the grid's spacing: 80 x 60 rays at 640 x 480
GSD_KEYS = ("texture_gsd_m", "pixel_gsd_m", "blur_ratio")


@dataclass(frozen=True)
class Gsd:
    texture_gsd_m: float | None  # None: the view sees no textured triangle
    pixel_gsd_m: float | None  # None: the view sees no mesh at all
    blur_ratio: float | None

    def as_dict(self) -> dict[str, Any]:
        """What a sample's JSON says (``GSD_KEYS``)."""
        return {"texture_gsd_m": self.texture_gsd_m, "pixel_gsd_m": self.pixel_gsd_m, "blur_ratio": self.blur_ratio}


def focal_px(intr: Intrinsics) -> float:
    """The focal length a pixel footprint uses: sqrt(fx * fy) (square pixels: fx)."""
    return math.sqrt(intr.fx * intr.fy)


@functools.lru_cache(maxsize=8)
def _grid_rays(intr: Intrinsics, stride: int) -> np.ndarray:
    us, vs = np.meshgrid(np.arange(stride // 2, intr.width, stride), np.arange(stride // 2, intr.height, stride))
    rays = rays_through(intr, us.ravel(), vs.ravel())  # z = 1: planar depth = the ray's scale
    rays.setflags(write=False)
    return rays


def view_gsd(
    caster: RayCaster, texel_m: np.ndarray, T_local_from_cam: np.ndarray, intr: Intrinsics, stride: int = GSD_STRIDE_PX
) -> Gsd:
    """The view's texture and pixel GSDs and their ratio; ``texel_m`` per triangle of the caster's mesh."""
    rays_cam = _grid_rays(intr, stride)
    dirs = rays_cam @ T_local_from_cam[:3, :3].T  # length |ray_cam|: hits come back in planar depth
    origins = np.broadcast_to(T_local_from_cam[:3, 3], dirs.shape)
    ray, tri, depth, _ = caster.first_faces_along(np.ascontiguousarray(origins), np.ascontiguousarray(dirs))
    if not len(ray):
        return Gsd(None, None, None)
    depth = depth[np.isfinite(depth) & (depth > 0)]
    pixel = float(np.median(depth)) / focal_px(intr) if len(depth) else None
    texels = texel_m[tri]
    texels = texels[np.isfinite(texels)]
    texture = float(np.median(texels)) if len(texels) else None
    ratio = texture / pixel if texture is not None and pixel else None
    return Gsd(texture, pixel, ratio)


def texel_footprints(config: RenderConfig, mesh: Mesh) -> np.ndarray | None:
    """Each triangle's texel footprint where the job records or bounds the blur ratio, else None (nothing
    read). A mesh without any texture cannot be bounded: one line; recorded, it warns and records nulls."""
    if not config.output.texture_gsd and config.search.max_blur is None:
        return None
    texels = mesh.texels
    if not texels.textured:
        why = texels.note or "no UV-mapped texture"
        if config.search.max_blur is not None:
            raise SynthgenError(
                f"--max-blur needs a textured mesh: {mesh.path.name} has {why}, so its blur ratio cannot be measured"
            )
        warn(f"{mesh.path.name}: {why}: texture_gsd_m and blur_ratio recorded as null")
    return texels.footprint_m


@dataclass(frozen=True)
class TextureGsd:
    """What a pose source needs to record (or bound) a view's GSDs: a caster of the full mesh, whatever the
    pose checks cast against, and the texel footprint of each of its triangles."""

    caster: RayCaster
    texel_m: np.ndarray  # per triangle of ``caster``'s mesh

    def of_view(self, T_local_from_cam: np.ndarray, intr: Intrinsics) -> Gsd:
        return view_gsd(self.caster, self.texel_m, T_local_from_cam, intr)


def gsd_of(config: RenderConfig, mesh: Mesh, full_caster: RayCaster | None) -> TextureGsd | None:
    """The job's ``TextureGsd``: ``full_caster`` where the source has a caster of the full mesh already, else
    a new one; None where the job neither records nor bounds the blur ratio (``texel_footprints``)."""
    texel_m = texel_footprints(config, mesh)
    return None if texel_m is None else TextureGsd(full_caster or RayCaster(mesh.vertices, mesh.faces), texel_m)
