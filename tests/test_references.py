"""Every repository path that pyproject.toml, the Makefile, scripts/, README.md and docs/*.md point
at exists (issue 13 item 7: pyproject.toml once pointed at a docs/install.md that did not exist,
scripts/make_libero_env.sh at a test file that did not)."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# A root-relative path to a docs/tests/scripts file, not part of a longer path (`policy/ACT/...`).
PATH = re.compile(r"(?<![\w/.-])((?:docs|tests|scripts)/[\w./-]*\w\.(?:md|py|sh|yaml|yml|json|toml))")
NOT_OURS = {
    "scripts/create_dataset.py",  # LIBERO's own script (docs/data.md names where its format comes from)
    "docs/factorial_table.md",  # an --out path in an example command line (docs/studies.md)
}
# Pointed at but not written yet: listed so the test stays green and says what is open.
PENDING: set[str] = set()  # paths cited before they are written (none now)


def referencing_files() -> list[Path]:
    files = [ROOT / "pyproject.toml", ROOT / "Makefile", ROOT / "README.md"]
    files += sorted((ROOT / "scripts").glob("*")) + sorted((ROOT / "docs").glob("*.md"))
    return [f for f in files if f.is_file()]


def dangling(files: list[Path], root: Path = ROOT) -> list[str]:
    out = []
    for f in files:
        for i, line in enumerate(f.read_text(errors="replace").splitlines(), 1):
            for ref in PATH.findall(line):
                if ref not in NOT_OURS | PENDING and not (root / ref).exists():
                    out.append(f"{f.relative_to(root)}:{i} points at {ref}, which does not exist")
    return out


def test_every_referenced_path_exists():
    assert dangling(referencing_files()) == []


def test_pending_references_are_still_pending():
    written = sorted(p for p in PENDING if (ROOT / p).exists())
    assert not written, f"{written} exist now: drop them from PENDING"


def test_a_dangling_reference_is_caught(tmp_path):
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "a.md").write_text("see docs/b.md and docs/install.md, and policy/ACT/docs/x.md\n")
    (tmp_path / "docs" / "b.md").write_text("")
    assert dangling([tmp_path / "docs" / "a.md"], tmp_path) == [
        "docs/a.md:1 points at docs/install.md, which does not exist"]
