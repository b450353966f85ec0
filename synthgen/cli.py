"""``synthgen`` command line: argument parsing, config merging, and one-line errors."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from importlib import import_module
from typing import Any

from synthgen.errors import SynthgenError


class _Parser(argparse.ArgumentParser):
    """argparse that reports a usage error in one line, like every other synthgen error."""

    def error(self, message: str) -> None:  # type: ignore[override]
        print(f"{self.prog}: error: {message} (see --help)", file=sys.stderr)
        raise SystemExit(2)


def _add_render(sub: Any) -> None:
    from synthgen.sensors.groups import SensorsConfig  # each sensor's flags: its own

    p = sub.add_parser(
        "render",
        help="render a dataset from a mesh",
        description=(
            "Render RGB + planar depth samples from random camera poses over a mesh (or through a real flight's "
            "shots: --poses) into WebDataset shards. "
            "Flags override settings from --config; defaults are the paper's."
        ),
    )
    p.add_argument("--config", metavar="FILE.yaml", help="YAML file with any of the settings below")
    p.add_argument(
        "--camera",
        metavar="FILE",
        help="intrinsics and distortion from a Kalibr camchain or OpenCV/ROS calibration (YAML/JSON); flags win",
    )
    p.add_argument(
        "--dry-run",
        action="store_true",
        help="sample poses (with --trajectory: plan the sequences) only, no rendering: draw them to --png",
    )
    p.add_argument("--png", metavar="FILE", help="with --dry-run: where to draw (default OUT-dryrun.png)")
    p.add_argument("--mesh", metavar="PATH", help="photogrammetry mesh (.obj, .ply)")
    p.add_argument(
        "--poses",
        metavar="SOURCE",
        help="render a real flight's shots instead of random poses: an OpenSfM reconstruction.json, an "
        "ODM project, Pix4D calibrated_camera_parameters.txt, a COLMAP model, a poses CSV, or a folder of "
        "geotagged drone photos",
    )
    p.add_argument("--images", metavar="DIR", help="with --poses: the flight's photos (default: where SOURCE says)")
    g = p.add_argument_group(
        "photo folders", "--poses PHOTO_DIR: drone photos placed by their GPS and gimbal tags (docs/real-flights.md)"
    )
    g.add_argument("--crs", metavar="CRS", help="the mesh's CRS, e.g. EPSG:32632 (default: its coords.txt or .prj)")
    g.add_argument(
        "--crs-offset",
        type=float,
        nargs="+",
        metavar="M",
        help="E N [H]: the origin the mesh's coordinates are relative to (default: its sidecar's, else 0)",
    )
    g.add_argument(
        "--altitude-reference",
        choices=["absolute", "relative"],
        help="absolute: EXIF GPSAltitude, taken in the mesh's vertical datum (default); relative: DJI's "
        "RelativeAltitude above the take-off point, taken at the surface below the first photo",
    )
    g.add_argument(
        "--altitude-offset", type=float, metavar="M", help="metres added to every photo's altitude or logged height (0)"
    )
    p.add_argument("--n", type=int, metavar="N", help="number of samples (with --poses: the first N shots; all)")
    p.add_argument("--out", metavar="DIR", help="output dataset directory")
    p.add_argument("--seed", type=int, metavar="S", help="random seed (default 0)")
    p.add_argument(
        "--altitude",
        type=float,
        nargs=2,
        metavar=("MIN", "MAX"),
        help="camera height above the surface below, metres (default 1 51)",
    )
    p.add_argument("--tilt", type=float, metavar="DEG", help="bound of the x and y rotations from nadir (22.5)")
    p.add_argument("--yaw", type=float, metavar="DEG", help="bound of the rotation about the optical axis (180)")
    p.add_argument("--up-axis", choices=["z", "y"], help="the mesh file's up axis (default z)")
    p.add_argument("--width", type=int, metavar="W", help="image width, pixels (640)")
    p.add_argument("--height", type=int, metavar="H", help="image height, pixels (480)")
    for name in ("fx", "fy", "cx", "cy"):
        p.add_argument(
            f"--{name}",
            type=float,
            metavar="PX",
            help=f"intrinsic {name} in pixels, OpenCV convention (default: the paper's camera)",
        )
    p.add_argument(
        "--distortion-model",
        choices=["none", "radtan", "equidistant"],
        help="lens model: radtan (OpenCV plumb bob / rational), equidistant (OpenCV fisheye); none",
    )
    p.add_argument(
        "--distortion",
        type=float,
        nargs="+",
        metavar="K",
        help="lens coefficients: radtan k1 k2 p1 p2 [k3 [k4 k5 k6]], equidistant k1 k2 k3 k4",
    )
    p.add_argument(
        "--camera-effects",
        metavar="PRESET|FILE.yaml",
        help="a real camera's effects on the rgb member (exposure, white balance, vignetting, noise, response, "
        "blur, JPEG): a preset (flir-ffy-u3-16s2c, dji-mini-2) or a model file; see docs/camera-effects.md (off)",
    )
    p.add_argument(
        "--outputs",
        metavar="LIST",
        help="what each sample holds: rgb,depth (default), plus normal (surface normals in the camera "
        "frame) and, in sequences, flow (optical flow to the next frame, and its mask)",
    )
    s = p.add_argument_group("sequences", "fly through time instead of rendering stills: see docs/sequences.md")
    s.add_argument(
        "--trajectory",
        metavar="KIND|FILE",
        help="random (a smooth flight in the --altitude/--tilt envelope), survey (a lawnmower), orbit, or a "
        "TUM / timed poses CSV file",
    )
    s.add_argument("--sequences", type=int, metavar="S", help="how many sequences (1)")
    s.add_argument(
        "--frames",
        type=int,
        metavar="K",
        help="frames per sequence (at least 2); a replay (--trajectory FILE) without it renders its span at --rate",
    )
    s.add_argument("--rate", type=float, metavar="HZ", help="frames per second (20)")
    s.add_argument("--max-speed", type=float, metavar="MPS", help="random flights: top speed, m/s (10)")
    s.add_argument("--max-accel", type=float, metavar="MPS2", help="top acceleration, m/s^2 (3)")
    s.add_argument("--max-yaw-rate", type=float, metavar="DPS", help="top yaw rate, deg/s (60)")
    s.add_argument(
        "--flight-height",
        type=float,
        metavar="M",
        help="survey: height above the site's ground; orbit: above its centre (40)",
    )
    s.add_argument("--flight-speed", type=float, metavar="MPS", help="survey (8) and orbit (5) speed, m/s")
    s.add_argument("--orbit-radius", type=float, metavar="M", help="orbit radius (30)")
    sensors = p.add_argument_group("sensors", "beside the camera, their members with every frame")
    SensorsConfig.add_arguments(sensors, s)  # each sensor's own flags (some among the sequences')
    g = p.add_argument_group("flight logs", "--trajectory FILE.ulg / a ROS bag / MCAP: see docs/replay.md")
    g.add_argument("--topic", metavar="TOPIC", help="the bag's pose topic (PoseStamped, Odometry or tf)")
    g.add_argument("--frame", metavar="FRAME", help="with a tf topic: the child frame to follow (e.g. base_link)")
    g.add_argument("--imu-topic", metavar="TOPIC", help="the bag's sensor_msgs/Imu topic (default: the only one)")
    g.add_argument(
        "--anchor",
        type=float,
        nargs="+",
        metavar="X Y [H]",
        help="place a log flown elsewhere: its start at (X, Y) of the mesh, H m above the surface (default: "
        "as logged above its take-off), heading kept",
    )
    g.add_argument(
        "--camera-mount",
        type=float,
        nargs="+",
        metavar="V",
        help="the camera on the airframe: roll pitch yaw deg (default 0 -90 0: nadir, image top forward) or "
        "T_body_from_cam, 16 numbers row-major (body FLU, camera OpenCV)",
    )
    g.add_argument(
        "--at",
        choices=["rate", "captures"],
        help="frames at --rate (default) or at the camera's logged instants (PX4 camera_capture)",
    )
    g.add_argument(
        "--span",
        type=float,
        nargs=2,
        metavar=("T0", "T1"),
        help="replay this window of the file's time, s on its own clock (as the frames' t) (default without "
        "--frames: a PX4 log's airborne span, vehicle_land_detected; a bag's or pose file's whole span)",
    )
    g.add_argument(
        "--strict",
        action="store_const",
        const=True,
        help="refuse a replay whose frames see past the mesh (default: render them, depth 0 where no surface is)",
    )
    p.add_argument("--samples", type=int, metavar="SPP", help="Cycles samples per pixel (1)")
    p.add_argument("--shading", choices=["baked", "lit"], help="baked: texture as emission (default); lit: sun")
    p.add_argument(
        "--renderer",
        choices=["cycles", "host"],
        help="cycles (default); host: baked shading of OBJ, PLY and glTF meshes cast by Embree on the host, no Blender "
        "(docs/rendering.md)",
    )
    p.add_argument("--sun-elevation", type=float, metavar="DEG", help="lit shading: sun elevation (random)")
    p.add_argument("--sun-azimuth", type=float, metavar="DEG", help="lit shading: sun azimuth (random)")
    p.add_argument(
        "--device",
        choices=["cpu", "gpu", "auto", "optix", "cuda"],
        help="Cycles device (auto): gpu takes the first of OptiX, CUDA, HIP, oneAPI, Metal; optix or cuda "
        "only that one",
    )
    p.add_argument("--shard-size", type=int, metavar="K", help="samples per shard (250)")
    p.add_argument("--max-attempts", type=int, metavar="N", help="candidate poses per sample before giving up (1000)")
    p.add_argument(
        "--no-precheck",
        dest="precheck",
        action="store_const",
        const=False,
        help="skip the ray-cast pose check; render and discard instead (the paper's way, slow)",
    )
    p.add_argument(
        "--texture-gsd",
        action="store_const",
        const=True,
        help="record each sample's texture_gsd_m, pixel_gsd_m and blur_ratio (texel over pixel footprint) in its "
        "JSON; with --dry-run, draw the ratio against altitude (docs/camera-effects.md)",
    )
    p.add_argument(
        "--max-blur",
        type=float,
        metavar="R",
        help="random stills: reject candidate poses whose blur ratio is above R (1: no texel larger than a "
        "pixel); implies --texture-gsd",
    )
    p.add_argument(
        "--refine-poses",
        action="store_const",
        const=True,
        help="twins (--poses with photos): register each shot's render to its photo and render again from the "
        "corrected pose, until they line up (docs/real-flights.md)",
    )
    p.add_argument(
        "--refine-max",
        type=float,
        nargs=2,
        metavar=("M", "DEG"),
        help="with --refine-poses: a correction beyond M metres or DEG degrees keeps the SfM pose and flags the "
        "shot (1 2)",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=1,
        metavar="N",
        help="Blender sessions at once: local processes, or Ray tasks with --backend ray (1)",
    )
    p.add_argument("--backend", choices=["local", "ray"], default="local", help="where workers run (local)")
    p.add_argument("--ray-address", metavar="ADDR", help="Ray cluster to join (default: start a local one)")
    p.add_argument(
        "--shard-index",
        type=int,
        metavar="I",
        help="render only shards j with j mod K == I (default: $SLURM_ARRAY_TASK_ID)",
    )
    p.add_argument("--num-shards", type=int, metavar="K", help="number of parts (default: $SLURM_ARRAY_TASK_COUNT)")
    p.add_argument(
        "--blender",
        metavar="PATH",
        help="render with this standalone Blender binary (5.x or 3.4+) instead of the bpy module",
    )
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=_cmd_render)


def _add_merge_verify(sub: Any) -> None:
    p = sub.add_parser(
        "merge",
        help="write the manifest once every part of a sharded job is done",
        description="Write DIR/manifest.json after all SLURM/--shard-index parts finished; "
        "names the unfinished shards otherwise.",
    )
    p.add_argument("dir", metavar="DIR")
    p.set_defaults(func=_cmd_merge)
    p = sub.add_parser(
        "verify",
        help="check a dataset: checksums, decoding, depth, poses",
        description="Check manifest, shard checksums, that every sample decodes with the members "
        "the job promised, depth is finite and positive (0 off the mesh in a flight's "
        "twin), and poses lie within the configured ranges. Exit 1 on any problem.",
    )
    p.add_argument("dir", metavar="DIR")
    p.set_defaults(func=_cmd_verify)


def _cmd_merge(args: argparse.Namespace) -> int:
    from pathlib import Path

    from synthgen.job.output import finalize

    manifest = finalize(Path(args.dir))
    print(
        f"wrote {args.dir}/manifest.json: {manifest['num_samples']} samples in {len(manifest['shards'])} shards",
        file=sys.stderr,
    )
    return 0


def _cmd_verify(args: argparse.Namespace) -> int:
    from synthgen.dataset.reader import read_manifest
    from synthgen.dataset.verify import verify
    from synthgen.sensors.plugins import load_recorded

    load_recorded(read_manifest(args.dir))  # the channels of the job's own sensors (--sensor), if any
    problems, checked = verify(args.dir)
    for problem in problems:
        print(f"{args.dir}: {problem}", file=sys.stderr)
    if problems:
        print(f"synthgen: error: {len(problems)} problem(s) in {args.dir}", file=sys.stderr)
        return 1
    print(f"{args.dir}: OK, {checked} samples verified", file=sys.stderr)
    return 0


def _render_settings(args: argparse.Namespace) -> dict[str, Any]:
    """Settings in rising precedence: defaults, --config, --camera or --rig's cam0 (at the resolution asked), flags."""
    from synthgen.camera.calibration import load_camera
    from synthgen.config import FLAT, TUPLE_SETTINGS, load_yaml, parse_outputs

    settings = load_yaml(args.config) if args.config else {}
    flags = {name: getattr(args, name) for name in FLAT if getattr(args, name, None) is not None}
    for name in TUPLE_SETTINGS:
        if name in flags:
            flags[name] = tuple(flags[name])
    if "outputs" in flags:
        flags["outputs"] = parse_outputs(flags["outputs"])
    if flags.get("distortion_model") == "none":  # a pinhole asked for over a calibrated lens
        flags.setdefault("distortion", ())
    pixels = [k for k in ("fx", "fy", "cx", "cy") if k in settings and k not in flags]
    resized = [k for k in ("width", "height") if k in flags and flags[k] != settings.get(k, flags[k])]
    if pixels and resized:  # a preset's intrinsics are pixels at its own size: the view would change
        print(
            f"synthgen: warning: {args.config} gives {', '.join(pixels)} in pixels at "
            f"{settings.get('width', 640)}x{settings.get('height', 480)}; at the "
            f"{'/'.join('--' + k for k in resized)} asked they are used unscaled, which changes the field "
            "of view (give --fx/--fy/--cx/--cy too, or --camera FILE, which scales)",
            file=sys.stderr,
        )
    size = {**settings, **flags}
    if args.camera:
        settings.update(load_camera(args.camera).resized(size.get("width"), size.get("height")).settings())
    if size.get("rig"):  # a rig's cam0 is the job's camera
        if args.camera:
            raise SynthgenError(f"--rig {size['rig']} holds the job's camera (its cam0): leave --camera out")
        from synthgen.camera.rig import load_rig

        cam0 = load_rig(size["rig"])[0].calibration
        settings.update(cam0.resized(size.get("width"), size.get("height")).settings())
    settings.update(flags)
    return settings


