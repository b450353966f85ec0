"""The dataset card: ``OUT/README.md``, with the YAML header the Hugging Face Hub reads.

Written beside the manifest (``DatasetWriter.write_manifest``), so that a dataset directory pushed to the
Hub as it is shows up there with its shards as the ``train`` split and its members as features. It is a new
file; no reader, ``verify`` or the output-directory claim looks at it. The card knows the members from the
shards' own member names (tar headers only), so it needs no ``datasets`` install.
"""

from __future__ import annotations

import tarfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import yaml

from synthgen.dataset.kinds import kind_of
from synthgen.dataset.members import BY_SUFFIX, SUFFIXES

CARD = "README.md"
WDS_KEYS = ("__key__", "__url__")  # the columns datasets' webdataset loader adds


def shard_suffixes(paths: Iterable[Path]) -> list[str]:
    """The member suffixes found in the shards, in the contract's order (``members.MEMBERS``)."""
    found: set[str] = set()
    for path in paths:
        with tarfile.open(path, "r") as tar:
            found.update(info.name.partition(".")[2] for info in tar if info.isfile())
    return [s for s in SUFFIXES if s in found]


def card_header(suffixes: list[str], kind: str) -> dict[str, Any]:
    features = [{"name": s, **BY_SUFFIX[s].feature} for s in suffixes]
    features += [{"name": k, "dtype": "string"} for k in WDS_KEYS]
    return {
        "license": "other",
        "task_categories": ["depth-estimation"],
        "tags": ["synthetic", "synthgen", "webdataset", "metric-depth", "aerial", kind],
        "configs": [{"config_name": "default", "data_files": [{"split": "train", "path": "shards/*.tar"}]}],
        "dataset_info": {"features": features},
    }


def card_text(manifest: dict[str, Any], suffixes: list[str]) -> str:
    kind = kind_of(manifest).name
    header = yaml.safe_dump(card_header(suffixes, kind), sort_keys=False, default_flow_style=False)
    cam = manifest["camera"]
    rows = "\n".join(f"| `{s}` | {BY_SUFFIX[s].about} |" for s in suffixes)
    return (
        f"---\n{header}---\n\n"
        f"# synthgen dataset\n\n"
        f"{manifest['num_samples']} samples ({kind}) of RGB and metric depth rendered by synthgen from the mesh "
        f"`{Path(manifest['mesh']['path']).name}` (sha256 `{manifest['mesh']['sha256'][:12]}...`), "
        f"{cam['width']}x{cam['height']} px, lens `{cam['distortion']['model']}`, in "
        f"{len(manifest['shards'])} WebDataset shard(s) under `shards/`. `manifest.json` holds the settings, "
        "camera and checksums. The license is the mesh's and the user's to state: fill in `license:` above.\n\n"
        "| member | what it holds |\n|---|---|\n"
        f"{rows}\n\n"
        "## Loading with `datasets`\n\n"
        "```python\n"
        "import datasets\n"
        "from synthgen.dataset.hf import decode, features\n\n"
        'ds = datasets.load_dataset("webdataset", data_files={"train": "shards/*.tar"}, split="train",\n'
        '                           features=features("."))\n'
        'ds = ds.map(decode).with_format("numpy")  # depth.exr: H x W float32 metres, rgb.png: H x W x 3 uint8\n'
        "```\n\n"
        "The members and their conventions: synthgen's docs/dataset.md.\n"
    )


def write_card(root: Path, manifest: dict[str, Any], write: Any) -> None:
    """Write ``root/README.md`` with ``write(path, bytes)`` (the writer's atomic write)."""
    paths = [root / s["path"] for s in manifest["shards"]]
    write(root / CARD, card_text(manifest, shard_suffixes(paths)).encode("utf-8"))
