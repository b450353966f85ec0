"""The camera model in OpenCV conventions (pinhole intrinsics plus lens distortion), and its mapping
to Blender's camera: one model for the host's ray casts, the renderer and the trainer's reprojection.

OpenCV: pixel centres at integer coordinates, camera axes x right, y down, z forward.
Blender: the raster's pixel centres sit at +0.5, the camera looks down its -z with y up.
Keeping both conversions here, as pure functions, lets the renderer stay a thin translator.

Lens models (coefficients in the order the calibration tools write them, acting on the
normalised coordinates (a, b) = (x / z, y / z), so they survive a change of resolution):

- ``none``: the pinhole, u = fx a + cx, v = fy b + cy.
- ``radtan``: OpenCV's plumb bob / Kalibr's ``pinhole-radtan``, ``k1 k2 p1 p2 [k3]``, and OpenCV's
  rational model ``k1 k2 p1 p2 k3 k4 k5 k6`` (``cv2.projectPoints``).
- ``equidistant``: Kannala-Brandt, Kalibr's ``pinhole-equi`` = OpenCV's ``fisheye``, ``k1 k2 k3 k4``
  (``cv2.fisheye.projectPoints``): theta = atan(r), theta_d = theta (1 + k1 theta^2 + ... + k4 theta^8).

A distorted camera is rendered by a custom OSL camera (``camera_shader``) that casts, for every
pixel centre, the ray ``pixel_rays`` gives; its Z pass is the distance along that ray.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from synthgen.errors import SynthgenError

# Blender camera axes expressed in OpenCV camera axes (and back: the matrix is its own inverse).
CV_FROM_BLENDER_CAM = np.diag([1.0, -1.0, -1.0, 1.0])


MODELS = ("none", "radtan", "equidistant")
COEFFICIENT_COUNTS = {"none": (0,), "radtan": (4, 5, 8), "equidistant": (4,)}
COEFFICIENT_NAMES = {4: "k1 k2 p1 p2", 5: "k1 k2 p1 p2 k3", 8: "k1 k2 p1 p2 k3 k4 k5 k6"}
NEWTON_STEPS = 50  # at most; Newton converges quadratically, so a step below 1e-12 leaves ~1e-24
OSL_STEP_TOLERANCE = 1e-6  # float32 in the shader: after a 1e-6 step the error is far below float32's


@dataclass(frozen=True)
class Distortion:
    """A lens model and its coefficients, exactly as the calibration file gave them."""

    model: str = "none"
    coeffs: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise SynthgenError(f"distortion model must be one of {', '.join(MODELS)}, got {self.model!r}")
        counts = COEFFICIENT_COUNTS[self.model]
        if len(self.coeffs) not in counts:
            want = (
                "no coefficients"
                if counts == (0,)
                else ", ".join(map(str, counts[:-1])) + " or " * (len(counts) > 1) + f"{counts[-1]} coefficients"
            )
            names = {"radtan": " (k1 k2 p1 p2 [k3 [k4 k5 k6]])", "equidistant": " (k1 k2 k3 k4)"}.get(self.model, "")
            raise SynthgenError(
                f"distortion model {self.model} takes {want}{names}, got {len(self.coeffs)}: "
                f"{' '.join(f'{c:g}' for c in self.coeffs) or '(none)'}"
            )
        if not np.isfinite(self.coeffs).all():
            raise SynthgenError(f"distortion coefficients must be finite, got {list(self.coeffs)}")

    def as_dict(self) -> dict[str, object]:
        """What sample JSONs and the manifest record."""
        return {"model": self.model, "coeffs": list(self.coeffs)}


NO_DISTORTION = Distortion()


@dataclass(frozen=True)
class Intrinsics:
    """Pixel intrinsics (OpenCV convention) at a resolution, and the lens distortion.

    Construction refuses coefficients whose mapping folds inside the image (or whose corners lie
    past a 180 degree field of view): such a lens has no single ray per pixel.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: Distortion = field(default=NO_DISTORTION, kw_only=True)

    def __post_init__(self) -> None:
        if self.distortion.model != "none":
            _check_unfolded(self)

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def is_pinhole(self) -> bool:
        return self.distortion.model == "none"

    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """(N, 3) points in the OpenCV camera frame -> (N, 2) pixels (u, v); NaN for points with z <= 0."""
        p = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
        with np.errstate(divide="ignore", invalid="ignore"):
            z = np.where(p[:, 2] > 0, p[:, 2], np.nan)
            xd, yd = _distort(self.distortion, p[:, 0] / z, p[:, 1] / z)
        return np.stack([self.fx * xd + self.cx, self.fy * yd + self.cy], axis=-1)

    def pixel_rays(self) -> np.ndarray:
        """(height, width, 3) unit rays in the OpenCV camera frame through every pixel centre.

        Planar depth is distance along the ray times its z: what the host makes of a custom
        camera's Z pass, with these very rays."""
        us, vs = np.meshgrid(np.arange(self.width, dtype=np.float64), np.arange(self.height, dtype=np.float64))
        rays = rays_through(self, us.ravel(), vs.ravel())
        rays /= np.linalg.norm(rays, axis=1, keepdims=True)
        return rays.reshape(self.height, self.width, 3)


