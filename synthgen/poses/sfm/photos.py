"""A folder of drone photos as a pose source, without SfM: each JPEG's EXIF GPS position and its XMP
gimbal angles (DJI's ``drone-dji`` tags) give its pose, its EXIF focal length an approximate lens.

What is read of each ``*.jpg`` / ``*.jpeg`` (any case) in the folder, not its subfolders:

- EXIF GPS IFD (EXIF 2.32 / CIPA DC-008, section 4.6.6): ``GPSLatitudeRef`` + ``GPSLatitude``,
  ``GPSLongitudeRef`` + ``GPSLongitude`` (degrees, minutes, seconds), ``GPSAltitudeRef`` (0 above,
  1 below the reference) + ``GPSAltitude`` (metres);
- EXIF IFD: ``FocalLengthIn35mmFilm``, else ``FocalLength`` with ``FocalPlaneXResolution`` and its unit;
- the XMP packet (an APP1 segment ``http://ns.adobe.com/xap/1.0/``): DJI writes attributes of an
  ``rdf:Description`` in the namespace ``http://www.dji.com/drone-dji/1.0/``: ``GimbalYawDegree``,
  ``GimbalPitchDegree``, ``GimbalRollDegree`` (the camera's attitude, north-referenced),
  ``FlightYawDegree`` / ``FlightPitchDegree`` / ``FlightRollDegree`` (the airframe's, kept but not
  needed: DJI's gimbal angles are already the camera's in the world), ``AbsoluteAltitude`` and
  ``RelativeAltitude`` (above the take-off point).

Positions go through ``synthgen.mesh.geodesy`` into the mesh's CRS; the photo is the shot's image, as in
any twin. The lens is approximate: a pinhole from the 35 mm-equivalent focal length (its diagonal
definition), principal point at the centre, no distortion.
"""

from __future__ import annotations

import io
import math
import re
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
from PIL import Image

from synthgen.camera.calibration import checked_camera
from synthgen.errors import SynthgenError
from synthgen.mesh.geodesy import (
    ALTITUDE_REFERENCES,
    Georeferenced,
    check_over_mesh,
    crs_of_mesh,
    mesh_from_wgs84,
    true_north_grid_azimuth_deg,
)
from synthgen.mesh.raycast import RayCaster
from synthgen.poses.logs.frames import R_ENU_FROM_NED, R_FRD_FROM_CV  # OpenCV axes in the gimbal's FRD (x optical)
from synthgen.poses.sfm.common import Reconstruction, Shot, reconstruction

JPEG_SUFFIXES = (".jpg", ".jpeg")
XMP_HEADER = b"http://ns.adobe.com/xap/1.0/\x00"
DJI_NAMESPACE = "http://www.dji.com/drone-dji/1.0/"
GIMBAL_TAGS = ("GimbalYawDegree", "GimbalPitchDegree", "GimbalRollDegree")
FULL_FRAME_DIAGONAL_MM = math.hypot(36.0, 24.0)  # what "35 mm equivalent" is defined against
GPS_IFD, EXIF_IFD = 0x8825, 0x8769
GPS_LATITUDE_REF, GPS_LATITUDE, GPS_LONGITUDE_REF, GPS_LONGITUDE, GPS_ALTITUDE_REF, GPS_ALTITUDE = 1, 2, 3, 4, 5, 6
FOCAL_LENGTH, FOCAL_35MM, FOCAL_PLANE_X_RESOLUTION, FOCAL_PLANE_UNIT = 0x920A, 0xA405, 0xA20E, 0xA210
FOCAL_PLANE_MM_PER_UNIT = {2: 25.4, 3: 10.0, 4: 1.0, 5: 1e-3}  # ResolutionUnit: inch, cm; mm and um as some write


def R_ned_from_frd(yaw_deg: float, pitch_deg: float, roll_deg: float) -> np.ndarray:
    """Aerospace Z-Y-X Euler angles: R = Rz(yaw) Ry(pitch) Rx(roll), FRD body axes into NED."""
    y, p, r = (math.radians(a) for a in (yaw_deg, pitch_deg, roll_deg))
    Rz = np.array([[math.cos(y), -math.sin(y), 0.0], [math.sin(y), math.cos(y), 0.0], [0.0, 0.0, 1.0]])
    Ry = np.array([[math.cos(p), 0.0, math.sin(p)], [0.0, 1.0, 0.0], [-math.sin(p), 0.0, math.cos(p)]])
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(r), -math.sin(r)], [0.0, math.sin(r), math.cos(r)]])
    return Rz @ Ry @ Rx


