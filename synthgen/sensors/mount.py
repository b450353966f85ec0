"""Where a sensor sits on the camera: its mount, ``T_cam_from_<sensor>`` (p_cam = T p_sensor, OpenCV camera axes).

Every sensor's extrinsics setting (``--<sensor>-extrinsics``: 16
numbers, row-major) is read here, by one parser with one message and one rigidity check
(``synthgen.rigid.check_rigid``); each sensor declares its default mount once, as its module's ``MOUNT``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, TypeVar

import numpy as np

from synthgen.errors import SynthgenError
from synthgen.rigid import check_rigid


class Modelled(Protocol):
    """A sensor's model: what a job's record states of it."""

    def as_dict(self) -> dict[str, Any]: ...


M = TypeVar("M", bound=Modelled)


@dataclass(frozen=True)
class Mount:
    """A sensor's mount: its name (``<sensor>``: the flag ``--<sensor>-extrinsics``, the matrix ``T_cam_from_<sensor>``)
    and the transform a job uses when none is given."""

    sensor: str
    default: np.ndarray  # 4 x 4, T_cam_from_<sensor>

    def __post_init__(self) -> None:
        check_rigid(self.default, f"{self.sensor}'s default mount")

    @property
    def flag(self) -> str:
        return f"--{self.sensor}-extrinsics"

    @property
    def frame(self) -> str:
        return f"T_cam_from_{self.sensor}"

    def T_cam_from_sensor(self, values: Sequence[float] | np.ndarray | None) -> np.ndarray:
        """The setting's 16 numbers as a checked 4 x 4 (the default where not given), or one SynthgenError
        line naming the flag."""
        if values is None:
            return self.default
        count = len(values) if isinstance(values, (tuple, list, np.ndarray)) else 1
        try:
            T = np.asarray(values, dtype=np.float64)
        except (TypeError, ValueError):
            T = None
        if T is None or T.shape != (16,):
            raise SynthgenError(f"{self.flag} takes the 16 numbers of {self.frame} (row-major 4x4), got {count}")
        return check_rigid(T.reshape(4, 4), f"{self.flag} ({self.frame})")

    def model_and_mount(
        self, model: str | None, extrinsics: Sequence[float] | None, load: Callable[[str], M], usage: str
    ) -> tuple[M, np.ndarray] | None:
        """A sensor's model (``load`` of its setting) and T_cam_from_<sensor> from its two settings, checked;
        None without a model, and one line for extrinsics without one (``usage``: the model flag's)."""
        if model is None:
            if extrinsics is not None:
                raise SynthgenError(f"{self.flag} needs --{self.sensor} {usage}")
            return None
        return load(model), self.T_cam_from_sensor(extrinsics)

    def record(self, settings: dict[str, Any], loaded: tuple[Modelled, np.ndarray] | None) -> None:
        """The sensor's two entries of a job's record, in place: what its data depend on, the model's numbers
        (not the name of its file) and the mount; neither without the sensor (the records datasets had before
        it existed)."""
        keys = (self.sensor, f"{self.sensor}_extrinsics")
        if loaded is None:
            for key in keys:
                settings.pop(key)
        else:
            settings[keys[0]], settings[keys[1]] = loaded[0].as_dict(), loaded[1].ravel().tolist()
