"""No tracked file cites the old, unshipped spec: the system is defined in docs/model.md.

The repository once cited a spec file outside it ("SPEC §N"), a document a
user of the package does not have. Every such reference must now point at
``docs/model.md §N`` (same section numbers). A quoted literal of the word
alone (e.g. a checker's ``"SPEC" not in text``) is not a reference.
"""

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SUFFIXES = {".py", ".md", ".toml", ".txt", ".ipynb", ".cfg"}
#: The old path, spelled in two pieces so that this file does not contain it.
UP = ".." + "/shared"
BAD = re.compile(r"\bSPEC\b|SPEC\.md|\.\./shared")
# A bare quoted literal of a pattern (as in a test that looks for it) is allowed.
LITERAL = re.compile(r"""\\?(["'])(SPEC|\.\./shared)\\?\1""")


def _tracked() -> list[Path]:
    try:
        out = subprocess.run(
            ["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, text=True, check=True, timeout=30
        ).stdout
    except (OSError, subprocess.CalledProcessError) as err:  # pragma: no cover - not a git checkout
        raise AssertionError("this check needs a git checkout (git ls-files)") from err
    me = Path(__file__).resolve()
    files = (ROOT / name for name in out.split("\0") if name)
    return [p for p in files if p.suffix in SUFFIXES and p.resolve() != me and p.is_file()]


def test_no_reference_to_the_old_spec():
    files = _tracked()
    assert any(p.name == "model.md" for p in files), "docs/model.md must be tracked"
    bad = []
    for path in files:
        text = path.read_text(encoding="utf-8", errors="replace")
        if not BAD.search(text):
            continue
        for n, line in enumerate(text.splitlines(), 1):
            if BAD.search(LITERAL.sub("", line)):
                bad.append(f"{path.relative_to(ROOT)}:{n}: {line.strip()[:120]}")
    assert not bad, "cite docs/model.md §N instead of the old spec:\n" + "\n".join(bad)


@pytest.mark.parametrize(
    "line, flagged",
    [
        ("see SPEC §3", True),
        ("`" + UP + "/SPEC.md` defines", True),
        ("(SPEC section 8)", True),
        ('"text": "SPEC §10 says"', True),
        ('assert "SPEC" not in sources and "' + UP + '" not in sources', False),
        ("see docs/model.md §3", False),
        ("SPECTRUM, TrainSpec, spec", False),
    ],
)
def test_the_pattern(line, flagged):
    assert bool(BAD.search(LITERAL.sub("", line))) is flagged