def _cmd_render(args: argparse.Namespace) -> int:
    from synthgen.config import make_config

    config = make_config(_render_settings(args))  # bad settings fail here, before the renderer's imports
    from synthgen.job.output import Part
    from synthgen.job.parallel import slurm_part
    from synthgen.job.run import render

    if args.dry_run:
        from synthgen.commands.preview import dry_run, format_dry_run

        print(format_dry_run(dry_run(config, args.png or f"{str(config.out).rstrip('/')}-dryrun.png")), file=sys.stderr)
        return 0
    if args.shard_index is not None or args.num_shards is not None:
        if args.shard_index is None or args.num_shards is None:
            raise SynthgenError("--shard-index and --num-shards go together")
        part = Part(args.shard_index, args.num_shards)
    else:
        part = Part(*(slurm_part() or (0, 1)))
    summary = render(
        config,
        progress=not args.quiet,
        blender=args.blender,
        workers=args.workers,
        backend=args.backend,
        ray_address=args.ray_address,
        part=part,
    )
    if not args.quiet:
        if summary.manifest is None:
            print(
                f"part {part.index} of {part.count} done ({summary.rendered_now} frames rendered now); the "
                f"manifest is written when the last part finishes, or by: synthgen merge {config.out}",
                file=sys.stderr,
            )
        else:
            print(report(summary), file=sys.stderr)
    elif summary.stats and (summary.stats.get("imu_check") or {}).get("warning"):  # a frame mistake: said anyway
        print(f"synthgen: warning: {summary.stats['imu_check']['warning']}", file=sys.stderr)
    return 0


