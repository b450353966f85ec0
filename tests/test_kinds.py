"""Every kind of dataset (the manifest's ``kind``: stills, twin, sequence) is known to every part that
treats kinds differently: each keeps one table keyed by kind, and this test holds them together, so a
new pose source cannot be half-added."""

from __future__ import annotations

from synthgen import cli
from synthgen.commands import preview
from synthgen.dataset import verify
from synthgen.job import output


def test_every_kind_is_in_every_table():
    tables = {
        "verify.KINDS (checks)": verify.KINDS,
        "output.STATISTICS (manifest statistics)": output.STATISTICS,
        "cli.REPORTS (the summary)": cli.REPORTS,
        "preview.KINDS (figure, dry run)": preview.KINDS,
    }
    kinds = set(verify.KINDS)
    assert kinds == {"stills", "twin", "sequence"}
    for name, table in tables.items():
        assert set(table) == kinds, f"{name} knows {sorted(table)}, not {sorted(kinds)}"
