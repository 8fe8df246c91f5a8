"""Every image and relative link in a tracked markdown file points at a tracked file.

A reader browsing the repository must not meet a broken picture: the
README's figures once were ignored by ``.gitignore`` (``*.png``) and so
never reached git, although they existed in the working tree.
"""

from __future__ import annotations

import pathlib
import re
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
# Markdown links and images: [text](target) / ![alt](target), plus HTML src/href.
LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)|(?:src|href)=\"([^\"]+)\"")


def _tracked() -> set[str]:
    out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    return set(out.split())


TRACKED = _tracked()
MARKDOWN = sorted(f for f in TRACKED if f.endswith(".md"))


def _targets(text: str) -> list[str]:
    # Code spans and fenced blocks are not links.
    text = re.sub(r"```.*?```", "", text, flags=re.S)
    text = re.sub(r"`[^`\n]*`", "", text)
    return [a or b for a, b in LINK.findall(text)]


def test_markdown_files_found():
    assert "README.md" in MARKDOWN and len(MARKDOWN) >= 3


@pytest.mark.parametrize("md", MARKDOWN)
def test_links_resolve_to_tracked_files(md):
    bad = []
    for target in _targets((ROOT / md).read_text(encoding="utf-8")):
        if re.match(r"^[a-zA-Z][a-zA-Z+.-]*:", target) or target.startswith("#"):
            continue  # a URL or an anchor in the same page
        path = target.split("#", 1)[0]
        norm = (pathlib.PurePosixPath(md).parent / path).as_posix()
        parts: list[str] = []
        for p in norm.split("/"):
            if p == "..":
                if not parts:
                    bad.append(f"{target} (outside the repository)")
                    break
                parts.pop()
            elif p not in ("", "."):
                parts.append(p)
        else:
            resolved = "/".join(parts)
            if resolved not in TRACKED and not any(f.startswith(resolved + "/") for f in TRACKED):
                bad.append(f"{target} -> {resolved} is not a tracked file")
    assert not bad, f"{md}: {bad}"


def test_link_parser_sees_images_and_links():
    text = '![a](docs/x.png) [b](sub/y.md#part) `[c](z.md)` <img src="q.png"> [u](https://e.org)'
    assert _targets(text) == ["docs/x.png", "sub/y.md#part", "q.png", "https://e.org"]