NAMED_SHOTS = 5  # misregistered shots the summary names; the manifest lists them all


def shift_words(shift_px: list[float]) -> str:
    """A sub-pixel shift [dx, dy] in words: where the render's content lies against the photo's."""
    dx, dy = shift_px
    return f"{abs(dx):.2f} px {'left' if dx < 0 else 'right'}, {abs(dy):.2f} px {'up' if dy < 0 else 'down'}"


def alignment_line(alignment: dict[str, Any]) -> str:
    """The job's median sub-pixel shift (a systematic offset shows there), then the shots whose
    sub-pixel shift is ``MISREGISTERED_PX`` or more long, by index and photo (``stats.alignment``)."""
    from synthgen.camera.alignment import MISREGISTERED_PX

    dx, dy = alignment["subpixel_shift_median_px"]
    median = f"median sub-pixel shift [{dx:+.2f}, {dy:+.2f}] px (the render {shift_words([dx, dy])} of the photo)"
    off = list(zip(alignment["misregistered"], alignment["misregistered_photos"]))
    if not off:
        return f"{median}; no shot {MISREGISTERED_PX:g} px or more off its photo"
    named = ", ".join(f"{i} ({photo})" for i, photo in off[:NAMED_SHOTS])
    more = f" and {len(off) - NAMED_SHOTS} more" if len(off) > NAMED_SHOTS else ""
    shots = "1 shot looks" if len(off) == 1 else f"{len(off)} shots look"
    return (
        f"{median}; {shots} misregistered, {MISREGISTERED_PX:g} px or more off the photo: {named}{more} "
        "(see subpixel_shift_px in the shot's JSON)"
    )


