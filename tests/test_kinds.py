"""Every kind of dataset (``synthgen.dataset.kinds``: stills, twin, sequence) is one spec, and each part that
treats kinds differently keys its table by that spec: the pose source that makes it (with the manifest's
statistics and the settings it completes), the summary's lines and the preview's figure and dry run. This
test holds them together, so a new kind cannot be half-added; the readers (verify, export, the reader's
``Dataset``) ask the spec's own fields and keep no table."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from synthgen import cli
from synthgen.commands import preview
from synthgen.config import RenderConfig
from synthgen.dataset.kinds import KINDS, SEQUENCE, STILLS, TWIN, kind_named, kind_of
from synthgen.errors import SynthgenError
from synthgen.poses.source import SOURCES

PACKAGE = Path(__file__).resolve().parents[1] / "synthgen"


def test_every_kind_is_in_every_table():
    assert set(KINDS) == {"stills", "twin", "sequence"}
    specs = set(KINDS.values())
    tables = {
        "poses.source.SOURCES (source, statistics, configured)": set(SOURCES),
        "cli.REPORTS (the summary)": {kind_named(name) for name in cli.REPORTS},
        "preview.KINDS (figure, dry run)": set(preview.KINDS),
    }
    for name, table in tables.items():
        assert table == specs, f"{name} knows {sorted(k.name for k in table)}, not {sorted(KINDS)}"
    for spec, source in SOURCES.items():
        assert source.kind is spec


def test_a_jobs_settings_name_its_kind_and_a_manifest_names_its_own():
    base = {"mesh": "m.obj", "out": "o"}
    assert RenderConfig.of(**base, n=3).kind is STILLS
    assert RenderConfig.of(**base, n=0, poses="p").kind is TWIN
    assert RenderConfig.of(**base, n=4, trajectory="random", frames=4).kind is SEQUENCE
    assert kind_of({}) is STILLS  # datasets written before kinds
    assert kind_of({"kind": "twin"}) is TWIN
    with pytest.raises(SynthgenError, match="unknown dataset kind 'orbit'"):
        kind_of({"kind": "orbit"})


def test_no_reader_compares_a_kind_by_its_name():
    """The readers' rooms hold no kind names as strings outside the kinds' own module: they ask the spec."""
    names = set(KINDS)
    offenders = []
    for path in [
        *(PACKAGE / "dataset").glob("*.py"),
        PACKAGE / "commands" / "export.py",
        PACKAGE / "job" / "output.py",
    ]:
        if path.name == "kinds.py":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Compare):
                for side in [node.left, *node.comparators]:
                    if isinstance(side, ast.Constant) and side.value in names:
                        offenders.append(f"{path.name}:{node.lineno}")
    assert offenders == []
