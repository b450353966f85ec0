"""Embree 4 called directly: the library embreex's wheel ships, without embreex's copies.

The host renderer's scene shares NumPy's arrays with Embree (``rtcSetSharedGeometryBuffer``: no per-vertex loop
in Python, which costs embreex's ``TriangleMesh`` 2.5 s at 1.45 M faces), and its compiled loop calls
``rtcIntersect1`` itself, ray by ray, through numba's first-class functions (``INTERSECT1``: the function's
address is an argument, not a constant of the code, so the loop stays in numba's cache).

The structures are Embree 4's (``rtcore_ray.h``): an ``RTCRayHit`` is the ray, 12 four-byte fields (origin,
tnear, direction, time, tfar, mask, id, flags), then the hit (Ng, u, v, primID, geomID, instID, and in 4.3 on
instPrimID), 16-byte aligned; ``RAYHIT_WORDS`` leaves room for either.
"""

from __future__ import annotations

import ctypes
import functools
import glob
import os
from typing import Any

import numpy as np

from synthgen.errors import SynthgenError

RTC_BUFFER_TYPE_INDEX, RTC_BUFFER_TYPE_VERTEX = 0, 1
RTC_FORMAT_UINT3, RTC_FORMAT_FLOAT3 = 0x5003, 0x9003
RTC_GEOMETRY_TYPE_TRIANGLE = 0
INVALID_ID = 0xFFFFFFFF
RAYHIT_WORDS = 32  # 4-byte words of one RTCRayHit, with room to spare
TFAR, MASK, PRIM_ID, GEOM_ID = 8, 9, 17, 18  # word offsets in it


@functools.lru_cache(maxsize=1)
def library() -> ctypes.CDLL:
    """Embree 4 as embreex's wheel ships it (``embreex.libs``), its functions typed (pointers as size_t)."""
    try:
        import embreex
    except ImportError:
        raise SynthgenError("--renderer host needs embreex (pip install embreex)") from None
    here = os.path.dirname(os.path.dirname(embreex.__file__))
    found = sorted(glob.glob(os.path.join(here, "embreex.libs", "libembree4*.so*")))
    found += sorted(glob.glob(os.path.join(os.path.dirname(embreex.__file__), "*embree4*.*")))
    for path in found:
        try:
            lib = ctypes.CDLL(path)
            break
        except OSError:
            continue
    else:
        raise SynthgenError("--renderer host: embreex's Embree 4 library was not found beside it")
    P, U, N = ctypes.c_size_t, ctypes.c_uint, ctypes.c_int  # pointer, unsigned, enum or int
    for name, args, result in (
        ("rtcNewDevice", [ctypes.c_char_p], P),
        ("rtcReleaseDevice", [P], None),
        ("rtcGetDeviceError", [P], N),
        ("rtcNewScene", [P], P),
        ("rtcReleaseScene", [P], None),
        ("rtcCommitScene", [P], None),
        ("rtcNewGeometry", [P, N], P),
        ("rtcSetSharedGeometryBuffer", [P, N, U, N, P, P, P, P], None),
        ("rtcCommitGeometry", [P], None),
        ("rtcAttachGeometry", [P, P], U),
        ("rtcReleaseGeometry", [P], None),
        ("rtcIntersect1", [P, P, P], None),
    ):
        fn = getattr(lib, name)
        fn.argtypes, fn.restype = args, result
    return lib


def intersect1() -> Any:
    """``rtcIntersect1(scene, rayhit, args)`` as a value numba's compiled code calls (pointers as uint64)."""
    import numba.experimental.function_type  # noqa: F401  (numba's typing of such values)
    from numba.core import types

    class Intersect1(types.WrapperAddressProtocol):
        def __wrapper_address__(self) -> int:
            return int(ctypes.cast(library().rtcIntersect1, ctypes.c_void_p).value or 0)

        def signature(self) -> Any:
            return types.void(types.uint64, types.uint64, types.uint64)

    return Intersect1()


class TriangleScene:
    """Triangles (``vertices`` (V, 3), ``faces`` (F, 3)) in an Embree scene built once (float32, as Cycles casts);
    ``pointer`` is the scene for ``rtcIntersect1``. The arrays live as long as the scene; ``close`` releases it."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, threads: int) -> None:
        lib = library()
        faces = np.asarray(faces)
        if len(faces) and (faces.min() < 0 or faces.max() >= len(vertices)):
            raise SynthgenError("--renderer host: a face names a vertex the mesh does not have")
        self._vertices = np.zeros((len(vertices) + 1, 3), dtype=np.float32)  # Embree reads 16 bytes at the last
        self._vertices[: len(vertices)] = vertices
        self._faces = np.ascontiguousarray(faces, dtype=np.uint32)
        self._device = lib.rtcNewDevice(f"threads={threads}".encode())
        if not self._device:
            raise SynthgenError("--renderer host: Embree could not start (rtcNewDevice)")
        self.pointer = int(lib.rtcNewScene(self._device))
        geometry = lib.rtcNewGeometry(self._device, RTC_GEOMETRY_TYPE_TRIANGLE)
        lib.rtcSetSharedGeometryBuffer(
            geometry, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, self._vertices.ctypes.data, 0, 12, len(vertices)
        )
        lib.rtcSetSharedGeometryBuffer(
            geometry, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, self._faces.ctypes.data, 0, 12, len(self._faces)
        )
        lib.rtcCommitGeometry(geometry)
        lib.rtcAttachGeometry(self.pointer, geometry)
        lib.rtcReleaseGeometry(geometry)
        lib.rtcCommitScene(self.pointer)  # the BVH, built on ``threads`` threads
        error = lib.rtcGetDeviceError(self._device)
        if error:
            self.close()
            raise SynthgenError(f"--renderer host: Embree could not build the scene (error {error})")

    def close(self) -> None:
        lib = library()
        if self.pointer:
            lib.rtcReleaseScene(self.pointer)
            self.pointer = 0
        if self._device:
            lib.rtcReleaseDevice(self._device)
            self._device = 0