def R_enu_from_cam_dji_gimbal(yaw_deg: float, pitch_deg: float, roll_deg: float) -> np.ndarray:
    """The OpenCV camera's axes in east-north-up of DJI's gimbal angles (``drone-dji:Gimbal*Degree``).

    DJI's convention (DJI's Mobile/Payload SDK gimbal attitude, the angles its XMP records): Euler
    angles of the camera in the local north-east-down frame, applied yaw, pitch, roll (Z-Y-X, intrinsic);
    yaw from north, clockwise seen from above (90 = east); pitch from the horizon, positive up, -90 =
    nadir; roll about the optical axis, positive right side down. The gimbal's x axis is the optical
    axis, y the image's right, z its down (FRD); OpenCV's camera is x right, y down, z forward.

    A nadir photo at yaw 0 has the image's top to the north and its right to the east; at yaw 90,
    pitch 0 it looks east with its right to the south.

    Source: DJI's Mavic 3E/3T and Mavic 3M user manuals, "Data Storage: Photo File", which define
    ``GimbalYawDegree``, ``GimbalPitchDegree`` and ``GimbalRollDegree`` (and the ``Flight*Degree``
    angles) as angles "in the NED coordinate system, the rotation order is ZYX"; the signs (pitch -90 =
    nadir, yaw clockwise from north) are those of DJI's gimbal SDKs (pitch range [-90, 30]).
    """
    return R_ENU_FROM_NED @ R_ned_from_frd(yaw_deg, pitch_deg, roll_deg) @ R_FRD_FROM_CV


@dataclass(frozen=True)
class PhotoTags:
    """What a drone photo says of itself (None where it says nothing)."""

    path: Path
    width: int  # as stored
    height: int
    lat_deg: float | None
    lon_deg: float | None
    gps_altitude_m: float | None
    focal_mm: float | None
    focal_35mm: float | None
    focal_plane_px_per_mm: float | None
    dji: dict[str, float]  # drone-dji tags that are numbers, by local name


def _float(v: Any) -> float | None:
    try:
        f = float(v)
    except (TypeError, ValueError, ZeroDivisionError):
        return None
    return f if math.isfinite(f) else None


def _dms(value: Any, ref: Any, negative: str) -> float | None:
    """Degrees of an EXIF (degrees, minutes, seconds) triple and its N/S or E/W reference."""
    try:
        d, m, s = (float(v) for v in value)
    except (TypeError, ValueError, ZeroDivisionError):
        return None
    deg = d + m / 60.0 + s / 3600.0
    text = ref.decode(errors="replace") if isinstance(ref, bytes) else str(ref or "")
    return -deg if text.strip().upper().startswith(negative) else deg


def xmp_packet(data: bytes | BinaryIO) -> bytes | None:
    """The XMP packet of a JPEG's APP1 segments (None without one): from its bytes or an open file, read
    segment by segment up to the image data (a photo's pixels are never read for it)."""
    f = io.BytesIO(data) if isinstance(data, bytes) else data
    if f.read(2) != b"\xff\xd8":
        return None
    while True:
        head = f.read(4)
        if len(head) < 4 or head[0] != 0xFF or head[1] == 0xDA:  # start of scan: no more metadata
            return None
        length = int.from_bytes(head[2:4], "big")
        if head[1] == 0xE1:
            body = f.read(length - 2)
            if body.startswith(XMP_HEADER):
                return body[len(XMP_HEADER) :]
        else:
            f.seek(length - 2, io.SEEK_CUR)


