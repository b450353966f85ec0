"""Render settings: one plain dataclass, its defaults (the paper's), YAML loading and validation.

Everything that decides a dataset's bytes lives here, so the resolved config written to the
manifest is enough to reproduce the dataset and to refuse mixing two different ones.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from synthgen.camera.camfx import CameraEffects, load_effects
from synthgen.camera.model import Distortion, Intrinsics
from synthgen.errors import SynthgenError
from synthgen.mesh.geodesy import ALTITUDE_REFERENCES
from synthgen.sensors.cameras import rig_cameras
from synthgen.sensors.context import JobFacts
from synthgen.sensors.groups import SensorsConfig
from synthgen.settings import Group, build, group, paths, tuple_settings
from synthgen.yamlfile import read_yaml

if TYPE_CHECKING:
    from synthgen.camera.refine import RefineSettings
    from synthgen.dataset.kinds import DatasetKind
    from synthgen.sensors.rig import Rig

# The paper's camera: a 4.1439 mm lens on a 4.968 x 3.726 mm sensor, at 640 x 480 pixels.
PAPER_FOCAL_MM = 4.1439
PAPER_SENSOR_MM = (4.968, 3.726)
DEFAULT_SIZE = (640, 480)
# What only the random search uses: a flight's dataset does not depend on them.
SEARCH_SETTINGS = ("altitude", "tilt", "yaw", "max_attempts", "precheck")

SHADINGS = ("baked", "lit")
RENDERERS = ("cycles", "host")
DEVICES = ("cpu", "gpu", "auto", "optix", "cuda")  # optix / cuda: that GPU backend only
UP_AXES = ("z", "y")
OUTPUTS = ("rgb", "depth", "normal", "flow")  # what a sample may hold, in this order; rgb and depth always
DEFAULT_OUTPUTS = ("rgb", "depth")
TRAJECTORIES = ("random", "survey", "orbit")  # planned flights; anything else names a TUM or timed poses CSV file
# What only a sequence flown from a flight log uses: left out of the record where not given, so that
# the records of other sequence jobs stay as they were.
# (--altitude-offset, --crs and --crs-offset are PLACEMENT_SETTINGS, shared with photo folders.)
LOG_SETTINGS = ("topic", "frame", "imu_topic", "anchor", "camera_mount", "at")
AT_CHOICES = ("rate", "captures")
# What only a replay (--trajectory FILE: a flight log or a pose file) uses: left out of the record while
# unset (``span`` None, ``strict`` False), so that the records of jobs made before they existed stay as they were.
REPLAY_SETTINGS = ("span", "strict")


@dataclass(frozen=True)
class CameraConfig(Group):
    """The camera: its size, pinhole, lens and effects. ``None`` intrinsics mean "the paper's camera"."""

    KEYS: ClassVar[dict[str, str]] = {"effects": "camera_effects"}

    width: int | None = None  # None: 640 x 480, the paper's; with poses, the photos' own size
    height: int | None = None
    fx: float | None = None
    fy: float | None = None
    cx: float | None = None
    cy: float | None = None
    distortion_model: str = "none"  # none | radtan | equidistant (see synthgen.camera.model)
    distortion: tuple[float, ...] = ()  # coefficients in the calibration tools' order
    effects: str | None = None  # a camera effects preset or YAML file (camera.camfx); None: ideal camera


@dataclass(frozen=True)
class RenderingConfig(Group):
    """What renders (Cycles, or the host for baked meshes) and how: samples, shading, the sun, the device."""

    samples: int = 1
    shading: str = "baked"
    renderer: str = "cycles"  # cycles | host (synthgen.render.host: baked OBJ, PLY and glTF meshes, one sample a pixel)
    sun_elevation: float | None = None  # degrees; None draws one per sample (lit shading only)
    sun_azimuth: float | None = None
    device: str = "auto"


@dataclass(frozen=True)
class OutputConfig(Group):
    """What a sample holds and how the dataset is cut into shards."""

    outputs: tuple[str, ...] = DEFAULT_OUTPUTS  # rgb and depth, plus normal (surface normals, camera frame), flow
    # The texture's resolution against the camera's (synthgen.poses.gsd): record texture_gsd_m, pixel_gsd_m and
    # blur_ratio per sample.
    texture_gsd: bool = False
    shard_size: int = 250


@dataclass(frozen=True)
class SearchConfig(Group):
    """Random still poses (the paper's search): the envelope and the search's budget."""

    altitude: tuple[float, float] = (1.0, 51.0)  # metres above the uppermost surface below the camera
    tilt: float = 22.5  # degrees, bound of each of the two rotations about the camera's x and y axes
    yaw: float = 180.0  # degrees, bound of the rotation about the camera's optical axis
    max_attempts: int = 1000  # candidate poses per sample before giving up on the mesh
    precheck: bool = True  # ray-cast candidate poses before rendering (off = the paper's render-and-discard)
    max_blur: float | None = None  # rejects candidate poses whose texel-to-pixel ratio is above it


@dataclass(frozen=True)
class TwinConfig(Group):
    """A real flight's shots (``--poses``), their photos, and each shot registered to its photo."""

    poses: str | None = None  # a real flight's reconstruction: render its shots instead of random poses
    images: str | None = None  # where that flight's photos are (default: where the reconstruction says)
    # Each shot's pose registered to its photo (synthgen.camera.refine); --refine-max M DEG bounds it.
    refine_poses: bool = False
    refine_max: tuple[float, float] | None = None


@dataclass(frozen=True)
class PlacementConfig(Group):
    """A photo folder's GPS or a flight log on the mesh (each None: left out of the record): the mesh's CRS and
    origin (default: its sidecars), which altitude (absolute: EXIF GPSAltitude; relative: DJI's
    RelativeAltitude above the take-off point), and metres added to it."""

    crs: str | None = None
    crs_offset: tuple[float, ...] | None = None
    altitude_reference: str | None = None
    altitude_offset: float | None = None


@dataclass(frozen=True)
class SequenceConfig(Group):
    """Sequences instead of stills: the trajectory, how many frames at which rate, and the planners' bounds."""

    trajectory: str | None = None  # random | survey | orbit | a TUM / timed CSV file or flight log
    sequences: int = 1  # with a trajectory: how many, each of ``frames`` frames (n = sequences x frames)
    frames: int = 0
    rate: float = 20.0  # frames per second (the paper's rig records at 20 Hz)
    max_speed: float = 10.0  # m/s, random flights (DJI Mini 2, Normal mode)
    max_accel: float = 3.0  # m/s^2
    max_yaw_rate: float = 60.0  # deg/s
    flight_height: float = 40.0  # survey and orbit: metres above the site's ground (survey) or the centre (orbit)
    flight_speed: float | None = None  # survey and orbit: m/s (None: 8 for a survey, 5 for an orbit)
    orbit_radius: float = 30.0  # metres


@dataclass(frozen=True)
class LogConfig(Group):
    """A flight log or pose file as the trajectory (PX4 ULog, ROS 1/2 bag, MCAP; see docs/replay.md)."""

    topic: str | None = None  # the bag's pose topic (PoseStamped, Odometry, TFMessage)
    frame: str | None = None  # with a tf topic: the child frame to follow
    imu_topic: str | None = None  # the bag's sensor_msgs/Imu topic
    anchor: tuple[float, ...] | None = None  # X Y [H]: the log's start at (X, Y), H above the surface
    camera_mount: tuple[float, ...] | None = None  # roll pitch yaw deg, or T_body_from_cam (16); None: nadir
    at: str | None = None  # rate (default: frames at --rate) | captures (the camera's logged instants)
    # The window of the file's time to render (T0, T1 in its own clock; None: with --frames, from its first
    # pose; without, its airborne span), and whether a frame that sees past the mesh refuses the job (strict)
    # or is rendered with depth 0 there (the default: a replay is a record).
    span: tuple[float, ...] | None = None
    strict: bool = False


# What only a sequence job uses (its group's): a stills or flight dataset's record leaves them out.
SEQUENCE_SETTINGS = tuple(paths(SequenceConfig))
# How a photo folder's GPS lands on the mesh (its group's): left out of a record while unset.
PLACEMENT_SETTINGS = tuple(paths(PlacementConfig))


@dataclass(frozen=True)
class RenderConfig(Group):
    """Settings of one ``synthgen render`` job, in groups. ``RenderConfig.of(mesh=..., n=100, out=...)`` builds one
    from flat settings (the names of the CLI's flags, of a ``--config`` YAML and of the recorded settings);
    ``config.replace(width=320)`` changes some of them."""

    mesh: str
    n: int
    out: str
    seed: int = 0
    up_axis: str = "z"
    camera: CameraConfig = group(CameraConfig)
    render: RenderingConfig = group(RenderingConfig)
    output: OutputConfig = group(OutputConfig)
    search: SearchConfig = group(SearchConfig)
    twin: TwinConfig = group(TwinConfig)
    placement: PlacementConfig = group(PlacementConfig)
    sequence: SequenceConfig = group(SequenceConfig)
    log: LogConfig = group(LogConfig)
    sensors: SensorsConfig = group(SensorsConfig)

    @classmethod
    def of(cls, **settings: Any) -> RenderConfig:
        """From flat settings (``width=320, shading="lit"``); TypeError for a name that is no setting."""
        unknown = sorted(set(settings) - set(FLAT))
        if unknown:
            raise TypeError(f"unexpected setting(s) {', '.join(map(repr, unknown))}")
        missing = [name for name in ("mesh", "n", "out") if name not in settings]
        if missing:
            raise TypeError(f"missing required setting(s) {', '.join(map(repr, missing))}")
        return build(cls, settings)

    def flat(self) -> dict[str, Any]:
        """The settings by their flat names, values as held (tuples)."""
        out: dict[str, Any] = {}
        for key, path in FLAT.items():
            value: Any = self
            for name in path:
                value = getattr(value, name)
            out[key] = value
        return out

    def get(self, key: str) -> Any:
        """One setting by its flat name."""
        value: Any = self
        for name in FLAT[key]:
            value = getattr(value, name)
        return value

    def replace(self, **changes: Any) -> RenderConfig:
        """The same settings with some changed, by their flat names."""
        unknown = sorted(set(changes) - set(FLAT))
        if unknown:
            raise TypeError(f"unexpected setting(s) {', '.join(map(repr, unknown))}")
        return build(RenderConfig, {**self.flat(), **changes})

    def resolved(self) -> RenderConfig:
        """The same settings with the camera's defaults filled in (what the manifest records)."""
        w, h = self.camera.width or DEFAULT_SIZE[0], self.camera.height or DEFAULT_SIZE[1]
        # The paper's lens across the image width; square pixels, so other aspect ratios keep its
        # horizontal field of view (at 640 x 480 fx = fy = 533.84 px, matching its 4:3 sensor).
        fx = float(self.camera.fx if self.camera.fx is not None else PAPER_FOCAL_MM / PAPER_SENSOR_MM[0] * w)
        return self.replace(
            width=w,
            height=h,
            altitude=(float(self.search.altitude[0]), float(self.search.altitude[1])),
            distortion=tuple(float(c) for c in self.camera.distortion),
            outputs=tuple(name for name in OUTPUTS if name in self.output.outputs),  # one order: one dataset
            fx=fx,
            fy=float(self.camera.fy if self.camera.fy is not None else fx),
            cx=float(self.camera.cx if self.camera.cx is not None else (w - 1) / 2.0),
            cy=float(self.camera.cy if self.camera.cy is not None else (h - 1) / 2.0),
            # A shard holds whole sequences: its size rounded up to a multiple of the frames.
            shard_size=(
                -(-self.output.shard_size // self.sequence.frames) * self.sequence.frames
                if self.sequence.trajectory and self.sequence.frames > 0
                else self.output.shard_size
            ),
        )

    def validate(self) -> None:
        """Raise SynthgenError naming the first bad setting."""
        if self.n <= 0 and not (self.twin.poses and self.n == 0):  # 0 with poses: every shot
            raise SynthgenError(f"--n must be a positive number of samples, got {self.n}")
        lo, hi = self.search.altitude
        if not (0 < lo <= hi):
            raise SynthgenError(f"--altitude MIN MAX must satisfy 0 < MIN <= MAX, got {lo:g} {hi:g}")
        if not (0 <= self.search.tilt < 90):
            raise SynthgenError(f"--tilt must be in [0, 90) degrees, got {self.search.tilt:g}")
        if not (0 <= self.search.yaw <= 180):
            raise SynthgenError(f"--yaw must be in [0, 180] degrees, got {self.search.yaw:g}")
        if self.up_axis not in UP_AXES:
            raise SynthgenError(f"--up-axis must be one of {', '.join(UP_AXES)}, got {self.up_axis!r}")
        if any(v is not None and v <= 0 for v in (self.camera.width, self.camera.height)):
            w, h = (d if v is None else v for v, d in zip((self.camera.width, self.camera.height), DEFAULT_SIZE))
            raise SynthgenError(f"--width and --height must be positive, got {w}x{h}")
        for name in ("fx", "fy"):
            value = self.get(name)
            if value is not None and not value > 0:
                raise SynthgenError(f"--{name} must be positive, got {value:g}")
        if not (
            isinstance(self.camera.distortion, (tuple, list))
            and all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in self.camera.distortion)
        ):
            raise SynthgenError(f"--distortion must be a list of numbers, got {self.camera.distortion!r}")
        _check_outputs(self.output.outputs)
        intrinsics_of(self)  # the lens: coefficient count, and no fold inside the image
        if self.render.samples < 1:
            raise SynthgenError(f"--samples must be at least 1, got {self.render.samples}")
        if self.render.shading not in SHADINGS:
            raise SynthgenError(f"--shading must be one of {', '.join(SHADINGS)}, got {self.render.shading!r}")
        self._validate_renderer()
        if self.render.device not in DEVICES:
            raise SynthgenError(f"--device must be one of {', '.join(DEVICES)}, got {self.render.device!r}")
        if self.output.shard_size < 1:
            raise SynthgenError(f"--shard-size must be at least 1, got {self.output.shard_size}")
        if self.search.max_attempts < 1:
            raise SynthgenError(f"max_attempts must be at least 1, got {self.search.max_attempts}")
        if self.render.sun_elevation is not None and not (0 < self.render.sun_elevation <= 90):
            raise SynthgenError(f"sun_elevation must be in (0, 90] degrees, got {self.render.sun_elevation:g}")
        effects = effects_of(self)
        self._validate_rolling_shutter(effects)
        self._validate_placement()
        self._validate_blur()
        self._validate_sequence()
        self.sensors.check(self._facts(effects))  # each sensor's model, mount and files, then --sensor's
        if self.refinement() is not None and not self.twin.poses:
            raise SynthgenError(
                "--refine-poses registers a twin's shots to their photos: it needs --poses (a flight with photos)"
            )

    def _facts(self, effects: CameraEffects | None) -> JobFacts:
        camera = intrinsics_of(self)
        rig = self.sensors.cameras.rig
        return JobFacts(
            effects=effects,
            sequence=self.sequence.trajectory is not None,
            camera=camera,
            twin=bool(self.twin.poses),
            rig=rig_cameras(rig, camera) if isinstance(rig, str) else (),
        )

    def _validate_renderer(self) -> None:
        """The host renderer makes baked shading's pixels of OBJ, PLY and glTF meshes; the rest stays Cycles'."""
        renderer = self.render.renderer
        if renderer not in RENDERERS:
            raise SynthgenError(f"--renderer must be one of {', '.join(RENDERERS)}, got {renderer!r}")
        if renderer == "cycles":
            return
        from synthgen.mesh.surface import HOST_FORMATS

        why = (
            "lit shading (it renders --shading baked)"
            if self.render.shading != "baked"
            else f"{self.render.samples} samples a pixel (it casts one ray through each pixel centre)"
            if self.render.samples != 1
            else f"a {Path(self.mesh).suffix or 'suffix-less'} mesh (it reads {', '.join(HOST_FORMATS)})"
            if Path(self.mesh).suffix.lower() not in HOST_FORMATS
            else None
        )
        if why is not None:
            raise SynthgenError(f"--renderer host does not render {why}: use --renderer cycles")

    def _validate_blur(self) -> None:
        max_blur = self.search.max_blur
        if max_blur is not None and not (max_blur > 0 and np.isfinite(max_blur)):
            raise SynthgenError(
                f"--max-blur must be a positive ratio of texel to pixel footprint (e.g. 1), got {max_blur:g}"
            )
        if max_blur is not None and (self.twin.poses or self.sequence.trajectory):
            raise SynthgenError(
                "--max-blur rejects random still poses; a flight's or a sequence's poses are not drawn: use "
                "--texture-gsd to record the ratio"
            )

    def _validate_rolling_shutter(self, effects: CameraEffects | None) -> None:
        """What reads a frame's depth as one pose's refuses a rolling shutter (each row from its own pose)."""
        if effects is None or effects.readout_time_s is None:
            return
        if "flow" in self.output.outputs:
            raise SynthgenError(
                f"--outputs flow assumes one camera pose per frame, but camera effects {effects.name} have a rolling "
                "shutter (readout_time_s): leave flow out or the readout"
            )

    def _validate_placement(self) -> None:
        """A photo folder's placement settings: only with --poses, each well-formed."""
        given = [f"--{k.replace('_', '-')}" for k in PLACEMENT_SETTINGS if self.get(k) is not None]
        log = (
            self.sequence.trajectory is not None and self.sequence.trajectory not in TRAJECTORIES
        )  # a flight log's placement
        if given and not self.twin.poses and not log:
            raise SynthgenError(
                f"{', '.join(given)} place a photo folder's GPS positions or a flight log: give --poses PHOTO_DIR "
                "or --trajectory FILE"
            )
        if log and self.placement.altitude_reference is not None:
            raise SynthgenError("--altitude-reference is for photo folders: a flight log's heights are its own")
        if (
            self.placement.altitude_reference is not None
            and self.placement.altitude_reference not in ALTITUDE_REFERENCES
        ):
            raise SynthgenError(
                f"--altitude-reference must be one of {', '.join(ALTITUDE_REFERENCES)}, got "
                f"{self.placement.altitude_reference!r}"
            )
        if self.placement.altitude_offset is not None and not np.isfinite(self.placement.altitude_offset):
            raise SynthgenError(f"--altitude-offset must be a number of metres, got {self.placement.altitude_offset}")
        if self.placement.crs_offset is not None and not (
            2 <= len(self.placement.crs_offset) <= 3
            and np.isfinite(np.asarray(self.placement.crs_offset, dtype=float)).all()
        ):
            raise SynthgenError(f"--crs-offset takes E N [H] in metres, got {list(self.placement.crs_offset)}")

    def _validate_sequence(self) -> None:
        """A sequence's settings, or none of them without a trajectory: one line for the first bad one."""
        if self.sequence.trajectory is None:
            if "flow" in self.output.outputs:
                raise SynthgenError(
                    "--outputs flow needs a sequence: give --trajectory KIND --frames K (flow goes "
                    "from each frame to the next of its sequence)"
                )
            self._validate_replay()
            return
        if self.twin.poses:
            raise SynthgenError("--trajectory and --poses are two pose sources: give one")
        if self.sequence.trajectory not in TRAJECTORIES and not Path(self.sequence.trajectory).exists():
            raise SynthgenError(
                f"--trajectory must be one of {', '.join(TRAJECTORIES)}, a TUM / timed poses CSV file or a "
                f"flight log (ULog, ROS bag, MCAP), got {self.sequence.trajectory!r} (no such file)"
            )
        self._validate_log()
        self._validate_replay()
        if self.sequence.sequences < 1:
            raise SynthgenError(f"--sequences must be at least 1, got {self.sequence.sequences}")
        replay = self.sequence.trajectory not in TRAJECTORIES
        if self.sequence.frames < 2 and not (
            replay and self.sequence.frames == 0
        ):  # a replay without --frames: its span's
            raise SynthgenError(f"--frames must be at least 2 frames per sequence, got {self.sequence.frames}")
        if self.sequence.frames and self.n != self.sequence.sequences * self.sequence.frames:
            raise SynthgenError(
                f"n = {self.n}, but a sequence job renders sequences x frames = {self.sequence.sequences} x "
                f"{self.sequence.frames} = {self.sequence.sequences * self.sequence.frames} samples"
            )
        if not (self.sequence.rate > 0 and np.isfinite(self.sequence.rate)):
            raise SynthgenError(f"--rate must be a positive number of frames per second, got {self.sequence.rate:g}")
        effects = effects_of(self)
        if effects is not None:  # a rolling shutter's readout and the exposure fit in the frame interval
            effects.check_frame_interval(1.0 / self.sequence.rate, f"--rate {self.sequence.rate:g}")
            if effects.speed_mps is not None:
                raise SynthgenError(
                    f"camera effects {effects.name}: speed_mps is a still's speed; a sequence's frames move "
                    "along its trajectory (leave speed_mps out)"
                )
        for name, unit in (
            ("max_speed", "m/s"),
            ("max_accel", "m/s^2"),
            ("max_yaw_rate", "deg/s"),
            ("flight_height", "m"),
            ("orbit_radius", "m"),
        ):
            value = self.get(name)
            if not (value > 0 and np.isfinite(value)):
                raise SynthgenError(f"--{name.replace('_', '-')} must be positive ({unit}), got {value:g}")
        if self.sequence.flight_speed is not None and not self.sequence.flight_speed > 0:
            raise SynthgenError(f"--flight-speed must be positive (m/s), got {self.sequence.flight_speed:g}")

    def _validate_replay(self) -> None:
        """--span and --strict: for a replay only, the span two times in order."""
        given = [f"--{k}" for k in REPLAY_SETTINGS if self.get(k) not in (None, False)]
        if given and self.sequence.trajectory is None:
            raise SynthgenError(
                f"{', '.join(given)}: for a replay, given as --trajectory FILE (a flight log or pose file)"
            )
        if given and self.sequence.trajectory in TRAJECTORIES:
            raise SynthgenError(
                f"{', '.join(given)}: for a replay (--trajectory FILE); a planned flight ({self.sequence.trajectory}) "
                "keeps every frame inside the mesh"
            )
        if self.log.span is not None and not (
            isinstance(self.log.span, (tuple, list))
            and len(self.log.span) == 2
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in self.log.span)
            and np.isfinite(np.asarray(self.log.span, dtype=float)).all()
            and self.log.span[0] < self.log.span[1]
        ):
            raise SynthgenError(
                f"--span takes T0 T1, two times of the log's clock in seconds with T0 < T1, got {self.log.span!r}"
            )
        if not isinstance(self.log.strict, bool):
            raise SynthgenError(f"strict must be true or false, got {self.log.strict!r}")

    def _validate_log(self) -> None:
        given = [f"--{k.replace('_', '-')}" for k in LOG_SETTINGS if self.get(k) is not None]
        if given and self.sequence.trajectory in TRAJECTORIES:
            raise SynthgenError(f"{', '.join(given)}: for a flight log given as --trajectory FILE")
        if self.log.anchor is not None and len(self.log.anchor) not in (2, 3):
            raise SynthgenError(f"--anchor takes X Y or X Y H, got {len(self.log.anchor)} numbers")
        if self.log.camera_mount is not None and len(self.log.camera_mount) not in (3, 16):
            raise SynthgenError(
                f"--camera-mount takes 3 numbers (roll pitch yaw, deg) or 16 (T_body_from_cam), got "
                f"{len(self.log.camera_mount)}"
            )
        if self.log.at is not None and self.log.at not in AT_CHOICES:
            raise SynthgenError(f"--at must be one of {', '.join(AT_CHOICES)}, got {self.log.at!r}")

    @property
    def kind(self) -> DatasetKind:
        """The kind of dataset the settings make (``synthgen.dataset.kinds``): a flight's shots (``--poses``),
        sequences (``--trajectory``), or stills."""
        from synthgen.dataset.kinds import SEQUENCE, STILLS, TWIN  # the dataset package's readers: OpenCV

        return TWIN if self.twin.poses else SEQUENCE if self.sequence.trajectory else STILLS

    def refinement(self) -> RefineSettings | None:
        """--refine-poses's settings, checked (None: off)."""
        if not self.twin.refine_poses and self.twin.refine_max is None:
            return None
        from synthgen.camera.refine import RefineSettings  # OpenCV's features: imported only for a job that refines

        return RefineSettings.of(self.twin.refine_poses, self.twin.refine_max)

    def rig(self) -> Rig:
        """The job's camera effects and sensors (``synthgen.sensors.rig``), checked: synthgen's own that the
        settings ask for (``SensorsConfig``'s order), then the ones declared outside (``--sensor``), in order."""
        from synthgen.sensors.rig import Rig, SimulatedCamera  # OpenCV's codecs

        effects = effects_of(self)
        camera = None if effects is None else SimulatedCamera(effects, self.seed)
        pairs = []
        if "flow" in self.output.outputs:  # a sequence's optical flow, each frame's to the next
            from synthgen.sensors.flow import SimulatedFlow

            pairs.append(SimulatedFlow())
        return Rig(camera, self.sensors.sensors(self, self._facts(effects)), tuple(pairs))

    def to_dict(self) -> dict[str, Any]:
        """The settings by their flat names, as JSON holds them (lists for tuples)."""
        return {key: list(value) if isinstance(value, tuple) else value for key, value in self.flat().items()}

    def dataset_settings(self) -> dict[str, Any]:
        """The settings that decide the dataset's content (not where it goes or what renders it).

        A pinhole job leaves the lens keys out, and a job of the default outputs the outputs key, so
        the records of datasets made before lenses and normals existed stay the same and such datasets
        can still be resumed."""
        resolved = self.resolved()
        d = resolved.to_dict()
        dropped = ["out", "device", "mesh"]
        if self.camera.distortion_model == "none":
            dropped += ["distortion_model", "distortion"]
        if self.render.renderer == "cycles":  # the default: datasets made before the host renderer keep their records
            dropped.append("renderer")
        if resolved.output.outputs == DEFAULT_OUTPUTS:
            dropped.append("outputs")
        for key in dropped:
            d.pop(key)
        for key in SEARCH_SETTINGS if self.twin.poses else ("poses", "images"):
            d.pop(key)
        for key in SEQUENCE_SETTINGS if self.sequence.trajectory is None else ("yaw",):  # a flight takes any heading
            d.pop(key)
        for key in (*PLACEMENT_SETTINGS, *LOG_SETTINGS, "max_blur", "span"):
            if d.get(key) is None:
                d.pop(key)
        if not d.get("strict"):  # the default: jobs made before --strict existed keep their records
            d.pop("strict")
        if not d["texture_gsd"]:  # datasets that do not record it keep the records they had before
            d.pop("texture_gsd")
        refine = self.refinement()
        d.pop("refine_max")
        if refine is None:  # twins made without refinement keep their records
            d.pop("refine_poses")
        else:
            d["refine_max"] = [refine.max_m, refine.max_deg]
        effects = effects_of(self)
        if effects is None:  # an ideal camera: the record of datasets made before camera effects
            d.pop("camera_effects")
        else:
            d["camera_effects"] = effects.as_dict()
        self.sensors.record(d, self._facts(effects))  # each sensor's entries, none while it is off
        return d