def _theta_d(coeffs: tuple[float, ...], theta: np.ndarray) -> np.ndarray:
    """The equidistant model's distorted angle: theta (1 + k1 theta^2 + ... + k4 theta^8)."""
    k1, k2, k3, k4 = coeffs
    t2 = theta * theta
    return theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))


def _radtan_coeffs(d: Distortion) -> tuple[float, ...]:
    """k1 k2 p1 p2 k3 k4 k5 k6, the missing ones 0."""
    return (tuple(d.coeffs) + (0.0,) * 4)[:8]


def _radial_terms(c: tuple[float, ...], r2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Numerator and denominator of the rational radial factor at r^2."""
    k1, k2, _, _, k3, k4, k5, k6 = c
    return 1 + r2 * (k1 + r2 * (k2 + r2 * k3)), 1 + r2 * (k4 + r2 * (k5 + r2 * k6))


def _radtan_apply(
    c: tuple[float, ...], a: np.ndarray, b: np.ndarray, r2: np.ndarray, radial: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The plumb bob's distorted coordinates, from (a, b), r^2 and the radial factor."""
    p1, p2 = c[2], c[3]
    return (a * radial + 2 * p1 * a * b + p2 * (r2 + 2 * a * a), b * radial + p1 * (r2 + 2 * b * b) + 2 * p2 * a * b)


def _distort(d: Distortion, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Normalised pinhole coordinates (a, b) = (x / z, y / z) -> distorted normalised coordinates."""
    if d.model == "none":
        return a, b
    if d.model == "equidistant":
        r = np.hypot(a, b)
        theta_d = _theta_d(d.coeffs, np.arctan(r))
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(r > 0, theta_d / r, 1.0)
        return a * scale, b * scale
    c = _radtan_coeffs(d)
    r2 = a * a + b * b
    num, den = _radial_terms(c, r2)
    return _radtan_apply(c, a, b, r2, num / den)


def _undistort(d: Distortion, xd: np.ndarray, yd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Invert ``_distort`` by Newton's method (to float64 precision): (a, b) with z = 1 rays (a, b, 1)."""
    if d.model == "none":
        return xd, yd
    if d.model == "equidistant":
        k1, k2, k3, k4 = d.coeffs
        rd = np.hypot(xd, yd)
        theta = rd.copy()
        for _ in range(NEWTON_STEPS):
            t2 = theta * theta
            f = _theta_d(d.coeffs, theta) - rd
            df = 1 + t2 * (3 * k1 + t2 * (5 * k2 + t2 * (7 * k3 + t2 * 9 * k4)))
            step = f / df
            theta = theta - step
            if np.abs(step).max(initial=0.0) < 1e-12:
                break
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(rd > 0, np.tan(theta) / rd, 1.0)
        return xd * scale, yd * scale
    c = _radtan_coeffs(d)
    k1, k2, p1, p2, k3, k4, k5, k6 = c
    a, b = xd.copy(), yd.copy()
    for _ in range(NEWTON_STEPS):
        r2 = a * a + b * b
        num, den = _radial_terms(c, r2)
        radial = num / den
        dradial = ((k1 + r2 * (2 * k2 + r2 * 3 * k3)) * den - num * (k4 + r2 * (2 * k5 + r2 * 3 * k6))) / (den * den)
        x, y = _radtan_apply(c, a, b, r2, radial)
        fx, fy = x - xd, y - yd
        jxx = radial + 2 * a * a * dradial + 2 * p1 * b + 6 * p2 * a
        jxy = 2 * a * b * dradial + 2 * p1 * a + 2 * p2 * b
        jyy = radial + 2 * b * b * dradial + 6 * p1 * b + 2 * p2 * a
        det = jxx * jyy - jxy * jxy
        da = (jyy * fx - jxy * fy) / det
        db = (jxx * fy - jxy * fx) / det
        a, b = a - da, b - db
        if max(np.abs(da).max(initial=0.0), np.abs(db).max(initial=0.0)) < 1e-12:
            break
    return a, b


def _check_unfolded(intr: Intrinsics) -> None:
    """Refuse a lens whose radial mapping stops growing before the image's farthest corner, or
    (equidistant) whose corners lie past 90 degrees off axis; the error names the folding radius."""
    d = intr.distortion
    cu = np.array([-0.5, intr.width - 0.5]) - intr.cx
    cv = np.array([-0.5, intr.height - 0.5]) - intr.cy
    corner = float(np.hypot(np.abs(cu / intr.fx).max(), np.abs(cv / intr.fy).max()))  # distorted, normalised
    coeffs = " ".join(f"{c:g}" for c in d.coeffs)
    if d.model == "equidistant":
        theta = np.linspace(0.0, np.pi / 2, 200_001)
        a = np.tan(np.minimum(theta, np.pi / 2 - 1e-9))
    else:  # radtan's radial part: undistorted radius up to 89.5 degrees off axis, finely near the axis
        a = np.tan(np.radians(89.5)) * np.linspace(0.0, 1.0, 200_001) ** 3
        d = Distortion("radtan", d.coeffs[:2] + (0.0, 0.0) + d.coeffs[4:])
    radius, _ = _distort(d, a, np.zeros_like(a))
    folds = np.flatnonzero(~(np.diff(radius) > 0))
    reach = radius[: folds[0] + 1] if len(folds) else radius
    if reach.max() >= corner:
        return
    where = f"{intr.width}x{intr.height} image with fx {intr.fx:g}"
    if len(folds):
        r_fold = float(radius[folds[0]])
        raise SynthgenError(
            f"{d.model} coefficients {coeffs} fold at distorted radius {r_fold:.4f} (normalised; "
            f"{r_fold * intr.fx:.0f} px from the principal point), inside the {where}, whose farthest corner is at "
            f"{corner:.4f} ({corner * intr.fx:.0f} px): no single ray per pixel there"
        )
    raise SynthgenError(
        f"{d.model} coefficients {coeffs} reach 90 degrees off axis at distorted radius {float(radius[-1]):.4f} "
        f"(normalised; {float(radius[-1]) * intr.fx:.0f} px), inside the {where} (farthest corner {corner:.4f}): "
        "a field of view past 180 degrees cannot be rendered"
    )


@dataclass(frozen=True)
class BlenderCamera:
    """Blender camera settings that reproduce an Intrinsics exactly (horizontal sensor fit)."""

    lens_mm: float
    sensor_width_mm: float
    shift_x: float
    shift_y: float


def blender_camera(intr: Intrinsics, sensor_width_mm: float = 36.0) -> BlenderCamera:
    """Map K to Blender's lens, sensor and shift for a square-pixel camera of focal length fx.

    Shifts are in image widths, Blender's y pointing up. fx != fy is not Blender's pixel aspect
    ratio (Blender 5.0 cannot write RGB + depth with one): see ``y_stretch``.
    """
    return BlenderCamera(
        lens_mm=intr.fx * sensor_width_mm / intr.width,
        sensor_width_mm=sensor_width_mm,
        shift_x=-(intr.cx - (intr.width - 1) / 2.0) / intr.width,
        shift_y=(intr.cy - (intr.height - 1) / 2.0) / intr.width,
    )


def y_stretch(intr: Intrinsics) -> float | None:
    """How much to stretch the scene along the camera's y axis so a square-pixel camera of focal fx
    images it as K does: v = cy + fx (s y) / z = cy + fy y / z, with every planar depth z unchanged.
    None when fx == fy (nothing to do) or for a distorted lens (its camera shader takes fx != fy)."""
    return None if intr.fx == intr.fy or not intr.is_pinhole else intr.fy / intr.fx


_OSL_UNDISTORT = {
    # The pinhole (a rolling shutter renders it through the custom camera too): the ray through (xd, yd).
    "none": """
    vector ray = normalize(vector(xd, yd, 1.0));""",
    # Newton's method on theta_d(theta) = rd, as ``_undistort`` does on the host.
    "equidistant": """
    float rd = hypot(xd, yd);
    float th = rd;
    for (int i = 0; i < 20; i++) {{
        float t2 = th * th;
        float f = th * (1.0 + t2 * ({k1} + t2 * ({k2} + t2 * ({k3} + t2 * {k4})))) - rd;
        float df = 1.0 + t2 * (3.0 * {k1} + t2 * (5.0 * {k2} + t2 * (7.0 * {k3} + t2 * 9.0 * {k4})));
        float step = f / df;
        th -= step;
        if (abs(step) < {tol}) break;
    }}
    float s = rd > 0.0 ? sin(th) / rd : 1.0;
    vector ray = vector(xd * s, yd * s, cos(th));""",
    # Newton's method on the 2D radial-tangential map, as ``_undistort`` does on the host.
    "radtan": """
    float a = xd, b = yd;
    for (int i = 0; i < 20; i++) {{
        float r2 = a * a + b * b;
        float num = 1.0 + r2 * ({k1} + r2 * ({k2} + r2 * {k3}));
        float den = 1.0 + r2 * ({k4} + r2 * ({k5} + r2 * {k6}));
        float rad = num / den;
        float drad = (({k1} + r2 * (2.0 * {k2} + r2 * 3.0 * {k3})) * den
                      - num * ({k4} + r2 * (2.0 * {k5} + r2 * 3.0 * {k6}))) / (den * den);
        float fx = a * rad + 2.0 * {p1} * a * b + {p2} * (r2 + 2.0 * a * a) - xd;
        float fy = b * rad + {p1} * (r2 + 2.0 * b * b) + 2.0 * {p2} * a * b - yd;
        float jxx = rad + 2.0 * a * a * drad + 2.0 * {p1} * b + 6.0 * {p2} * a;
        float jxy = 2.0 * a * b * drad + 2.0 * {p1} * a + 2.0 * {p2} * b;
        float jyy = rad + 2.0 * b * b * drad + 6.0 * {p1} * b + 2.0 * {p2} * a;
        float det = jxx * jyy - jxy * jxy;
        float da = (jyy * fx - jxy * fy) / det;
        float db = (jxx * fy - jxy * fx) / det;
        a -= da;
        b -= db;
        if (max(abs(da), abs(db)) < {tol}) break;
    }}
    vector ray = normalize(vector(a, b, 1.0));""",
}

# The shader names its maker by the module's path before the camera room (synthgen.camera.model) existed:
# kept, so that every lens job's shader stays the same text, byte for byte.
_OSL_CAMERA = """// synthgen lens: {model} {coeffs}. Generated by synthgen.camera.camera_shader; the numbers are
// baked in (Blender's bpy wheel cannot set camera shader parameters).
shader synthgen_lens(output point position = 0, output vector direction = 0, output color throughput = 1,
                     output vector dPdx = 0, output vector dPdy = 0, output vector dDdx = 0, output vector dDdy = 0)
{{
    // The pixel this sample belongs to, at its centre: OpenCV pixel coordinates (pu, pv).
    point r = camera_shader_raster_position();
    float pu = min(floor(r[0] * {width}.0), {width}.0 - 1.0);
    float pv = min(floor((1.0 - r[1]) * {height}.0), {height}.0 - 1.0);
    float xd = (pu - {cx}) / {fx};
    float yd = (pv - {cy}) / {fy};{undistort}
    // OpenCV camera frame (x right, y down, z forward) -> the shader's (x right, y up, z forward).
    direction = vector(ray[0], -ray[1], ray[2]);
    // Ray differentials per pixel as a pinhole of this K has them along this ray (the lens's own
    // Jacobian left out): they only size texture filter footprints, and OSL's automatic
    // differentiation through the Newton loop would cost about a sixth of a frame.
    dDdx = (vector(1, 0, 0) - direction * direction[0]) * (direction[2] / {fx});
    dDdy = (vector(0, 1, 0) - direction * direction[1]) * (direction[2] / {fy});
}}
"""


# A rolling shutter's rows: the lens ray of pixel (pu, pv) leaves row pv's own camera, whose pose in the
# render's (reference) camera frame the host bakes in per row (the shader's axes: x right, y up, z forward).
_OSL_ROWS_DECLARE = """
    // Row pv's camera in the reference camera's frame, one per row (synthgen.camera.shader_rows):
    // rotation R (row-major 3x3) and origin O; the numbers are baked in.
    float R[{n9}] = {{{rotations}}};
    float O[{n3}] = {{{origins}}};"""

_OSL_ROWS_DIRECTION = """    // OpenCV axes (x right, y down, z forward) -> the shader's (x right, y up, z forward).
    vector lens = vector(ray[0], -ray[1], ray[2]);
    // Ray differentials per pixel as a pinhole of this K has them along this ray (the lens's own
    // Jacobian left out): they only size texture filter footprints, and OSL's automatic
    // differentiation through the Newton loop would cost about a sixth of a frame.
    vector lx = (vector(1, 0, 0) - lens * lens[0]) * (lens[2] / {fx});
    vector ly = (vector(0, 1, 0) - lens * lens[1]) * (lens[2] / {fy});
    // The row's camera: the ray leaves its origin along its rotated lens ray.
    int i = 9 * int(pv);
    int j = 3 * int(pv);
    direction = vector(R[i] * lens[0] + R[i + 1] * lens[1] + R[i + 2] * lens[2],
                       R[i + 3] * lens[0] + R[i + 4] * lens[1] + R[i + 5] * lens[2],
                       R[i + 6] * lens[0] + R[i + 7] * lens[1] + R[i + 8] * lens[2]);
    dDdx = vector(R[i] * lx[0] + R[i + 1] * lx[1] + R[i + 2] * lx[2],
                  R[i + 3] * lx[0] + R[i + 4] * lx[1] + R[i + 5] * lx[2],
                  R[i + 6] * lx[0] + R[i + 7] * lx[1] + R[i + 8] * lx[2]);
    dDdy = vector(R[i] * ly[0] + R[i + 1] * ly[1] + R[i + 2] * ly[2],
                  R[i + 3] * ly[0] + R[i + 4] * ly[1] + R[i + 5] * ly[2],
                  R[i + 6] * ly[0] + R[i + 7] * ly[1] + R[i + 8] * ly[2]);
    position = point(O[j], O[j + 1], O[j + 2]);
}}
"""

_OSL_DIRECTION_START = (
    "    // OpenCV camera frame (x right, y down, z forward) -> the shader's (x right, y up, z forward).\n"
)

SHADER_FROM_CV_CAM = np.diag([1.0, -1.0, 1.0])  # OpenCV camera axes -> a camera shader's (y up): its own inverse


def shader_rows(T_ref_from_row: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(H, 4, 4) row poses in the reference camera's OpenCV frame -> the camera shader's frame (x right,
    y up, z forward): ((H, 3, 3) rotations F R F, (H, 3) origins F t), F = diag(1, -1, 1)."""
    T = np.asarray(T_ref_from_row, dtype=np.float64)
    F = SHADER_FROM_CV_CAM
    return F[None] @ T[:, :3, :3] @ F[None], T[:, :3, 3] @ F


def _osl_floats(values: np.ndarray) -> str:
    """Numbers for an OSL array initialiser: 9 significant digits, what a float32 holds."""
    return ", ".join(f"{float(v):.9g}" for v in np.asarray(values, dtype=np.float64).ravel())


def camera_shader(intr: Intrinsics, row_poses: np.ndarray | None = None) -> str:
    """OSL source of a Cycles custom camera that casts, for every sample of a pixel, the ray through
    that pixel's centre under the lens model (the ray ``pixel_rays`` gives, in float32).

    Snapping to the centre makes RGB and depth those of the centre ray exactly; fx != fy needs
    no stretched scene here. Cycles' Z pass then holds the distance along the ray.

    ``row_poses``, (height, 4, 4) ``T_ref_from_row`` (OpenCV axes): a rolling shutter. Row r's rays then
    leave row r's camera, at ``T_ref_from_row[r]`` in the camera's own frame (the camera object stands
    at the reference pose). Cycles' Z pass is then the distance of the hit from the camera object's
    position (the reference pose's centre), not from the row's origin: ``session.planar_depth_in_rows``
    turns it into each row's planar depth. None: the source of a global shutter, as it always was."""
    if row_poses is None:
        return _lens_shader(intr)
    T = np.asarray(row_poses, dtype=np.float64)
    if T.shape != (intr.height, 4, 4) or not np.isfinite(T).all():
        raise ValueError(f"row_poses must be ({intr.height}, 4, 4) finite poses, got shape {T.shape}")
    rotations, origins = shader_rows(T)
    source = _lens_shader(intr)
    start = source.index(_OSL_DIRECTION_START)
    declare = _OSL_ROWS_DECLARE.format(
        n9=9 * intr.height, n3=3 * intr.height, rotations=_osl_floats(rotations), origins=_osl_floats(origins)
    )
    head = (
        source[:start]
        .replace("{\n", "{" + declare + "\n", 1)
        .replace("// synthgen lens:", "// synthgen lens, rolling shutter:", 1)
    )
    return head + _OSL_ROWS_DIRECTION.format(fx=repr(intr.fx), fy=repr(intr.fy))


def _lens_shader(intr: Intrinsics) -> str:
    d = intr.distortion
    if d.model == "equidistant":
        names = dict(zip(("k1", "k2", "k3", "k4"), d.coeffs))
    else:
        names = dict(zip(("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"), _radtan_coeffs(d)))
    body = _OSL_UNDISTORT[d.model].format(tol=repr(OSL_STEP_TOLERANCE), **{k: repr(float(v)) for k, v in names.items()})
    return _OSL_CAMERA.format(
        model=d.model,
        coeffs=" ".join(repr(float(c)) for c in d.coeffs),
        width=intr.width,
        height=intr.height,
        fx=repr(intr.fx),
        fy=repr(intr.fy),
        cx=repr(intr.cx),
        cy=repr(intr.cy),
        undistort=body,
    )


def blender_matrix_world(T_world_from_cam: np.ndarray) -> np.ndarray:
    """OpenCV camera-to-world pose -> the Blender camera object's matrix_world."""
    return T_world_from_cam @ CV_FROM_BLENDER_CAM


def rays_through(intr: Intrinsics, us: np.ndarray, vs: np.ndarray) -> np.ndarray:
    """Unnormalised camera-frame ray directions (z = 1) through pixels (u, v) under the lens model:
    planar depth = ray scale. Every ray has z > 0, as lenses past 180 degrees are refused."""
    x = (np.asarray(us, dtype=np.float64) - intr.cx) / intr.fx
    y = (np.asarray(vs, dtype=np.float64) - intr.cy) / intr.fy
    x, y = _undistort(intr.distortion, x, y)
    return np.stack([x, y, np.ones_like(x)], axis=-1)


def border_and_grid_pixels(width: int, height: int, stride: int) -> tuple[np.ndarray, np.ndarray]:
    """Every border pixel plus an interior grid every ``stride`` pixels: the pose pre-check's rays.

    The four corners come first: they are the likeliest to miss the mesh, so a hopeless pose is
    rejected after the first few rays.
    """
    w1, h1 = width - 1, height - 1
    pts = [(0, 0), (w1, 0), (0, h1), (w1, h1)]
    xs = np.arange(width)
    ys = np.arange(height)
    pts += [(x, 0) for x in xs] + [(x, h1) for x in xs] + [(0, y) for y in ys] + [(w1, y) for y in ys]
    gx = np.arange(stride // 2, width, stride)
    gy = np.arange(stride // 2, height, stride)
    pts += [(x, y) for y in gy for x in gx]
    uv = np.array(pts, dtype=np.int64)
    _, first = np.unique(uv, axis=0, return_index=True)
    uv = uv[np.sort(first)]
    return uv[:, 0], uv[:, 1]


def rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# OpenCV camera looking straight down a Z-up world: z forward = -Z, x right = +X, y down = -Y.
R_WORLD_FROM_NADIR_CAM = np.diag([1.0, -1.0, -1.0])
