"""Sensors declared outside the package: ``--sensor MODULE:CLASS`` names one by its import path.

Such a sensor is a class, importable in every process of a job (the spawned local workers and Ray's
import it again by its path), that holds what the rig needs (``synthgen.sensors.rig.Sensor``) and a little
more:

- ``key``: its entry in the manifest and in each sample's JSON;
- ``channels``: the ``synthgen.dataset.members.Channel`` rows of the members it writes, added to the table
  (``members.register``) as the class is loaded, so the writer packs them, the reader reads them into
  ``Sample.extra`` and ``synthgen verify`` checks them;
- ``of(config)``: the sensor a job's settings give (or None), with ``record()`` and ``members(capture)``.

The job's record names the sensor by its path (the ``sensors`` setting), so a dataset resumes only with
the same sensors, and its manifest holds each one's ``record()``.
"""

from __future__ import annotations

import functools
import importlib
from typing import Any

from synthgen.dataset.members import MEMBERS, Channel, register
from synthgen.errors import SynthgenError

# Keys the package's own records take: its sensors', each named as its member's row, the camera's, and a
# rig's (its other cameras, its stereo pair).
BUILT_IN = (*(m.name for m in MEMBERS), "camera_effects", "camera", "cameras", "stereo")


@functools.cache
def load_sensor(spec: str) -> Any:
    """The sensor class ``MODULE:CLASS`` names, its channels added to the table; one SynthgenError line
    for a path that does not import or a class that is not a sensor."""
    module_name, _, name = spec.partition(":") if isinstance(spec, str) else ("", "", "")
    if not module_name or not name:
        raise SynthgenError(f"--sensor takes MODULE:CLASS, the import path of a sensor class, got {spec!r}")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise SynthgenError(f"--sensor {spec}: cannot import {module_name} ({exc})") from None
    kind = getattr(module, name, None)
    lacking = [a for a in ("key", "channels", "of", "record", "members") if not hasattr(kind, a)]
    if kind is None or lacking:
        what = f"no {name} in {module_name}" if kind is None else f"{name} lacks {', '.join(lacking)}"
        raise SynthgenError(f"--sensor {spec}: {what} (a sensor: key, channels, of, record, members)")
    if not isinstance(kind.key, str) or kind.key in BUILT_IN:
        raise SynthgenError(f"--sensor {spec}: its key {kind.key!r} is taken by synthgen's own records")
    channels = tuple(kind.channels)
    if not channels or not all(isinstance(c, Channel) for c in channels):
        raise SynthgenError(f"--sensor {spec}: channels must be Channel rows (synthgen.dataset.members)")
    for channel in channels:
        register(channel, kind.key)
    return kind


def load_recorded(manifest: dict[str, Any]) -> None:
    """Load the sensors a dataset's job named (its recorded ``sensors`` setting), so that their channels are
    known when the dataset is read (``synthgen verify``, ``synthgen preview`` do this themselves; a script
    that opens such a dataset calls it, or ``load_sensor``, first)."""
    for spec in manifest.get("config", {}).get("sensors", ()):
        load_sensor(spec)