# Every setting's flat name (the CLI's flags, a --config YAML's keys, the recorded settings) -> its path.
FLAT: dict[str, tuple[str, ...]] = paths(RenderConfig)
# Settings that a YAML file gives as lists and RenderConfig holds as tuples (``outputs`` apart: it parses).
TUPLE_SETTINGS = tuple(k for k in tuple_settings(RenderConfig) if k != "outputs")


def _check_outputs(outputs: object) -> None:
    """A one-line error for names synthgen does not write, or a dataset without rgb or depth."""
    if not isinstance(outputs, (tuple, list)) or not all(isinstance(o, str) for o in outputs):
        raise SynthgenError(
            f"--outputs must be a comma-separated list of names such as rgb,depth,normal, got {outputs!r}"
        )
    unknown = [o for o in outputs if o not in OUTPUTS]
    if unknown:
        raise SynthgenError(
            f"--outputs: unknown output(s) {', '.join(map(repr, unknown))} (synthgen writes {', '.join(OUTPUTS)})"
        )
    lacking = [o for o in DEFAULT_OUTPUTS if o not in outputs]
    if lacking:
        raise SynthgenError(
            f"--outputs must include rgb and depth (every sample has both), got "
            f"{','.join(outputs)}: add {','.join(lacking)}"
        )


