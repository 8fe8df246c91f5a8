"""Every ```python block of the README and of the docs pages that show code runs, and prints what the page shows.

How a block is tested. Each ```python block of the pages in :data:`PAGES`
(README.md, docs/api.md, docs/grids.md) follows an HTML comment
``<!-- readme-test: NAME -->`` (invisible on GitHub) that names it in
:data:`BLOCKS` below; a block without one fails
:func:`test_every_python_block_is_named`, so a new example cannot slip in
untested, and a page with such a comment that is not in :data:`PAGES` fails
:func:`test_every_page_with_blocks_is_listed`. The ```text block right after
a python block is what it prints.

- Default tier: every block compiles (:func:`test_every_block_is_python`),
  and the blocks marked ``tiny=True`` run (:func:`test_blocks_run_at_a_tiny_size`)
  in one fresh interpreter (``use_all_cores`` must come before any JAX
  computation, so not in pytest's process), in page order, with the
  substitutions of :data:`BLOCKS` applied to their text (16 launches
  instead of 1000). Their output must have the page's shape: the same
  lines once every number is replaced by ``#``. Every substitution must
  match the block's text, so an edit that breaks one fails here.
  Only the custom-method block is tiny: it compiles one method's programs;
  the others train nets or compile several methods, which a default-tier
  check cannot afford even at 16 launches.
- Slow tier (``--runslow``, :func:`test_blocks_print_what_the_readme_shows`):
  every block as written, at the pages' sizes; its output must equal the
  page's, line for line (a ``...`` line there stands for any lines).

A block that needs names from an earlier one (its prose says so) lists it
in ``continues``: it runs in that block's namespace. Blocks run in a
temporary directory (the grid example writes ``grid.nc``), in the order of
:data:`PAGES`, then of each page.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import re
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
#: The pages whose python blocks run, in the order they run (README first: its example calls use_all_cores).
PAGES = ("README.md", "docs/api.md", "docs/grids.md")
MARK = re.compile(r"<!-- readme-test: (\w+) -->\s*\n```python\n(.*?)\n```\n", re.S)
OUTPUT = re.compile(r"\s*```text\n(.*?)\n```\n", re.S)


@dataclasses.dataclass(frozen=True)
class Block:
    """How one block is tested: ``tiny`` (its tiny form runs in the default tier), ``continues``
    (the block whose namespace it runs in), ``subs`` (text -> replacement pairs of the tiny form)."""

    tiny: bool
    continues: str | None = None
    subs: tuple[tuple[str, str], ...] = ()


#: Every python block of :data:`PAGES`, by the name of its ``readme-test`` comment (names are unique across pages).
BLOCKS = {
    "api": Block(tiny=False),
    "method": Block(tiny=True, subs=(("jax.random.key(0), 1000, cfg)", "jax.random.key(0), 16, cfg)"),)),
    "world": Block(tiny=False),
    "grid": Block(tiny=False),
}


def readme_blocks(text: str) -> list[tuple[str, str, str | None]]:
    """(name, code, printed output or None) of each named ```python block of a markdown text, in order."""
    found = []
    for m in MARK.finditer(text):
        out = OUTPUT.match(text, m.end())
        found.append((m.group(1), m.group(2), out.group(1) if out else None))
    return found


def tiny_form(name: str, code: str) -> str:
    """The block's text with the substitutions of :data:`BLOCKS` (each must occur in it)."""
    for old, new in BLOCKS[name].subs:
        assert old in code, f"block {name!r}: the tiny-size substitution {old!r} no longer matches its text"
        code = code.replace(old, new)
    return code


DRIVER = """
import json, sys
blocks = json.loads(sys.argv[1])
spaces = {}
for name, continues, code in blocks:
    ns = spaces[continues] if continues else {"__name__": "__main__"}
    spaces[name] = ns
    print(f"=== readme-block {name} ===", flush=True)
    exec(compile(code, f"block {name}", "exec"), ns)
    sys.stdout.flush()
"""


def run_blocks(blocks: list[tuple[str, str]], cwd: pathlib.Path, timeout: float) -> dict[str, str]:
    """Run (name, code) blocks in order in one fresh interpreter; returns each block's stdout."""
    payload = json.dumps([(n, BLOCKS[n].continues, c) for n, c in blocks])
    proc = subprocess.run(
        [sys.executable, "-c", DRIVER, payload], cwd=cwd, capture_output=True, text=True, timeout=timeout
    )
    parts = re.split(r"^=== readme-block (\w+) ===\n", proc.stdout, flags=re.M)
    printed = dict(zip(parts[1::2], parts[2::2], strict=True))
    if proc.returncode != 0:
        last = list(printed)[-1] if printed else "(before the first block)"
        pytest.fail(f"block {last!r} failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}")
    return printed


def shape(text: str) -> list[str]:
    """The lines of a printout with every number replaced by ``#`` and runs of spaces by one."""
    lines = [re.sub(r"\s+", " ", re.sub(r"[-+]?\d+(\.\d+)?", "#", line)).strip() for line in text.splitlines()]
    return [line for line in lines if line]


def matches(expected: str, got: str) -> bool:
    """``got`` equals ``expected`` line for line (trailing spaces aside); a ``...`` line matches any lines."""
    pattern = "\n".join(".*" if line.strip() == "..." else re.escape(line.rstrip()) for line in expected.splitlines())
    return re.fullmatch(pattern, "\n".join(line.rstrip() for line in got.strip("\n").splitlines()), re.S) is not None


def page_text(page: str) -> str:
    return (ROOT / page).read_text(encoding="utf-8")


@pytest.fixture(scope="module")
def blocks():
    """(name, code, printed output or None) of every named block of :data:`PAGES`, in running order."""
    return [b for page in PAGES for b in readme_blocks(page_text(page))]


def test_every_python_block_is_named(blocks):
    for page in PAGES:
        text = page_text(page)
        n_python = len(re.findall(r"^```python$", text, flags=re.M))
        assert len(readme_blocks(text)) == n_python, f"every ```python block of {page} needs a readme-test line above"
    names = [name for name, _, _ in blocks]
    assert len(set(names)) == len(names), f"block names repeat across pages: {names}"
    assert sorted(names) == sorted(BLOCKS), f"page blocks {names}, tested blocks {sorted(BLOCKS)}"
    for name, _, out in blocks:
        assert out is not None, f"block {name!r}: show what it prints in a ```text block right after it"
        assert "OUT" not in out, f"block {name!r}: its output block is a placeholder"
        cont = BLOCKS[name].continues
        assert cont is None or names.index(cont) < names.index(name), f"{name!r} continues a later block"


