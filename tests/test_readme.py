"""The README's commands are the ones CI and users run: keep them from drifting apart."""

from tests.conftest import REPO


def code_block_after(text: str, heading: str) -> list[str]:
    start = text.index(heading)
    block = text[text.index("```", start) + 3 :]
    return [line for line in block[: block.index("```")].strip().splitlines() if line.strip()]


def test_quick_start_and_test_command():
    readme = (REPO / "README.md").read_text()
    assert code_block_after(readme, "## Quick start") == [
        "pip install -e .",
        "synthgen render --mesh meshes/demo_site.obj --n 100 --out out/demo",
    ]
    index = (REPO / "docs" / "index.md").read_text()
    assert code_block_after(index, "## Quick start") == code_block_after(readme, "## Quick start")
    assert (REPO / "meshes" / "demo_site.obj").is_file()
    (test_command,) = code_block_after(readme, "Tests (")
    ci = (REPO / ".ci" / "run").read_text().strip().splitlines()
    assert ci[-1] == test_command