def dji_tags(packet: bytes) -> dict[str, float]:
    """The numeric ``drone-dji:`` properties of an XMP packet, attributes or elements alike."""
    out: dict[str, float] = {}
    text = packet.decode("utf-8", errors="replace").replace("\ufeff", "")
    start = text.find("<x:xmpmeta")
    end = text.rfind("</x:xmpmeta>")
    try:
        root = ET.fromstring(text[start : end + len("</x:xmpmeta>")] if start >= 0 <= end else text)
    except ET.ParseError:  # a packet that is not well-formed: its attributes by pattern
        for name, value in re.findall(r"drone-dji:(\w+)\s*=\s*\"([^\"]*)\"", text):
            if (f := _float(value)) is not None:
                out[name] = f
        return out
    prefix = "{" + DJI_NAMESPACE + "}"
    for element in root.iter():
        for key, value in element.attrib.items():
            if key.startswith(prefix) and (f := _float(value)) is not None:
                out[key[len(prefix) :]] = f
        if element.tag.startswith(prefix) and (f := _float(element.text)) is not None:
            out[element.tag[len(prefix) :]] = f
    return out


def read_tags(path: Path) -> PhotoTags:
    """A photo's EXIF GPS, focal length and DJI XMP tags."""
    try:
        with open(path, "rb") as f:
            packet = xmp_packet(f)
        with Image.open(path) as img:
            width, height = img.size
            exif = img.getexif()
    except OSError as exc:
        raise SynthgenError(f"cannot read photo {path} ({exc})") from None
    gps = exif.get_ifd(GPS_IFD)
    sub = exif.get_ifd(EXIF_IFD)
    lat = _dms(gps.get(GPS_LATITUDE), gps.get(GPS_LATITUDE_REF), "S") if GPS_LATITUDE in gps else None
    lon = _dms(gps.get(GPS_LONGITUDE), gps.get(GPS_LONGITUDE_REF), "W") if GPS_LONGITUDE in gps else None
    alt = _float(gps.get(GPS_ALTITUDE))
    ref = gps.get(GPS_ALTITUDE_REF, 0)
    if alt is not None and (ref[:1] == b"\x01" if isinstance(ref, bytes) else ref == 1):
        alt = -alt
    unit = FOCAL_PLANE_MM_PER_UNIT.get(int(sub.get(FOCAL_PLANE_UNIT, 2) or 2))
    resolution = _float(sub.get(FOCAL_PLANE_X_RESOLUTION))
    return PhotoTags(
        path,
        width,
        height,
        lat,
        lon,
        alt,
        _float(sub.get(FOCAL_LENGTH)),
        _float(sub.get(FOCAL_35MM)) or None,
        resolution / unit if resolution and unit else None,
        dji_tags(packet) if packet else {},
    )


def photo_files(folder: Path) -> list[Path]:
    """The folder's JPEGs, by name (not its subfolders)."""
    return sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in JPEG_SUFFIXES)


def is_photo_folder(folder: Path) -> bool:
    return folder.is_dir() and bool(photo_files(folder))


def focal_px(tags: PhotoTags) -> float:
    """fx = fy in pixels: from the 35 mm-equivalent focal length (f35 / 43.27 mm x the image diagonal
    in pixels), else from FocalLength x FocalPlaneXResolution. Approximate: a calibration is better."""
    if tags.focal_35mm:
        return tags.focal_35mm / FULL_FRAME_DIAGONAL_MM * math.hypot(tags.width, tags.height)
    if tags.focal_mm and tags.focal_plane_px_per_mm:
        return tags.focal_mm * tags.focal_plane_px_per_mm
    raise SynthgenError(
        f"photo {tags.path} has no focal length synthgen can use (EXIF FocalLengthIn35mmFilm, or FocalLength "
        "with FocalPlaneXResolution)"
    )


@dataclass(frozen=True)
class Placement:
    """How a photo folder's WGS84 positions land on the mesh: its CRS (``--crs``, ``--crs-offset`` or the
    mesh's sidecars), which altitude (``--altitude-reference``) and a correction (``--altitude-offset``)."""

    mesh: Georeferenced
    caster: RayCaster
    mesh_offset: np.ndarray  # world = local + mesh_offset (the loaded mesh's recentring)
    crs: str | None = None
    crs_offset: tuple[float, ...] | None = None
    altitude_reference: str | None = None  # None: absolute
    altitude_offset_m: float | None = None
    report: bool = True

    def asked(self) -> list[str]:
        """The flags given (each only means something for a photo folder)."""
        flags = {
            "--crs": self.crs,
            "--crs-offset": self.crs_offset,
            "--altitude-reference": self.altitude_reference,
            "--altitude-offset": self.altitude_offset_m,
        }
        return [flag for flag, value in flags.items() if value is not None]


