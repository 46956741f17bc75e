"""The README and docs/: the layout table matches the tree, links resolve, commands exist, and no
file names a path outside the repository."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest
from typer.testing import CliRunner

from trajcheck.eval.cli import app

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
DOCS = sorted((ROOT / "docs").glob("*.md"))


def _layout_folders() -> list[str]:
    """The folders in the first column of the README's layout table (`| `core/` | ...`)."""
    text = README.read_text(encoding="utf-8")
    section = text.split("## Layout", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"^\| `([^`]+/)` \|", section, flags=re.MULTILINE)


def _tracked_folders() -> set[str]:
    """Top-level folders git tracks (hidden ones left out), eval/ as its subpackages."""
    files = subprocess.run(
        ["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.split()
    out = set()
    for f in files:
        parts = f.split("/")
        if len(parts) > 1 and not parts[0].startswith("."):
            out.add(parts[0] + "/")
        if len(parts) > 2 and parts[0] == "eval" and (ROOT / "eval" / parts[1]).is_dir():
            out.add(f"eval/{parts[1]}/")
    return out - {"eval/"}


def test_the_layout_table_lists_every_folder_of_the_tree_and_nothing_else() -> None:
    listed = _layout_folders()
    assert len(listed) == len(set(listed))
    assert all((ROOT / folder).is_dir() for folder in listed), listed
    assert set(listed) == _tracked_folders()


def test_the_readme_is_a_front_page_and_links_into_docs() -> None:
    text = README.read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 200
    assert "make test" in text
    for doc in ("docs/reference.md", "docs/method.md", "docs/benchmarks.md"):
        assert doc in text
        assert (ROOT / doc).is_file()


@pytest.mark.parametrize("page", [README, *DOCS], ids=lambda p: p.name)
def test_relative_links_resolve(page: Path) -> None:
    for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", page.read_text(encoding="utf-8")):
        if not re.match(r"[a-z]+:", target):
            assert (page.parent / target).exists(), f"{page.name}: {target}"


@pytest.mark.parametrize("page", [README, *DOCS], ids=lambda p: p.name)
def test_no_page_names_a_path_outside_the_repository(page: Path) -> None:
    text = page.read_text(encoding="utf-8")
    assert not re.findall(r"(?<![\w.])/(?:work|tmp|home|root|Users|mnt|shared)/", text)


def test_every_command_the_readme_shows_exists() -> None:
    blocks = README.read_text(encoding="utf-8").split("```")[1::2]  # the fenced code
    used = {m for b in blocks for m in re.findall(r"^\$? ?trajcheck ([a-z]+)", b, re.MULTILINE)}
    assert used
    listed = CliRunner().invoke(app, ["--help"]).output
    for name in used:
        assert f" {name} " in listed, name