def _twin_report(s: dict[str, Any], cfg: dict[str, Any]) -> list[str]:
    a = s["alignment"]
    aligned = (
        f"photo/render gradient NCC median {a['ncc_median']:.3f}, min {a['ncc_min']:.3f}; {alignment_line(a)}"
        if s["photos"]
        else "no photos found: nothing to align"
    )
    return [
        f"{s['shots']} shots, {s['photos']} with their photo; depth on "
        f"{100 * s['valid_fraction']['mean']:.1f}% of the pixels on average "
        f"(min {100 * s['valid_fraction']['min']:.1f}%)",
        aligned,
        *refinement_lines(s),
        *blur_lines(s, cfg),
    ]


def refinement_lines(s: dict[str, Any]) -> list[str]:
    """--refine-poses: the registration before and after, the corrections, the flagged shots."""
    r = s.get("refinement")
    if r is None:
        return []
    shift, ncc, moved = r["shift_median_px"], r["ncc_median"], r["correction_median"]
    line = (
        f"poses refined on {r['shots']} shots: sub-pixel shift median {shift['before']:.2f} px before, "
        f"{shift['after']:.2f} px after; NCC median {ncc['before']:.3f} -> {ncc['after']:.3f}; corrections median "
        f"{moved['m']:.3f} m, {moved['deg']:.3f} deg"
    )
    if not r["flagged"]:
        return [line + "; none flagged"]
    named = "; ".join(f"{i}: {why}" for i, why in list(zip(r["flagged"], r["flags"]))[:NAMED_SHOTS])
    more = f" and {len(r['flagged']) - NAMED_SHOTS} more" if len(r["flagged"]) > NAMED_SHOTS else ""
    return [line, f"{len(r['flagged'])} shots flagged, kept their SfM pose ({named}{more})"]


