"""Small modules: no file under app/ or hisar/ over 400 lines, no class over 250 (the charter's limits).

A file that grows past them is split along what it does (see docs/architecture.md), not allowed.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MAX_FILE_LINES = 400
MAX_CLASS_LINES = 250
# TEMPORARY: the two files over the limits today (the teleoperator, 615 lines, its class 493; the
# estimators, 403 lines), to be split in issue 21; then delete their lines. An entry that is no
# longer needed fails the test below, so that this list only ever shrinks.
OVER_THE_LIMITS_FOR_NOW = frozenset({"hisar/teleop.py", "hisar/estimator.py"})


def oversized(path: Path) -> list[str]:
    """What in a file is over the limits: the file's lines, or a class's."""
    text = path.read_text(encoding="utf-8")
    found = []
    lines = len(text.splitlines())
    if lines > MAX_FILE_LINES:
        found.append(f"{lines} lines")
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.ClassDef):
            length = (node.end_lineno or node.lineno) - node.lineno + 1
            if length > MAX_CLASS_LINES:
                found.append(f"class {node.name}: {length} lines")
    return found


def sizes() -> dict[str, list[str]]:
    paths = [p for package in ("app", "hisar") for p in sorted((ROOT / package).rglob("*.py"))]
    return {str(p.relative_to(ROOT)): found for p in paths if (found := oversized(p))}


def test_no_file_over_400_lines_and_no_class_over_250() -> None:
    over = {path: found for path, found in sizes().items() if path not in OVER_THE_LIMITS_FOR_NOW}
    assert over == {}


def test_the_temporary_allowance_names_only_files_still_over_the_limits() -> None:
    assert set(sizes()) >= OVER_THE_LIMITS_FOR_NOW, "a file of the allowance is within the limits: delete its line"


def test_the_size_check_finds_a_long_file_and_a_long_class(tmp_path: Path) -> None:
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_CLASS_LINES))
    path = tmp_path / "long.py"
    path.write_text(f"class Long:\n{body}\n" + "\n" * (MAX_FILE_LINES - MAX_CLASS_LINES), encoding="utf-8")
    assert oversized(path) == [f"{MAX_FILE_LINES + 1} lines", f"class Long: {MAX_CLASS_LINES + 1} lines"]
