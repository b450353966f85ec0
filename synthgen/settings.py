"""Settings in groups: frozen dataclasses whose fields are flat settings or groups of them.

A job's settings (``synthgen.config.RenderConfig``) nest: the camera, the render, each sensor. Outside the
code every setting has one flat name, the CLI flag's (``--crs-offset``), a ``--config`` YAML's key and
the recorded ``settings.json``'s (``radar_extrinsics``); a group maps its fields to those names (``KEYS``,
where they differ), so a group declared anywhere (a sensor declares its own) keeps the names the records have
always had.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar, TypeVar

G = TypeVar("G", bound="Group")


class Group:
    """A group of settings: a frozen dataclass whose fields are flat settings (their flat name: ``KEYS``, or
    the field's own name) or groups themselves (fields made by ``group()``)."""

    KEYS: ClassVar[dict[str, str]] = {}  # field -> its flat name (the CLI's, YAML's and the record's)


def group(cls: type[G]) -> G:
    """A field holding a group of settings, its defaults by default."""
    return dataclasses.field(default_factory=cls, metadata={"group": cls})


def paths(cls: type[Group], path: tuple[str, ...] = ()) -> dict[str, tuple[str, ...]]:
    """Each flat setting of a group -> its path of field names."""
    out: dict[str, tuple[str, ...]] = {}
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        inner = f.metadata.get("group")
        if inner is not None:
            out.update(paths(inner, (*path, f.name)))
        else:
            out[cls.KEYS.get(f.name, f.name)] = (*path, f.name)
    return out


def build(cls: type[G], settings: dict[str, Any]) -> G:
    """A group from flat settings: those it holds, its defaults for the rest."""
    kwargs: dict[str, Any] = {}
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        inner = f.metadata.get("group")
        if inner is not None:
            kwargs[f.name] = build(inner, settings)
        elif (key := cls.KEYS.get(f.name, f.name)) in settings:
            kwargs[f.name] = settings[key]
    return cls(**kwargs)


def tuple_settings(cls: type[Group]) -> list[str]:
    """The flat names of the settings a group holds as tuples (a YAML file and the CLI give lists)."""
    out: list[str] = []
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        inner = f.metadata.get("group")
        if inner is not None:
            out += tuple_settings(inner)
        elif str(f.type).startswith("tuple"):
            out.append(cls.KEYS.get(f.name, f.name))
    return out


def flag(name: str) -> str:
    """A flat setting's flag: ``crs_offset`` -> ``--crs-offset``."""
    return "--" + name.replace("_", "-")