def _stills_report(s: dict[str, Any], cfg: dict[str, Any]) -> list[str]:
    rej = s["rejected"]
    alt, nadir = s["altitude_m"], s["off_nadir_deg"]
    lo, hi = cfg["altitude"]
    return [
        f"candidates {s['candidates']}, accepted {100 * s['acceptance_rate']:.1f}% (rejected: "
        f"{rej['no_surface']} no surface below, {rej['precheck']} saw past the mesh, "
        f"{rej['render']} rendered background" + (f", {rej['blur']} too blurry)" if "blur" in rej else ")"),
        f"altitude above ground [m]: mean {alt['mean']:.1f}, p5 {alt['p5']:.1f}, p50 {alt['p50']:.1f}, "
        f"p95 {alt['p95']:.1f} (sampled uniform in {lo:g}..{hi:g}, mean {(lo + hi) / 2:g})",
        f"off-nadir angle [deg]: mean {nadir['mean']:.1f}, p95 {nadir['p95']:.1f}, max {nadir['max']:.1f} "
        f"(x and y tilts uniform in +-{cfg['tilt']:g})",
        *blur_lines(s, cfg),
    ]


def blur_lines(s: dict[str, Any], cfg: dict[str, Any]) -> list[str]:
    """The blur ratio's line, where the samples record it (``--texture-gsd``, ``--max-blur``)."""
    if "blur_ratio" not in s:
        return []
    r, t, p = s["blur_ratio"], s["texture_gsd_m"], s["pixel_gsd_m"]
    if r is None:
        return ["blur ratio unavailable: the mesh has no UV-mapped texture"]
    bound = ""
    if "max_blur" in cfg:
        bound = f"; {s['rejected']['blur']} candidates rejected above --max-blur {cfg['max_blur']:g}"
    return [
        f"blur ratio (texture GSD / pixel GSD): median {r['median']:.2f}, min {r['min']:.2f}, max {r['max']:.2f} "
        f"(texels {t['median']:.3f} m, pixels {p['median']:.4f} m median){bound}"
    ]


