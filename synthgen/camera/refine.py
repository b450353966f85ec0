"""``--refine-poses``: each twin shot's pose registered to its photo, so that depth lines up with the photo.

An SfM pose disagrees a little with the mesh and texture fused from all the photos, differently per shot
(0.6-2.9 px on real ODM submodels). Each round here compares the photo with the render at the shot's
current pose:

1. SIFT features of the photo and of the render (the render's only where it has depth), matched with
   Lowe's ratio test;
2. each matched render feature's 3D point from the render's own exact depth: planar depth along the
   lens's ray through the feature (``camera.rays_through``), where its 2 x 2 neighbourhood is one surface;
3. the photo features undistorted through the shot's lens to z = 1 rays, and the pose by
   ``cv2.solvePnPRansac`` on them (K = I: every lens model alike), then a regularised Gauss-Newton
   (``scipy.optimize.least_squares``, Huber loss) of the inliers' reprojection error with a prior that holds
   the pose to the SfM's: the camera centre with ``prior_m``, the rotation with ``prior_deg``. Over near-flat
   ground rotation and translation trade off (a turn and a shift move the image alike); the prior lets the
   pose move only as far as the data's parallax supports;
4. a direct alignment from that pose (``_dense``): every other textured pixel of the render, its point
   from the render's depth, carried onto the photo's grey levels (both smoothed and normalised by their
   local mean and spread, so that the camera's gains, response and vignetting drop out; an affine
   brightness between them), by Gauss-Newton with Huber weights and the same prior. Features alone left
   0.02-0.05 deg of noise in the weak direction on the test's stand-ins; the pixels bring it to 0.01-0.02.
   The sharper of the two images is first blurred to the other's (``_matched``): a render from a coarse
   texture is blurrier than its photo, a photo through a soft lens blurrier than its render, and the
   difference left is a structured residual that the weak direction takes up (started at the true pose
   with the photos' own mesh, a 0.8 px blur of the photos alone moved it by 0.007 deg in the median,
   0.014 at worst; matched, 0.004 and 0.006).

Rounds repeat, each rendered from the last estimate, until an estimate moves the pose by less than
CONVERGED_M and CONVERGED_DEG (``rounds`` estimates at most); the last round is kept unless an earlier
one lined up with the photo better by more than ``target_px`` (``alignment.align``'s sub-pixel shift).
A correction beyond ``max_m`` / ``max_deg``, or one with fewer than ``min_inliers`` inliers, keeps the
SfM pose and flags the shot with the reason. Everything here is a function of the photo and the renders,
so the result does not depend on the number of workers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from synthgen.camera.alignment import Alignment
from synthgen.camera.model import Intrinsics, rays_through
from synthgen.errors import SynthgenError
from synthgen.rigid import world_pose

Blur = tuple[float, float]  # extra Gaussian blur (px) of the photo and of the render, one of them 0
REFINE_MAX = (1.0, 2.0)  # --refine-max's default: metres, degrees
RATIO = 0.8  # Lowe's ratio test
SIGMA_PX = 0.5  # a matched feature's expected error between photo and render
HUBER_SIGMAS = 2.0  # residuals past 2 sigma count linearly
RANSAC_PX = 2.0
SIFT_FEATURES = 4000
EDGE_PX = 4  # features this close to where depth ends are left out (the mesh's border, holes)
CONVERGED_M, CONVERGED_DEG = 0.002, 0.005  # an estimate that moves the pose less: the rounds are done
# The direct alignment after the features: grey levels smoothed and normalised, every DENSE_STRIDE-th
# textured pixel with one surface around it, Gauss-Newton from the features' pose.
DENSE_SIGMA_PX, DENSE_WINDOW_PX, DENSE_STRIDE, DENSE_MARGIN_PX = 1.0, 15, 1, 8
# The extra blurs (Gaussian sigma, px) tried on the sharper image, photo or render, to match the other's,
# judged on every MATCH_EVERY-th of the alignment's pixels.
MATCH_BLURS_PX, MATCH_EVERY = (0.5, 0.8, 1.2, 1.8, 2.6), 4
DENSE_MIN_TEXTURE, DENSE_MIN_PIXELS, DENSE_ITERATIONS, DENSE_STEP = 0.5, 500, 20, 1e-6
REMAP_ROW = 1024
DENSE_DONE = 1e-5  # a Gauss-Newton step that lowers the cost by less than this share of it: converged
DEPTH_AGREE = 0.01  # a feature's 2 x 2 depth neighbourhood within 1 %: one surface, no depth edge


@dataclass(frozen=True)
class RefineSettings:
    max_m: float = REFINE_MAX[0]
    max_deg: float = REFINE_MAX[1]
    target_px: float = 0.05
    rounds: int = 4  # pose estimates at most (renders: one more, and one to return to the best)
    min_inliers: int = 20

    @property
    def prior_m(self) -> float:
        return self.max_m / 2

    @property
    def prior_deg(self) -> float:
        return self.max_deg / 2

    @classmethod
    def of(cls, refine_poses: bool, refine_max: tuple[float, float] | None) -> RefineSettings | None:
        """The job's refinement (None: off), its bounds checked."""
        if not refine_poses:
            if refine_max is not None:
                raise SynthgenError("--refine-max bounds --refine-poses's corrections: give --refine-poses")
            return None
        m, deg = REFINE_MAX if refine_max is None else refine_max
        if not (m > 0 and math.isfinite(m) and 0 < deg < 90):
            raise SynthgenError(f"--refine-max takes metres > 0 and degrees in (0, 90), got {m:g} {deg:g}")
        return cls(float(m), float(deg))


