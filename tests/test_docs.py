"""The README and docs/: the results pages equal what benchmarks/results_docs.py writes (so the two
cannot drift), the README stays short, every relative link resolves, and no commit hash or issue
number appears (history belongs in commit messages)."""
from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import REPO

SCRIPT = REPO / "benchmarks" / "results_docs.py"
README = REPO / "README.md"
DOCS = REPO / "docs"
#: The README is the front door: a screen or two, the rest in docs/.
README_MAX_LINES = 250

#: A markdown link or image target: ](target) or ](target "title").
LINK = re.compile(r"\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
#: A commit hash, full (40 hex digits) or abbreviated (7 to 12): a run of lowercase hex digits that
#: is not part of a longer word, and holds both a digit and a letter (so "defaced" and "1234567"
#: are not hashes). A hex colour (#rrggbb, #rrggbbaa) or a 0x literal is not one either.
HEX_RUN = re.compile(r"(?<![\w#])(?!0x)([0-9a-f]{7,40})(?![\w])")
#: "issue 13", "issues 12 and 13", "issue #13".
ISSUE = re.compile(r"\bissues?\s+#?\d+", re.IGNORECASE)


def doc_files() -> list[Path]:
    return [README] + sorted(DOCS.rglob("*.md"))


def load_script():
    spec = importlib.util.spec_from_file_location("results_docs", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_results_pages_are_what_the_script_writes(tmp_path):
    run = subprocess.run([sys.executable, str(SCRIPT), "--out-dir", str(tmp_path)], cwd=REPO,
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    generated = {p.name: p.read_bytes() for p in tmp_path.glob("*.md")}
    committed = {p.name: p.read_bytes() for p in (DOCS / "results").glob("*.md")}
    assert sorted(committed) == sorted(generated), "run: .venv/bin/python benchmarks/results_docs.py"
    for name, text in generated.items():
        assert committed[name] == text, f"docs/results/{name} is out of date: run benchmarks/results_docs.py"


def test_the_generated_blocks_are_what_the_script_writes():
    script = load_script()
    blocks = script.blocks()
    assert set(blocks) == set(script.BLOCK_FILES)
    for name, block in blocks.items():
        path = script.BLOCK_FILES[name]
        assert script.current_block(path.read_text(), name) == block, \
            f"the {name} block of {path.relative_to(REPO)} is out of date: run benchmarks/results_docs.py"


def test_the_readme_is_short():
    lines = README.read_text().count("\n")
    assert lines <= README_MAX_LINES, f"README.md has {lines} lines; move reference material to docs/"


@pytest.mark.parametrize("path", doc_files(), ids=lambda p: str(p.relative_to(REPO)))
def test_relative_links_resolve(path):
    text = path.read_text()
    text = re.sub(r"```.*?```", "", text, flags=re.S)  # code blocks hold no links
    broken = []
    for target in LINK.findall(text):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target, re.I) or target.startswith("#"):
            continue  # a URL, mailto:, or an anchor in the same page
        file = target.split("#", 1)[0]
        if not (path.parent / file).exists():
            broken.append(target)
    assert not broken, f"{path.relative_to(REPO)}: links to missing files: {broken}"


def hashes(text: str) -> list[str]:
    return [m for m in HEX_RUN.findall(text) if re.search(r"[0-9]", m) and re.search(r"[a-f]", m)]


@pytest.mark.parametrize("path", doc_files(), ids=lambda p: str(p.relative_to(REPO)))
def test_no_commit_hashes_or_issue_numbers(path):
    text = path.read_text()
    assert not hashes(text), f"{path.relative_to(REPO)}: commit hashes {hashes(text)}"
    assert not ISSUE.findall(text), f"{path.relative_to(REPO)}: issue numbers {ISSUE.findall(text)}"


@pytest.mark.parametrize("text, found", [
    ("commit ab70235 fixed it", ["ab70235"]),
    ("at 452454558ee5e7246e5cd73bfd09daa81f55ba5e", ["452454558ee5e7246e5cd73bfd09daa81f55ba5e"]),
    ("it was defaced, 1234567 times, in #ff8800cc and 0x1f2e3d4c", []),
    ("scene-000000.npz, 204x64x222 voxels, 1.3e-07", []),
])
def test_the_hash_pattern(text, found):
    assert hashes(text) == found


@pytest.mark.parametrize("text, found", [("see issue 13", 1), ("issues 12 and 13", 1), ("Issue #4", 1),
                                         ("the issue is that 3 levels", 0)])
def test_the_issue_pattern(text, found):
    assert len(ISSUE.findall(text)) == found
