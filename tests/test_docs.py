"""The docs run as written: every Python block of README.md and docs/*.md (each file's blocks in order,
as one program) and every command of their shell blocks, and the API reference builds."""

import os
import re
import shlex
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from conftest import require

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]

SMALLER = {"runs=1_000_000": "runs=2_000"}
"""Python calls run smaller than written (the same call; only its size changes)."""

DATA = {"data/MRCLAM_Dataset6": str(ROOT / "tests" / "data" / "mrclam_excerpt")}
"""A real robot's log the docs name (``biotrack data fetch`` puts it there), replayed here on the tests' excerpt of it."""

SHELL_SMALLER = {
    "biotrack compare": ["--runs", "1", "--condition", "clean", "--set", "T=2", "--no-figures"],
    "biotrack animate": ["--fps", "4"],
    "biotrack future-work": ["--runs", "2", "--set", "T=1"],
    "biotrack run line-noise --runs 1000000": ["--runs", "2000"],
}
"""Commands run smaller than written (options appended: the last one given wins), to keep the tests short."""

NOT_RUN = {
    "pip install": "installs: CI runs the README's install and test commands themselves (.ci/run)",
    "python -m pytest": "the tests themselves",
    "python benchmarks/": "benchmarks measure for minutes; benchmarks/ is run by hand",
    "BIOTRACK_FUZZ_EXAMPLES=": "a long fuzzing session",
    "biotrack ros ": "ROS 2 nodes run until stopped: tests/test_ros.py starts them as processes of their own against an rclpy peer",
    "biotrack sweep": "sweeps start a Dask cluster and need their sweep file: tests/studies/test_sweep.py runs them on real clusters",
    "biotrack data fetch": "downloads a dataset: tests/datasets/test_fetch.py runs it on file:// zips",
    "biotrack identify data/": "needs a fetched dataset: tests/datasets/test_identify.py runs it on the excerpt",
    "biotrack run create.toml": "the file biotrack identify writes: tests/datasets/test_identify.py loads it",
    "biotrack reproduce": "the README's first command: tests/report/test_report.py runs it as a process (smaller: --runs 2) and checks the report",
}
"""Shell lines not run here, by their start, and why."""


def _blocks(path, lang):
    """The fenced blocks of a language, dedented (a block inside a list item is indented)."""
    return [textwrap.dedent(b) for b in re.findall(rf"```{lang}\n(.*?)```", path.read_text(), flags=re.S)]


def _commands(path):
    """Every command of a file's bash blocks: comments dropped, ``a && b`` split."""
    out = []
    for block in _blocks(path, "bash"):
        for line in block.splitlines():
            line = line.split(" #", 1)[0].strip()
            if line and not line.startswith("#"):
                out += [part.strip() for part in line.split("&&")]
    return out


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_the_python_blocks_run(doc, tmp_path, monkeypatch):
    blocks = _blocks(doc, "python")
    if doc.name == "extending.md":
        assert len(blocks) >= 5
    monkeypatch.chdir(tmp_path)  # files a block writes land here
    shutil.copytree(ROOT / "examples", tmp_path / "examples")
    namespace = {"__name__": doc.stem}
    for i, block in enumerate(blocks):
        for long, short in {**SMALLER, **DATA}.items():
            block = block.replace(long, short)
        exec(compile(block, f"{doc.name} python block {i + 1}", "exec"), namespace)


def _anchors(path):
    """The anchors of a Markdown file's headings as GitHub makes them (lower case, punctuation dropped,
    spaces as hyphens; a repeated heading's gets -1, -2, ...)."""
    anchors, seen = set(), {}
    text = re.sub(r"```.*?```", "", path.read_text(), flags=re.S)
    for heading in re.findall(r"^#{1,6} (.+)$", text, flags=re.M):
        slug = re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")
        anchors.add(f"{slug}-{seen[slug]}" if slug in seen else slug)
        seen[slug] = seen.get(slug, 0) + 1
    return anchors


@pytest.mark.parametrize("doc", [*DOCS, ROOT / "benchmarks" / "README.md"], ids=lambda p: p.relative_to(ROOT).as_posix())
def test_the_links_resolve(doc):
    """Every relative link names a file there is, and an anchor of it there is (the README's parts link each other)."""
    text = re.sub(r"```.*?```", "", doc.read_text(), flags=re.S)
    broken = []
    for target in re.findall(r"\]\(([^)\s]+)\)", text):
        if re.match(r"[a-z]+:", target):
            continue
        path, _, anchor = target.partition("#")
        dest = (doc.parent / path).resolve() if path else doc
        if not dest.exists() or (anchor and dest.suffix == ".md" and anchor not in _anchors(dest)):
            broken.append(target)
    assert not broken, broken


SHELL = [(doc, cmd) for doc in DOCS for cmd in _commands(doc)]


@pytest.mark.parametrize(("doc", "command"), SHELL, ids=[f"{d.name}: {c[:60]}" for d, c in SHELL])
def test_the_shell_examples_run(doc, command, tmp_path):
    skipped = next((why for start, why in NOT_RUN.items() if command.startswith(start)), None)
    if skipped:
        pytest.skip(skipped)
    for path, excerpt in DATA.items():
        command = command.replace(path, excerpt)
    args = shlex.split(command)
    if args[0] == "biotrack":
        args = [sys.executable, "-m", "biotrack", *args[1:]]
    elif args[0] == "python":
        args[0] = sys.executable
    else:
        pytest.fail(f"{doc.name}: no rule to run {command!r}: add one to tests/test_docs.py (or to NOT_RUN, with why)")
    args += next((extra for start, extra in SHELL_SMALLER.items() if command.startswith(start)), [])
    shutil.copytree(ROOT / "examples", tmp_path / "examples")
    out = subprocess.run(args, cwd=tmp_path, capture_output=True, text=True, timeout=900,
                         env={**os.environ, "COLUMNS": "80"})
    assert out.returncode == 0, f"{command}\n{out.stdout[-2000:]}\n{out.stderr[-2000:]}"


def test_the_api_reference_builds_from_the_docstrings(tmp_path):
    require("pdoc")
    out = subprocess.run([sys.executable, str(ROOT / "docs" / "api.py"), str(tmp_path)], capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr
    index = (tmp_path / "biotrack.html").read_text()
    assert "simulate" in index and "SimResult" in index
    pages = {p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*.html")}
    assert {"biotrack/report.html", "biotrack/report/run_figures.html", "biotrack/studies/compare.html"} <= pages, sorted(pages)
    assert "animate_run" in (tmp_path / "biotrack" / "report" / "run_figures.html").read_text()
    for page in tmp_path.rglob("*.html"):  # reST's ``code`` renders as code: none left in the text (the source listings keep theirs)
        text = re.sub(r'<div class="pdoc-code codehilite">.*?</div>', "", page.read_text(), flags=re.S)
        assert "``" not in text, (page.relative_to(tmp_path), text[max(text.index("``") - 200, 0):text.index("``") + 200])