def parse_outputs(value: object) -> object:
    """``rgb,depth,normal`` (the flag's and a YAML string's form) or a YAML list -> a tuple of names;
    anything else is left for ``validate`` to refuse."""
    if isinstance(value, str):
        return tuple(name.strip() for name in value.split(","))
    return tuple(value) if isinstance(value, list) else value


def checked(config: RenderConfig) -> RenderConfig:
    """Validated settings with the camera's defaults filled in."""
    config.validate()
    return config.resolved()


def effects_of(config: RenderConfig) -> CameraEffects | None:
    """The camera effects a job applies to its RGB (None: the ideal camera, bytes as rendered), checked."""
    return None if config.camera.effects is None else load_effects(config.camera.effects)


def intrinsics_of(config: RenderConfig) -> Intrinsics:
    """The camera model the settings describe, lens included (SynthgenError for a bad lens)."""
    c = config.resolved()
    assert c.camera.width is not None and c.camera.height is not None  # resolved() fills every camera setting in
    assert c.camera.fx is not None and c.camera.fy is not None and c.camera.cx is not None and c.camera.cy is not None
    return Intrinsics(
        c.camera.width,
        c.camera.height,
        c.camera.fx,
        c.camera.fy,
        c.camera.cx,
        c.camera.cy,
        distortion=Distortion(c.camera.distortion_model, c.camera.distortion),
    )


