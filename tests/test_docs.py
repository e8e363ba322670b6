"""The documentation's examples run, and its pages link to files that exist.

Every ```python block of README.md, docs/usage.md and docs/architecture.md
(its teacher example) is executed, each in a fresh namespace (a block imports
what it uses). A block that needs a person
or a browser is marked by an HTML comment on the line before its fence,
``<!-- skip-test: reason -->``, and reported as skipped with that reason.
The blocks are kept small (a few runs of a few queries) so that the whole
file runs in minutes; the prose beside each says what the full-size call is.
"""

from __future__ import annotations

import os
import re
import sys
import types

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXAMPLE_PAGES = ("README.md", "docs/usage.md", "docs/architecture.md")
README_LIMIT = 15_000  # bytes: the README is the front door, not the archive

_FENCE = re.compile(r"^```(\w*)[ \t]*$")
_SKIP = re.compile(r"^<!--\s*skip-test:\s*(?P<reason>.*?)\s*-->\s*$")


def python_blocks(text: str) -> list[tuple[int, str, str | None]]:
    """``(line, source, skip_reason)`` of each ```python block of a page.

    ``line`` is the 1-based line of the opening fence; ``skip_reason`` is the
    reason of a ``<!-- skip-test: ... -->`` comment on the last non-blank line
    before the fence, else None. Raises ``ValueError`` for an unclosed fence.
    """
    lines = text.splitlines()
    out, i = [], 0
    while i < len(lines):
        m = _FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        start, lang = i, m.group(1)
        j = i + 1
        while j < len(lines) and not lines[j].startswith("```"):
            j += 1
        if j == len(lines):
            raise ValueError(f"unclosed code fence at line {start + 1}")
        if lang == "python":
            k = start - 1
            while k >= 0 and not lines[k].strip():
                k -= 1
            skip = _SKIP.match(lines[k]) if k >= 0 else None
            out.append((start + 1, "\n".join(lines[start + 1:j]) + "\n",
                        skip.group("reason") if skip else None))
        i = j + 1
    return out


def _read(page: str) -> str:
    with open(os.path.join(ROOT, page), encoding="utf-8") as f:
        return f.read()


def _cases():
    for page in EXAMPLE_PAGES:
        for line, source, skip in python_blocks(_read(page)):
            marks = [pytest.mark.skip(reason=f"{page}:{line}: {skip}")] if skip else []
            yield pytest.param(page, line, source, id=f"{page}:{line}", marks=marks)


def test_block_parser():
    text = ("intro\n```python\na = 1\n```\n\n<!-- skip-test: needs a person -->\n\n"
            "```python\nb = 2\n```\n```bash\nls\n```\n")
    assert python_blocks(text) == [(2, "a = 1\n", None), (8, "b = 2\n", "needs a person")]
    with pytest.raises(ValueError, match="unclosed"):
        python_blocks("```python\nx = 1\n")


@pytest.mark.parametrize("page", EXAMPLE_PAGES)
def test_page_has_examples(page):
    blocks = python_blocks(_read(page))
    assert blocks, f"{page} has no ```python block"
    assert sum(skip is None for _, _, skip in blocks) >= 1, f"{page}: every block is skipped"


@pytest.mark.parametrize("page,line,source", list(_cases()))
def test_example_runs(page, line, source, monkeypatch):
    # A fresh module per block, registered so that dataclasses defined in the
    # example can find their module; no __future__ flag leaks in from here.
    module = types.ModuleType(f"docs_example_{os.path.basename(page)[:-3]}_{line}")
    monkeypatch.setitem(sys.modules, module.__name__, module)
    exec(compile(source, f"{page}:{line}", "exec", dont_inherit=True), module.__dict__)


def test_readme_size():
    size = os.path.getsize(os.path.join(ROOT, "README.md"))
    assert size <= README_LIMIT, f"README.md is {size} bytes (at most {README_LIMIT})"


_LINK = re.compile(r"\]\((?P<target>[^)\s#]+)(?:#[^)\s]*)?\)")


def _pages():
    docs = os.path.join(ROOT, "docs")
    return ["README.md"] + sorted(
        os.path.join("docs", n) for n in os.listdir(docs) if n.endswith(".md"))


@pytest.mark.parametrize("page", _pages())
def test_relative_links_resolve(page):
    """Every relative link of a page names a file or folder that exists."""
    text = _read(page)
    text = re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)  # code is not links
    base = os.path.dirname(os.path.join(ROOT, page))
    missing = sorted({m.group("target") for m in _LINK.finditer(text)
                      if "://" not in m.group("target") and not m.group("target").startswith("mailto:")
                      and not os.path.exists(os.path.normpath(os.path.join(base, m.group("target"))))})
    assert not missing, f"{page} links to missing files: {missing}"


_PATH = re.compile(r"(?<![\w/.-])(?:april_jax|envs|benchmarks|tools|tests)/[\w/.-]*\.(?:py|md|sh|npz|json)\b")


@pytest.mark.parametrize("page", _pages())
def test_named_paths_exist(page):
    """Every repository file a page names (``april_jax/…``, ``benchmarks/…``, …) exists."""
    missing = sorted({m.group(0) for m in _PATH.finditer(_read(page))
                      if not os.path.exists(os.path.join(ROOT, m.group(0)))})
    assert not missing, f"{page} names files that do not exist: {missing}"


DESIGN_SECTIONS = ("1. The loop", "2. Behavioural representation", "3. RankSVM and AEUS",
                   "4. Self-training optimiser", "5. Environments", "6. Baselines",
                   "7. What the paper reports")


def test_design_sections():
    """docs/design.md keeps the section numbers the code's docstrings cite (§1–§7)."""
    headings = re.findall(r"^## (\d\. .*?)\s*$", _read("docs/design.md"), flags=re.M)
    assert tuple(headings) == DESIGN_SECTIONS
