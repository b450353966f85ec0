"""The rig's settings: a group per sensor synthgen has, and the sensors declared outside the package.

Each sensor's group lives in the sensor's own module (its fields, their flat names, its CLI arguments, its
checks, its entries of the job's record and the sensor it makes); ``SensorsConfig`` only holds them, in the
order their members and records have always had, and walks them: a sensor of synthgen's own is its module and
a field here.
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, Protocol

from synthgen.errors import SynthgenError
from synthgen.sensors.cameras import CamerasConfig
from synthgen.sensors.context import JobFacts
from synthgen.sensors.imu import ImuConfig
from synthgen.sensors.labels import LabelsConfig
from synthgen.sensors.lidar import LidarConfig
from synthgen.sensors.radar import RadarConfig
from synthgen.sensors.stereo import StereoConfig
from synthgen.settings import Group, group

if TYPE_CHECKING:
    from synthgen.sensors.rig import Sensor


class SensorGroup(Protocol):
    """A sensor's settings group (``RadarConfig``, ``LidarConfig``, ``ImuConfig``)."""

    @staticmethod
    def add_arguments(p: argparse._ActionsContainer) -> None: ...

    def check(self, job: JobFacts) -> None: ...

    def record(self, settings: dict[str, Any], job: JobFacts) -> None: ...

    def sensor(self, seed: int, job: JobFacts) -> Sensor | None: ...


@dataclass(frozen=True)
class SensorsConfig(Group):
    """The rig's sensors beside the camera: synthgen's own, a group each, and those declared outside."""

    KEYS: ClassVar[dict[str, str]] = {"plugins": "sensors"}

    radar: RadarConfig = group(RadarConfig)
    lidar: LidarConfig = group(LidarConfig)
    imu: ImuConfig = group(ImuConfig)  # sampled along a sequence's trajectory
    labels: LabelsConfig = group(LabelsConfig)  # classes per face, looked up through each pixel's face
    cameras: CamerasConfig = group(CamerasConfig)  # a rig's other cameras, each frame rendered through each
    stereo: StereoConfig = group(StereoConfig)  # a pair of the rig's cameras, rectified, with its disparity
    # By import path (MODULE:CLASS, synthgen.sensors.plugins); left out of the record while none is given.
    plugins: tuple[str, ...] = ()

    def own(self) -> list[SensorGroup]:
        """synthgen's own sensors' groups, in order."""
        return [getattr(self, f.name) for f in dataclasses.fields(self) if f.metadata.get("group")]

    @staticmethod
    def add_arguments(p: argparse._ActionsContainer, sequences: argparse._ActionsContainer) -> None:
        """Each sensor's flags (in ``sequences`` those of a group with ``SEQUENCES_ONLY``), then ``--sensor``."""
        for f in dataclasses.fields(SensorsConfig):
            if f.metadata.get("group"):
                cls = f.metadata["group"]
                cls.add_arguments(sequences if getattr(cls, "SEQUENCES_ONLY", False) else p)
        p.add_argument(
            "--sensor",
            dest="sensors",
            action="append",
            metavar="MODULE:CLASS",
            help="a sensor of your own, by its import path: its members are written with every sample "
            "(repeatable); see docs/developing.md, Adding a sensor",
        )

    def check(self, job: JobFacts) -> None:
        """Each sensor's settings, then --sensor MODULE:CLASS: each importable and a sensor, none given twice,
        keys apart."""
        for own in self.own():
            own.check(job)
        if not (isinstance(self.plugins, (tuple, list)) and all(isinstance(s, str) for s in self.plugins)):
            raise SynthgenError(f"--sensor takes MODULE:CLASS import paths, got {self.plugins!r}")
        if not self.plugins:
            return
        from synthgen.sensors.plugins import load_sensor  # the channel table (OpenCV): only for a job that has one

        keys: dict[str, str] = {}
        for spec in self.plugins:
            key = load_sensor(spec).key
            if key in keys:
                raise SynthgenError(f"--sensor {spec}: its key {key!r} is {keys[key]}'s too")
            keys[key] = spec

    def record(self, settings: dict[str, Any], job: JobFacts) -> None:
        """The sensors' entries of the job's record (``RenderConfig.dataset_settings()``), in place: each
        sensor's, and the declared ones' import paths (none while none is given: the record jobs had before)."""
        for own in self.own():
            own.record(settings, job)
        if not settings["sensors"]:
            settings.pop("sensors")

    def sensors(self, config: Any, job: JobFacts) -> tuple[Sensor, ...]:
        """The rig's sensors: synthgen's own that the settings ask for, in order (each from the job's seed and
        facts), then the declared ones, each built from the whole job's settings (``config``, its ``of(config)``)."""
        built = [own.sensor(config.seed, job) for own in self.own()]
        if self.plugins:
            from synthgen.sensors.plugins import load_sensor

            built += [load_sensor(spec).of(config) for spec in self.plugins]
        return tuple(s for s in built if s is not None)