@dataclass(frozen=True)
class Estimate:
    """A round's new pose, or why there is none."""

    T_local_from_cam: np.ndarray | None
    matches: int
    inliers: int
    reason: str | None = None
    blur: Blur | None = None  # the direct alignment's matched blur (``_matched``), kept for later rounds


def shift_px(a: Alignment) -> float:
    return math.hypot(*a.subpixel_shift_px)


def pose_change(T: np.ndarray, T_ref: np.ndarray) -> tuple[float, float]:
    """(camera centre distance m, rotation angle deg) between two T_from_cam poses."""
    R = T[:3, :3].T @ T_ref[:3, :3]
    angle = math.degrees(math.acos(float(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0))))
    return float(np.linalg.norm(T[:3, 3] - T_ref[:3, 3])), angle


def _grey(rgb: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY)


def _render_points(keypoints: np.ndarray, depth: np.ndarray, intr: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """(which keypoints have a 3D point, their points in the render's camera frame): planar depth
    interpolated bilinearly where the 2 x 2 neighbours agree, times the lens's z = 1 ray."""
    u, v = keypoints[:, 0], keypoints[:, 1]
    u0, v0 = np.floor(u).astype(int), np.floor(v).astype(int)
    inside = (u0 >= 0) & (v0 >= 0) & (u0 + 1 < depth.shape[1]) & (v0 + 1 < depth.shape[0])
    u0, v0 = np.where(inside, u0, 0), np.where(inside, v0, 0)
    quad = np.stack([depth[v0, u0], depth[v0, u0 + 1], depth[v0 + 1, u0], depth[v0 + 1, u0 + 1]], axis=1)
    lo, hi = quad.min(1), quad.max(1)
    ok = inside & (lo > 0) & (hi - lo <= DEPTH_AGREE * lo)
    a, b = u - u0, v - v0
    z = (quad[:, 0] * (1 - a) + quad[:, 1] * a) * (1 - b) + (quad[:, 2] * (1 - a) + quad[:, 3] * a) * b
    return ok, rays_through(intr, u, v) * z[:, None]


def _rotvec(R: np.ndarray) -> np.ndarray:
    return cv2.Rodrigues(np.ascontiguousarray(R, dtype=np.float64))[0].ravel()


def _rotation(w: np.ndarray) -> np.ndarray:
    return cv2.Rodrigues(np.asarray(w, dtype=np.float64).reshape(3, 1))[0]


def _regularised(
    X_local: np.ndarray, rays: np.ndarray, T_start: np.ndarray, T_sfm: np.ndarray, f_px: float, s: RefineSettings
) -> np.ndarray:
    """T_local_from_cam minimising the inliers' reprojection error (px, SIGMA_PX) plus the prior on the
    correction from the SfM pose: R = R_sfm exp(w), centre c = c_sfm + dc; w with prior_deg, dc with prior_m."""
    from scipy.optimize import least_squares

    R_sfm, c_sfm = T_sfm[:3, :3], T_sfm[:3, 3]
    sigma_w, sigma_c = math.radians(s.prior_deg), s.prior_m

    def residuals(x: np.ndarray) -> np.ndarray:
        R = R_sfm @ _rotation(x[:3])
        cam = (X_local - (c_sfm + x[3:])) @ R  # R^T (X - c), row-wise
        proj = cam[:, :2] / cam[:, 2:3]
        reproj = (proj - rays[:, :2]) * (f_px / SIGMA_PX)
        return np.concatenate([reproj.ravel(), x[:3] / sigma_w, x[3:] / sigma_c])

    x0 = np.concatenate([_rotvec(R_sfm.T @ T_start[:3, :3]), T_start[:3, 3] - c_sfm])
    sol = least_squares(residuals, x0, loss="huber", f_scale=HUBER_SIGMAS, x_scale="jac", method="trf")
    T = np.eye(4)
    T[:3, :3] = R_sfm @ _rotation(sol.x[:3])
    T[:3, 3] = c_sfm + sol.x[3:]
    return T


def _normalised(grey: np.ndarray, extra_px: float = 0.0) -> np.ndarray:
    """A grey image smoothed by DENSE_SIGMA_PX (and ``extra_px`` more: the Gaussians' sigmas add in
    quadrature), less its local mean, over its local standard deviation (DENSE_WINDOW_PX): what photo and
    render share whatever the camera's gains, response and vignetting."""
    g = cv2.GaussianBlur(grey.astype(np.float32), (0, 0), math.hypot(DENSE_SIGMA_PX, extra_px))
    m = cv2.blur(g, (DENSE_WINDOW_PX, DENSE_WINDOW_PX))
    var = cv2.blur(g * g, (DENSE_WINDOW_PX, DENSE_WINDOW_PX)) - m * m
    return (g - m) / np.sqrt(np.maximum(var, 4.0))


def _bilinear(img: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """``img`` (float32) at the points ``uv`` (N x 2 pixels), bilinearly: cv2.remap over rows of REMAP_ROW
    points (its maps must be under 32767 wide)."""
    n = len(uv)
    rows = -(-n // REMAP_ROW)
    maps = np.zeros((2, rows * REMAP_ROW), np.float32)
    maps[:, :n] = uv.T
    mx, my = (m.reshape(rows, REMAP_ROW) for m in maps)
    return cv2.remap(img, mx, my, cv2.INTER_LINEAR).ravel()[:n].astype(np.float64)


def _affine_misfit(grey: np.ndarray, ref: np.ndarray) -> float:
    """The median absolute difference of ``grey`` from ``ref`` under their best affine brightness."""
    a, b = np.linalg.lstsq(np.column_stack([ref, np.ones(len(ref))]), grey, rcond=None)[0]
    return float(np.median(np.abs(grey - (a * ref + b))))


def _matched(
    grey_photo: np.ndarray,
    grey_render: np.ndarray,
    u: np.ndarray,
    v: np.ndarray,
    uv: np.ndarray,
    blur: Blur | None = None,
) -> tuple[np.ndarray, np.ndarray, Blur]:
    """(the photo normalised, the render's normalised grey levels at its pixels ``u``, ``v``) with the
    sharper of the two blurred by the one of MATCH_BLURS_PX (or none) that brings them closest where the
    pixels land on the photo (``uv``, the starting pose's): the least median absolute difference under an
    affine brightness, on every MATCH_EVERY-th pixel; or ``blur`` as given (a shot's first round chooses,
    its later rounds, against the same photo and texture, keep the choice); and the blur."""
    images: dict[tuple[int, float], np.ndarray] = {}  # (0 photo, 1 render; extra blur): normalised once

    def normalised(which: int, extra_px: float) -> np.ndarray:
        if (which, extra_px) not in images:
            images[which, extra_px] = _normalised((grey_photo, grey_render)[which], extra_px)
        return images[which, extra_px]

    if blur is None:
        best = (math.inf, (0.0, 0.0))  # misfit, (the photo's extra blur, the render's)
        us, vs, uvs = u[::MATCH_EVERY], v[::MATCH_EVERY], uv[::MATCH_EVERY]
        for pair in [(0.0, 0.0)] + [(0.0, b) for b in MATCH_BLURS_PX] + [(b, 0.0) for b in MATCH_BLURS_PX]:
            ref = normalised(1, pair[1])[vs, us].astype(np.float64)
            misfit = _affine_misfit(_bilinear(normalised(0, pair[0]), uvs), ref)
            if misfit < best[0]:
                best = (misfit, pair)
        blur = best[1]
    return normalised(0, blur[0]), normalised(1, blur[1])[v, u].astype(np.float64), blur


def _dense(
    photo: np.ndarray,
    render: np.ndarray,
    depth: np.ndarray,
    intr: Intrinsics,
    T_render: np.ndarray,
    T_start: np.ndarray,
    T_sfm: np.ndarray,
    s: RefineSettings,
    blur: Blur | None = None,
) -> tuple[np.ndarray, Blur | None]:
    """(pose, matched blur): the direct alignment from ``T_start``, the pose that carries the render's textured
    pixels (their points from the render's depth at ``T_render``) onto the photo's, normalised grey levels
    (the sharper blurred to the other's, ``blur`` or as ``_matched`` finds; an affine brightness between
    them), by Gauss-Newton with Huber weights and the same prior as the features'."""
    grey_p, grey_r = _grey(photo), _grey(render)
    Nr = _normalised(grey_r)
    h, w = depth.shape
    m = DENSE_MARGIN_PX
    v, u = np.mgrid[m : h - m : DENSE_STRIDE, m : w - m : DENSE_STRIDE]
    texture = np.hypot(cv2.Sobel(Nr, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(Nr, cv2.CV_32F, 0, 1, ksize=3))
    box = np.ones((5, 5), np.uint8)
    one_surface = cv2.dilate(depth, box) - cv2.erode(depth, box) < DEPTH_AGREE * 2 * depth
    keep = (depth[v, u] > 0) & (texture[v, u] > DENSE_MIN_TEXTURE) & one_surface[v, u]
    u, v = u[keep], v[keep]
    if len(u) < DENSE_MIN_PIXELS:
        return T_start, blur
    X = (rays_through(intr, u, v) * depth[v, u][:, None]) @ T_render[:3, :3].T + T_render[:3, 3]
    R_sfm, c_sfm = T_sfm[:3, :3], T_sfm[:3, 3]
    prior = np.array([1 / math.radians(s.prior_deg) ** 2] * 3 + [1 / s.prior_m**2] * 3)

    def project(x: np.ndarray) -> np.ndarray:
        return intr.project((X - (c_sfm + x[3:])) @ (R_sfm @ _rotation(x[:3])))

    x = np.concatenate([_rotvec(R_sfm.T @ T_start[:3, :3]), T_start[:3, 3] - c_sfm])
    uv = project(x)
    inside = (uv[:, 0] > 3) & (uv[:, 1] > 3) & (uv[:, 0] < w - 4) & (uv[:, 1] < h - 4)  # the pixels, fixed
    if inside.sum() < DENSE_MIN_PIXELS:
        return T_start, blur
    X, u, v = X[inside], u[inside], v[inside]
    Np, ref, blur = _matched(grey_p, grey_r, u, v, uv[inside], blur)
    gx, gy = cv2.Sobel(Np, cv2.CV_32F, 1, 0, ksize=3) / 8, cv2.Sobel(Np, cv2.CV_32F, 0, 1, ksize=3) / 8
    design = np.column_stack([ref, np.ones(len(ref))])

    def residuals(uv: np.ndarray) -> np.ndarray:
        """The photo's grey levels at ``uv`` less the render's under their best affine brightness."""
        grey = _bilinear(Np, uv)
        a, b = np.linalg.lstsq(design, grey, rcond=None)[0]
        return grey - (a * ref + b)

    def cost(x: np.ndarray, r: np.ndarray) -> float:  # Huber on r / sigma, plus the prior
        z = np.abs(r) / sigma
        c = HUBER_SIGMAS
        return float(np.where(z <= c, 0.5 * z * z, c * z - 0.5 * c * c).sum() + 0.5 * (prior * x * x).sum())

    uv = project(x)
    r = residuals(uv)
    sigma = max(1.4826 * float(np.median(np.abs(r))), 1e-6)  # the scale, fixed: one cost to descend
    f = cost(x, r)
    for _ in range(DENSE_ITERATIONS):
        Gx, Gy = _bilinear(gx, uv), _bilinear(gy, uv)
        J = np.empty((len(r), 6))
        for k in range(6):  # d(pixel)/d(parameter) by forward differences: the lens model as it projects
            dx = np.zeros(6)
            dx[k] = DENSE_STEP
            duv = (project(x + dx) - uv) / DENSE_STEP
            J[:, k] = Gx * duv[:, 0] + Gy * duv[:, 1]
        weight = np.minimum(1.0, HUBER_SIGMAS * sigma / np.maximum(np.abs(r), 1e-12)) / sigma**2
        step = -np.linalg.solve((J * weight[:, None]).T @ J + np.diag(prior), (J * weight[:, None]).T @ r + prior * x)
        for _halving in range(4):  # a step that does not lower the cost is halved, then given up
            uv_new = project(x + step)
            r_new = residuals(uv_new)
            f_new = cost(x + step, r_new)
            if f_new < f:
                break
            step = step / 2
        else:
            break
        x, uv, r, converged = x + step, uv_new, r_new, f - f_new < DENSE_DONE * f
        f = f_new
        if converged:
            break
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R_sfm @ _rotation(x[:3]), c_sfm + x[3:]
    return T, blur


@dataclass(frozen=True)
class Photo:
    """A shot's photo (8 bits, RGB) and its SIFT features, found once for all its rounds."""

    rgb: np.ndarray
    keypoints: np.ndarray  # (N, 2) pixels
    descriptors: np.ndarray | None

    @classmethod
    def of(cls, rgb: np.ndarray) -> Photo:
        kp, des = _sift().detectAndCompute(_grey(rgb), np.full(rgb.shape[:2], 255, np.uint8))
        return cls(rgb, np.array([k.pt for k in kp], dtype=np.float64).reshape(-1, 2), des)


def _sift() -> cv2.SIFT:
    return cv2.SIFT.create(nfeatures=SIFT_FEATURES)


def estimate(
    photo: Photo,
    render: np.ndarray,
    depth: np.ndarray,
    intr: Intrinsics,
    T_local_from_cam: np.ndarray,
    T_sfm: np.ndarray,
    s: RefineSettings,
) -> Estimate:
    """The photo's camera pose from features matched against the render at ``T_local_from_cam`` (the
    render's and depth's pose), regularised towards ``T_sfm``, then aligned directly; both in the mesh's
    local frame."""
    valid = (depth > 0).astype(np.uint8)
    mask = cv2.erode(valid, np.ones((2 * EDGE_PX + 1, 2 * EDGE_PX + 1), np.uint8))
    kp_r, des_r = _sift().detectAndCompute(_grey(render), mask)
    des_p = photo.descriptors
    if des_p is None or des_r is None or len(des_p) < 2 or len(kp_r) < 2:
        return Estimate(None, 0, 0, "no features to match between photo and render")
    pairs = cv2.BFMatcher(cv2.NORM_L2).knnMatch(des_p, des_r, k=2)
    good = [m[0] for m in pairs if len(m) == 2 and m[0].distance < RATIO * m[1].distance]
    uv_p = photo.keypoints[[m.queryIdx for m in good]].reshape(-1, 2)
    uv_r = np.array([kp_r[m.trainIdx].pt for m in good], dtype=np.float64).reshape(-1, 2)
    has_point, X_cam = _render_points(uv_r, depth, intr)
    uv_p, X_cam = uv_p[has_point], X_cam[has_point]
    if len(uv_p) < s.min_inliers:
        return Estimate(None, len(uv_p), 0, f"{len(uv_p)} features matched with depth, fewer than {s.min_inliers}")
    rays = rays_through(intr, uv_p[:, 0], uv_p[:, 1])
    f_px = float(math.sqrt(intr.fx * intr.fy))
    ok, rvec, tvec, inliers = cv2.solvePnPRansac(
        np.ascontiguousarray(X_cam),
        np.ascontiguousarray(rays[:, :2]),
        np.eye(3),
        np.zeros(5),
        np.zeros((3, 1)),
        np.zeros((3, 1)),
        useExtrinsicGuess=True,
        iterationsCount=500,
        reprojectionError=RANSAC_PX / f_px,
        confidence=0.999,
        flags=cv2.SOLVEPNP_ITERATIVE,
    )
    n_in = 0 if inliers is None else len(inliers)
    if not ok or n_in < s.min_inliers:
        return Estimate(None, len(uv_p), n_in, f"{n_in} inliers of {len(uv_p)} matches, fewer than {s.min_inliers}")
    idx = inliers.ravel()
    # PnP gives T_photo_from_render; the photo's pose is T_local_from_render @ inv(that).
    T_photo_from_render = np.eye(4)
    T_photo_from_render[:3, :3], T_photo_from_render[:3, 3] = _rotation(rvec.ravel()), tvec.ravel()
    T_start = T_local_from_cam @ np.linalg.inv(T_photo_from_render)
    X_local = X_cam[idx] @ T_local_from_cam[:3, :3].T + T_local_from_cam[:3, 3]
    T = _regularised(X_local, rays[idx], T_start, T_sfm, f_px, s)
    T_dense, blur = _dense(photo.rgb, render, depth, intr, T_local_from_cam, T, T_sfm, s)
    return Estimate(T_dense, len(uv_p), n_in, blur=blur)


@dataclass(frozen=True)
class Round:
    """One render's registration against the photo: the pose it was rendered from, its shift and NCC."""

    T_local_from_cam: np.ndarray
    alignment: Alignment
    inliers: int = 0  # of the estimate made from this round (0: none made)

    @property
    def shift(self) -> float:
        return shift_px(self.alignment)


@dataclass(frozen=True)
class Refinement:
    """A shot's refinement so far: its SfM pose, its rounds, and (once decided) why it stopped."""

    T_sfm: np.ndarray
    rounds: tuple[Round, ...] = ()
    flag: str | None = None
    final: bool = False  # the render now due is the kept one
    kept: int = 0  # which round's pose is kept
    blur: Blur | None = None  # the direct alignment's matched blur, chosen in the first round

    def best(self) -> int:
        return min(range(len(self.rounds)), key=lambda i: (self.rounds[i].shift, i))

    def record(self, offset: np.ndarray) -> dict[str, object]:
        """What a sample's JSON holds of it: the SfM pose, the correction, inliers, before and after."""
        T_sfm = world_pose(self.T_sfm, offset)
        kept = self.rounds[self.kept]
        moved_m, moved_deg = pose_change(kept.T_local_from_cam, self.T_sfm)
        return {
            "T_world_from_cam_sfm": T_sfm.tolist(),
            "refinement": {
                "correction_m": round(moved_m, 5),
                "correction_deg": round(moved_deg, 5),
                "inliers": self.rounds[0].inliers,  # the first round's PnP (later rounds align directly)
                "rounds": len(self.rounds),
                "before": _registration(self.rounds[0].alignment),
                "after": _registration(kept.alignment),
                "flag": self.flag,
            },
        }


def _registration(a: Alignment) -> dict[str, object]:
    return {"ncc": round(a.subpixel_ncc, 4), "subpixel_shift_px": list(a.subpixel_shift_px)}


def next_pose(
    state: Refinement,
    this: Round,
    photo: Photo,
    render: np.ndarray,
    depth: np.ndarray,
    intr: Intrinsics,
    s: RefineSettings,
) -> tuple[Refinement, np.ndarray | None]:
    """(the state with ``this`` round added, the pose to render next or None: keep this render).

    Rounds go on while the estimate still moves the pose (by CONVERGED_M or CONVERGED_DEG), for ``rounds``
    estimates at most; the last round is kept unless an earlier one lined up better by more than
    ``target_px``."""
    rounds = (*state.rounds, this)
    done = len(rounds) > s.rounds
    est = None
    if not done and len(rounds) == 1:  # the first: features, PnP, then the direct alignment
        est = estimate(photo, render, depth, intr, this.T_local_from_cam, state.T_sfm, s)
    elif not done:  # the render now lies within a fraction of a pixel of the photo: the direct alignment alone
        T, blur = _dense(
            photo.rgb, render, depth, intr, this.T_local_from_cam, this.T_local_from_cam, state.T_sfm, s, state.blur
        )
        est = Estimate(T, 0, rounds[0].inliers, blur=blur)
    if est is not None:
        rounds = (*rounds[:-1], Round(this.T_local_from_cam, this.alignment, est.inliers))
    state = Refinement(state.T_sfm, rounds, blur=est.blur if est is not None and est.blur is not None else state.blur)
    best = state.best()
    last = len(rounds) - 1
    kept = last if this.shift <= rounds[best].shift + s.target_px else best
    if est is None:
        return _keep(state, kept, None)
    if est.T_local_from_cam is None:
        return _keep(state, 0 if last == 0 else kept, est.reason)
    moved_m, moved_deg = pose_change(est.T_local_from_cam, state.T_sfm)
    if moved_m > s.max_m or moved_deg > s.max_deg:
        reason = f"correction {moved_m:.2f} m, {moved_deg:.2f} deg beyond --refine-max {s.max_m:g} {s.max_deg:g}"
        return _keep(state, 0, reason)
    step_m, step_deg = pose_change(est.T_local_from_cam, this.T_local_from_cam)
    if last > 0 and step_m < CONVERGED_M and step_deg < CONVERGED_DEG:
        return _keep(state, kept, None)
    return state, est.T_local_from_cam


def _keep(state: Refinement, kept: int, flag: str | None) -> tuple[Refinement, np.ndarray | None]:
    """Stop: keep round ``kept`` (this render when it is the last; else render its pose once more)."""
    last = len(state.rounds) - 1
    done = Refinement(state.T_sfm, state.rounds, flag, final=kept != last, kept=kept, blur=state.blur)
    return done, None if kept == last else state.rounds[kept].T_local_from_cam
