"""The README and every docs page are promises: each Python block runs here (``>>>`` blocks as doctests, whose
printed output is compared; plain blocks executed, in order, sharing one namespace per page, in a scratch folder),
and the docs site builds with ``mkdocs build --strict`` (every link and API reference resolves).

A block preceded by the line ``<!-- slow -->`` runs only with ``-m slow`` (it says how long it takes)."""

from __future__ import annotations

import doctest
import os
import pathlib
import re
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
#: Generated sample reports are outputs, not promises: they are not run.
PAGES = sorted([ROOT / "README.md", *(p for p in (ROOT / "docs").rglob("*.md") if "samples" not in p.parts)])
_BLOCK = re.compile(r"(<!-- slow -->\s*\n)?```python\n(.*?)```", re.S)
FLAGS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE


def python_blocks(path: pathlib.Path) -> list[tuple[int, str, bool]]:
    """``(line, code, slow)`` of every ```python block of a markdown file."""
    text = path.read_text()
    return [(text[: m.start()].count("\n") + 1, m.group(2), bool(m.group(1))) for m in _BLOCK.finditer(text)]


def _run_page(path: pathlib.Path, tmp_path: pathlib.Path, slow: bool) -> None:
    namespace: dict = {"__name__": "__docs__"}
    parser, runner = doctest.DocTestParser(), doctest.DocTestRunner(optionflags=FLAGS)
    old = os.getcwd()
    os.chdir(tmp_path)
    try:
        for line, code, is_slow in python_blocks(path):
            if is_slow and not slow:
                continue
            where = f"{path.relative_to(ROOT)}:{line}"
            if ">>>" in code:
                test = parser.get_doctest(code, namespace, where, str(path), line)
                result = runner.run(test, clear_globs=False)
                assert result.failed == 0, f"{where}: {result.failed} example(s) printed something else"
            else:
                exec(compile(code, where, "exec"), namespace)  # noqa: S102 - the docs' own code
    finally:
        os.chdir(old)


@pytest.mark.parametrize("path", PAGES, ids=[str(p.relative_to(ROOT)) for p in PAGES])
def test_every_python_block_runs_and_prints_what_it_says(path, tmp_path):
    _run_page(path, tmp_path, slow=False)


@pytest.mark.slow
@pytest.mark.parametrize("path", [p for p in PAGES if any(s for _, _, s in python_blocks(p))],
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_the_slow_blocks_too(path, tmp_path):
    _run_page(path, tmp_path, slow=True)


def test_the_docs_site_builds_strictly(tmp_path):
    pytest.importorskip("mkdocs")
    pytest.importorskip("mkdocstrings")
    done = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-q", "-f", str(ROOT / "mkdocs.yml"),
                           "-d", str(tmp_path / "site")], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-4000:]
    assert (tmp_path / "site" / "index.html").is_file()
