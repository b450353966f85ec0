"""``synthgen eval --data TWIN`` scores the real photos of a flight against its dense rendered depth.

The flight here is a rendered dataset exported to folders and read back through its ``poses.csv``:
its photos are the renders themselves, so scoring the twin must give exactly the metrics of the
dataset it came from; a missing photo leaves its shot out.
"""

from __future__ import annotations

import pytest

from synthgen.cli import main
from synthgen.commands.export import export
from tests.train.conftest import DEMO_MESH, INPUT_SIZE, MAX_DEPTH

pytestmark = pytest.mark.slow  # trains on the shared rendered datasets


def rows(table: str) -> dict[str, list[str]]:
    return {line.split()[0]: line.split()[1:] for line in table.splitlines()[2:]}


def twin_of(dataset, folder, out, capsys, lose: str | None = None):
    export(dataset, folder)
    if lose:
        (folder / "rgb" / lose).unlink()
    assert (
        main(
            [
                "render",
                "--mesh",
                str(DEMO_MESH),
                "--poses",
                str(folder / "poses.csv"),
                "--out",
                str(out),
                "--device",
                "cpu",
                "--quiet",
            ]
        )
        == 0
    )
    capsys.readouterr()
    return out


def test_eval_on_a_twin_scores_its_photos(rendered, rendered_val, tmp_path, capsys):
    run = tmp_path / "run"
    assert (
        main(
            [
                "train",
                "--data",
                str(rendered),
                "--val",
                str(rendered_val),
                "--encoder",
                "tiny",
                "--epochs",
                "1",
                "--steps-per-epoch",
                "2",
                "--batch-size",
                "2",
                "--out",
                str(run),
                "--input-size",
                str(INPUT_SIZE),
                "--max-depth",
                str(MAX_DEPTH),
                "--workers",
                "0",
                "--no-progress",
            ]
        )
        == 0
    )
    ckpt = str(run / "last.safetensors")
    twin = twin_of(rendered_val, tmp_path / "flight", tmp_path / "twin", capsys)
    assert (
        main(["eval", "--data", str(twin), str(rendered_val), "--checkpoint", ckpt, "--input-size", str(INPUT_SIZE)])
        == 0
    )
    table = rows(capsys.readouterr().out)
    assert table["twin"] == table["val_site"] and table["twin"][-1] == "4"
    lossy = twin_of(rendered_val, tmp_path / "flight2", tmp_path / "lossy", capsys, lose="000000003.png")
    assert main(["eval", "--data", str(lossy), "--checkpoint", ckpt, "--input-size", str(INPUT_SIZE)]) == 0
    assert rows(capsys.readouterr().out)["lossy"][-1] == "3"