def load_yaml(path: str | Path) -> dict[str, Any]:
    """Read a ``--config`` file: a mapping whose keys are RenderConfig fields (dashes allowed)."""
    data = read_yaml(path, "config file")
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise SynthgenError(f"config file {path} must hold a mapping of settings, not {type(data).__name__}")
    out: dict[str, Any] = {}
    for key, value in data.items():
        name = str(key).replace("-", "_")
        if name not in FLAT:
            raise SynthgenError(f"config file {path}: unknown setting {key!r}")
        if name == "outputs":
            value = parse_outputs(value)
        elif name in TUPLE_SETTINGS and isinstance(value, list):
            value = tuple(value)
        out[name] = value
    return out


def make_config(settings: dict[str, Any]) -> RenderConfig:
    """Build and validate a RenderConfig from merged settings; missing required ones are an error."""
    # A flight: all its shots; a sequence job: sequences x frames.
    required = ("mesh", "out") if settings.get("poses") or settings.get("trajectory") else ("mesh", "n", "out")
    missing = [name for name in required if settings.get(name) is None]
    if missing:
        raise SynthgenError("missing required setting(s): " + ", ".join("--" + m for m in missing))
    if settings.get("poses"):
        settings = {"n": 0, **settings}
    if settings.get("trajectory"):
        count = int(settings.get("sequences") or 1) * int(settings.get("frames") or 0)
        if settings.get("n") is not None and not settings.get("frames") and settings["trajectory"] not in TRAJECTORIES:
            raise SynthgenError(
                f"--n {settings['n']} with --trajectory FILE: without --frames a replay renders its span at --rate "
                "(--sequences S: in S equal parts); leave --n out, or give --frames K"
            )
        if settings.get("n") not in (None, count):
            raise SynthgenError(
                f"--n {settings['n']} with --trajectory: a sequence job renders --sequences x "
                f"--frames = {count} samples; leave --n out"
            )
        settings = {**settings, "n": max(count, 1)}
    try:
        config = RenderConfig.of(**{k: v for k, v in settings.items() if v is not None})
    except TypeError as exc:
        raise SynthgenError(f"bad settings: {exc}") from None
    if len(config.search.altitude) != 2:
        raise SynthgenError(f"--altitude takes MIN MAX, got {list(config.search.altitude)}")
    config.validate()
    return config