def _sequence_report(s: dict[str, Any], cfg: dict[str, Any]) -> list[str]:
    from synthgen.poses.sequence import sequence_report

    return [*sequence_report(s, cfg), *blur_lines(s, cfg)]


# By the kind of the dataset's pose source: what its frame time is per, and the summary's lines after
# "wrote ..." (a random search renders only the frames it accepts).
# The summary's lines of each kind of dataset, by its name (``synthgen.dataset.kinds``; the unit is the kind's).
REPORTS = {"stills": _stills_report, "twin": _twin_report, "sequence": _sequence_report}


def report(summary: Any) -> str:
    """The end-of-job summary: what was written, and how rejection shaped the poses (or the photos align)."""
    from synthgen.dataset.kinds import kind_of

    kind = kind_of(summary.manifest)
    unit, lines = kind.summary_unit, REPORTS[kind.name]
    per_frame = summary.seconds / summary.rendered_now if summary.rendered_now else float("nan")
    wrote = (
        f"wrote {summary.num_samples} samples to {summary.out} ({len(summary.manifest['shards'])} shards); "
        f"rendered {summary.rendered_now} now in {summary.seconds:.1f} s ({per_frame:.3f} s {unit})"
    )
    return "\n".join([wrote, *lines(summary.stats, summary.manifest["config"])])


