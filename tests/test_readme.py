"""The README's commands are the ones CI and users run: keep them from drifting apart."""

import re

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


TEXT_FILES = ("*.md", "*.py", "*.yaml", "*.yml", "*.toml", "*.sh")
LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")  # a markdown link's target, without its anchor
UPWARD = re.compile(r"(?<![\w.])((?:\.\./)+[\w./-]*\w\.\w+)\b")  # a file named by a path that starts by going up


def test_no_text_names_a_file_outside_the_repository():
    """A reader of a fresh clone has the repository and nothing beside it. Every markdown link resolves to a
    file in it, and no page, docstring or comment names a file by a path that climbs out of it (the paper was
    once cited as a file in a folder beside the repository, which only the developers' machines have)."""
    files = [p for pattern in TEXT_FILES for p in REPO.rglob(pattern) if ".git" not in p.parts]
    files = [
        p for p in files if not any(part in ("build", "site", "out", ".venv") for part in p.relative_to(REPO).parts)
    ]
    assert any(p.name == "README.md" for p in files) and len(files) > 100
    bad = []
    for path in files:
        text = path.read_text(errors="replace")
        for target in LINK.findall(text) if path.suffix == ".md" else []:
            if "://" in target or target.startswith("mailto:"):
                continue
            resolved = (path.parent / target).resolve()
            if not resolved.is_relative_to(REPO) or not resolved.exists():
                bad.append(f"{path.relative_to(REPO)}: link {target}")
        for target in UPWARD.findall(text):
            resolved = (path.parent / target).resolve()
            if not resolved.is_relative_to(REPO) or not resolved.exists():
                bad.append(f"{path.relative_to(REPO)}: {target}")
    assert not bad, bad
