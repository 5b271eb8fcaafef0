"""Comments and docs cite the project's own documents (docs/compatibility.md ids),
never defect ids or section numbers of a document outside the repository."""
from __future__ import annotations

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

#: the parts of the tree this rule is enforced on
AREAS = ("csrc/", "src/pybuzz/compiler/", "src/pybuzz/stdlib/", "src/pybuzz/_bvm.pyx",
         "src/pybuzz/_bvm.pyi", "src/pybuzz/cli.py", "src/pybuzz/errors.py", "tests/lang/",
         "tests/compiler/", "docs/")

PATTERNS = [re.compile(p) for p in (
    r"\bB\d{1,2}\b",            # an upstream defect number
    r"\breference (section )?§?\d",
    r"§ ?\d",
    r"\bsection \d",
    r"BUZZ_LANGUAGE",
)]

TEXT_SUFFIXES = {".c", ".h", ".py", ".pyx", ".pxd", ".pyi", ".md", ".bzz", ".sh", ".txt", ""}


def _files() -> list[Path]:
    out = subprocess.run(["git", "ls-files", "--", *AREAS], cwd=ROOT, capture_output=True,
                         text=True, check=True).stdout.split()
    return [ROOT / f for f in out if Path(f).suffix in TEXT_SUFFIXES and (ROOT / f).is_file()
            and not f.endswith(".out") and f != "tests/compiler/test_no_external_citations.py"]


def test_no_citations_of_documents_outside_the_repository() -> None:
    found = []
    for path in _files():
        for n, line in enumerate(path.read_text(encoding="utf-8", errors="replace").split("\n"), 1):
            if any(p.search(line) for p in PATTERNS):
                found.append(f"{path.relative_to(ROOT)}:{n}: {line.strip()}")
    assert found == []