# Commands whose modules are heavy (matplotlib, trimesh, rerun, torch), by name: (the module whose
# ``register(subparsers)`` adds it, its one-line help). Only the command being run imports its module, so
# ``synthgen render`` and ``synthgen --help`` start in a fraction of a second; tests/test_cli.py checks
# that these help lines are the ones the modules register.
LAZY_COMMANDS: dict[str, tuple[str, str]] = {
    "preview": ("synthgen.commands.preview", "draw a dataset's samples, camera poses and histograms into a PNG"),
    "export": (
        "synthgen.commands.export",
        ("write a dataset as plain folders, the paper's blearn layout, or a sequence dataset as EuRoC / TUM"),
    ),
    "inspect": ("synthgen.commands.inspect_mesh", "what a mesh holds and which altitudes can see it whole"),
    "eval-realism": (
        "synthgen.commands.realism",
        "how close a twin's renders are to their photos: SSIM, CIEDE2000, sharpness",
    ),
    "fit-camera": (
        "synthgen.commands.realism",
        "fit camera effects to a twin: exposure, white balance, gamma, vignetting, noise, blur, JPEG",
    ),
    "view": ("synthgen.commands.view", "see a dataset in 3D in Rerun: mesh, cameras, images, depth as points"),
    "train": ("synthgen.train.cli", "train the radar-fused depth network on synthgen datasets"),
    "eval": ("synthgen.train.cli", "evaluate a checkpoint: AbsRel, delta1, RMSE per dataset"),
}


def _command_of(argv: Sequence[str]) -> str | None:
    """The subcommand ``argv`` asks for (its first word that is not an option), if any."""
    return next((word for word in argv if not word.startswith("-")), None)


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The whole CLI; with ``argv``, only the lazy command it names is registered in full (the others
    keep their names and help, so ``--help`` lists them all)."""
    parser = _Parser(prog="synthgen", description="Synthetic RGB + metric depth data from photogrammetry meshes.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)
    _add_render(sub)
    _add_merge_verify(sub)
    wanted = _command_of(argv) if argv is not None else None
    modules = {module for name, (module, _) in LAZY_COMMANDS.items() if argv is None or name == wanted}
    for module in sorted(modules):
        try:
            register = import_module(module).register
        except ImportError as exc:  # the train extra (torch) not installed: the commands say so when run
            if not module.startswith("synthgen.train") or (exc.name or "").startswith("synthgen"):
                raise
            continue
        register(sub)
    for name, (module, help_line) in LAZY_COMMANDS.items():
        if name not in sub.choices:  # named in --help; run, it is registered in full, or says what is missing
            placeholder = sub.add_parser(name, help=help_line, add_help=False)
            placeholder.add_argument("rest", nargs=argparse.REMAINDER)
            placeholder.set_defaults(func=lambda args, module=module: _unavailable(args.command, module))
    return parser


def _unavailable(command: str, module: str) -> int:
    raise SynthgenError(
        f'synthgen {command} needs the train extra ({module} could not be imported): pip install -e ".[train]"'
    )


def main(argv: Sequence[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser(argv).parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except SynthgenError as exc:
        print(f"synthgen: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("synthgen: interrupted; run the same command again to resume", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