def test_every_page_with_blocks_is_listed():
    """A ``readme-test`` comment on a page outside :data:`PAGES` would never run."""
    pages = [ROOT / "README.md", ROOT / "CONTRIBUTING.md", *sorted((ROOT / "docs").glob("*.md"))]
    marked = {p.relative_to(ROOT).as_posix() for p in pages if p.is_file() and MARK.search(p.read_text("utf-8"))}
    assert marked <= set(PAGES), f"pages with readme-test blocks that do not run: {sorted(marked - set(PAGES))}"


def test_the_helpers():
    assert shape("rals: 87.6 % of 1000 launches\n\n  x   -3 ") == ["rals: # % of # launches", "x #"]
    assert matches("a\n...\nd", "a\nb\nc\nd\n") and not matches("a\nd", "a\nb\nd")
    md = "<!-- readme-test: api -->\n```python\nprint(1)\n```\n\n```text\n1\n```\n"
    assert readme_blocks(md) == [("api", "print(1)", "1")]


def test_blocks_run_at_a_tiny_size(blocks, tmp_path):
    tiny = [(n, tiny_form(n, c)) for n, c, _ in blocks if BLOCKS[n].tiny]
    for n, _ in tiny:  # a tiny block's namespace must come from a block that runs too
        assert BLOCKS[n].continues is None or BLOCKS[BLOCKS[n].continues].tiny
    printed = run_blocks(tiny, tmp_path, timeout=300)
    expected = {n: out for n, _, out in blocks}
    for name, _ in tiny:
        assert shape(printed[name]) == shape(expected[name]), (name, printed[name], expected[name])


def test_every_block_is_python(blocks):
    """The blocks the default tier does not run at least parse; the tiny forms too."""
    for name, code, _ in blocks:
        compile(code, f"block {name}", "exec")
        compile(tiny_form(name, code), f"block {name}, tiny", "exec")


@pytest.mark.slow
def test_blocks_print_what_the_readme_shows(blocks, tmp_path):
    printed = run_blocks([(n, c) for n, c, _ in blocks], tmp_path, timeout=1800)
    for name, _, out in blocks:
        assert matches(out, printed[name]), f"block {name!r} printed:\n{printed[name]}\nthe page shows:\n{out}"
