"""Reading a user's YAML file (a job's settings, a sensor's model) with one-line errors."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from synthgen.errors import SynthgenError


def read_yaml(path: str | Path, what: str) -> Any:
    """The file's content, or a one-line SynthgenError naming ``what`` it is ("config file") and the fault."""
    import yaml  # here: the numpy-only sensor models import without PyYAML until a file is read

    try:
        return yaml.safe_load(Path(path).read_text())
    except FileNotFoundError:
        raise SynthgenError(f"{what} {path} does not exist") from None
    except yaml.YAMLError as exc:
        raise SynthgenError(f"{what} {path} is not valid YAML: {exc}".splitlines()[0]) from None