def _require(tags: PhotoTags, what: str, value: float | None, missing: str) -> float:
    if value is None:
        raise SynthgenError(f"photo {tags.path.name} in {tags.path.parent} has no {what} ({missing})")
    return value


def read_photo_folder(folder: Path, placement: Placement | None) -> Reconstruction:
    """One shot per photo, in the mesh's coordinates (the world its file is in)."""
    source = f"photo folder {folder}"
    files = photo_files(folder)
    if not files:
        raise SynthgenError(f"{source} holds no JPEG photos (*.jpg, *.jpeg)")
    if placement is None:
        raise SynthgenError(f"{source}: placing photos by their GPS needs the mesh and its CRS")
    reference = placement.altitude_reference or "absolute"
    if reference not in ALTITUDE_REFERENCES:
        raise SynthgenError(f"--altitude-reference must be one of {', '.join(ALTITUDE_REFERENCES)}, got {reference!r}")
    all_tags = [read_tags(p) for p in files]
    lat, lon, alt, angles = [], [], [], []
    for t in all_tags:
        lat.append(_require(t, "GPS position", t.lat_deg, "EXIF GPSLatitude"))
        lon.append(_require(t, "GPS position", t.lon_deg, "EXIF GPSLongitude"))
        if reference == "absolute":
            absolute = t.gps_altitude_m if t.gps_altitude_m is not None else t.dji.get("AbsoluteAltitude")
            alt.append(_require(t, "GPS altitude", absolute, "EXIF GPSAltitude or XMP drone-dji:AbsoluteAltitude"))
        else:
            relative = t.dji.get("RelativeAltitude")
            alt.append(_require(t, "relative altitude", relative, "XMP drone-dji:RelativeAltitude"))
        lacking = [g for g in GIMBAL_TAGS if g not in t.dji]
        if lacking:
            raise SynthgenError(
                f"photo {t.path.name} in {folder} has no gimbal angles (XMP drone-dji:{', drone-dji:'.join(lacking)}): "
                "without them only an SfM can pose it"
            )
        angles.append(tuple(t.dji[g] for g in GIMBAL_TAGS))
    mesh_crs = crs_of_mesh(placement.mesh, placement.crs, placement.crs_offset)
    world = mesh_from_wgs84(np.array(lat), np.array(lon), np.array(alt), mesh_crs.crs, mesh_crs.offset_m)
    north = true_north_grid_azimuth_deg(np.array(lat), np.array(lon), mesh_crs.crs)
    names = [p.name for p in files]
    what = f"{source} in {mesh_crs.describe()}"
    if reference == "relative":  # heights above the take-off point: taken at the surface below the first photo
        home = placement.caster.surface_height(world[:1, :2] - placement.mesh_offset[:2])[0]
        if not np.isfinite(home):
            raise SynthgenError(
                f"{what}: relative altitudes are counted from the surface below the first photo, {names[0]}, "
                "which is not over the mesh"
            )
        world[:, 2] = np.array(alt) + home + placement.mesh_offset[2]  # the file's height origin does not apply
        if placement.report:
            print(
                f"{source}: relative altitudes above {home + placement.mesh_offset[2]:.2f} m (the mesh's surface "
                f"below {names[0]}, taken as the take-off point's height)",
                file=sys.stderr,
            )
    world[:, 2] += placement.altitude_offset_m or 0.0
    check_over_mesh(names, world, placement.caster, placement.mesh_offset, what)
    shots = []
    for t, position, (yaw, pitch, roll), grid_north in zip(all_tags, world, angles, north):
        T = np.eye(4)
        T[:3, :3] = R_enu_from_cam_dji_gimbal(yaw + float(grid_north), pitch, roll)
        T[:3, 3] = position
        f = focal_px(t)
        camera = checked_camera(t.width, t.height, f, f, (t.width - 1) / 2.0, (t.height - 1) / 2.0, f"photo {t.path}")
        shots.append(Shot(t.path.name, T, camera, t.path))
    if placement.report:
        print(f"{source}: {len(shots)} photos placed by GPS in {mesh_crs.describe()}", file=sys.stderr)
    return reconstruction(source, shots)
