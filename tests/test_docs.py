"""The documentation stays true: the front page is short, every link and picture resolves, every
function and test the docs name exists, and the citation and changelog agree with the package."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
PAGES = [README, *sorted((ROOT / "docs").glob("*.md"))]
# Written in parallel on another branch: a link to it may precede it, never outlive a file that exists.
FENCE = re.compile(r"^```.*?^```", re.S | re.M)
CODE = re.compile(r"`[^`\n]*`")
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")


def prose(path: Path) -> str:
    """The page without its code blocks and code spans (a link inside code is not a link)."""
    return CODE.sub("", FENCE.sub("", path.read_text(encoding="utf-8")))


def anchors(path: Path) -> set[str]:
    """GitHub's heading anchors: lower case, punctuation dropped, spaces to hyphens."""
    found: set[str] = set()
    for line in FENCE.sub("", path.read_text(encoding="utf-8")).splitlines():
        if match := re.match(r"#{1,6}\s+(.*)", line):
            slug = re.sub(r"[^\w\- ]", "", match.group(1).strip().lower()).replace(" ", "-")
            n, candidate = 0, slug
            while candidate in found:
                n += 1
                candidate = f"{slug}-{n}"
            found.add(candidate)
    return found


def test_the_front_page_is_short() -> None:
    assert len(README.read_text(encoding="utf-8").splitlines()) <= 250


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_relative_link_and_picture_resolves(page: Path) -> None:
    broken = []
    for target in LINK.findall(prose(page)):
        if re.match(r"[a-z]+:", target):  # https:, mailto:
            continue
        file, _, anchor = target.partition("#")
        resolved = (page.parent / file).resolve() if file else page
        if not resolved.exists():
            broken.append(target)
            continue
        if anchor and resolved.suffix == ".md" and anchor not in anchors(resolved):
            broken.append(target)
    assert not broken, broken


def test_the_docs_index_lists_every_page() -> None:
    index = (ROOT / "docs" / "README.md").read_text(encoding="utf-8")
    listed = {Path(t.partition("#")[0]).name for t in LINK.findall(index)}
    pages = {p.name for p in (ROOT / "docs").glob("*.md")} - {"README.md"}
    assert pages <= listed, pages - listed


def _resolve(dotted: str) -> object:
    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        try:
            value: object = importlib.import_module(".".join(parts[:i]))
        except ModuleNotFoundError:
            continue
        for name in parts[i:]:
            value = getattr(value, name)
        return value
    raise ModuleNotFoundError(dotted)


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_hisar_name_and_test_the_page_names_exists(page: Path) -> None:
    text = FENCE.sub("", page.read_text(encoding="utf-8"))
    missing = []
    for dotted in set(re.findall(r"`(hisar(?:\.\w+)+)`", text)):
        try:
            _resolve(dotted)
        except (ImportError, AttributeError):
            missing.append(dotted)
    for file, test in set(re.findall(r"`(?:tests/)?(test_\w+\.py)::(test_\w+)`", text)):
        source = ROOT / "tests" / file
        if not source.exists() or not re.search(rf"^\s*def {test}\(", source.read_text(encoding="utf-8"), re.M):
            missing.append(f"{file}::{test}")
    for file in set(re.findall(r"`tests/(test_\w+\.py)`", text)):
        if not (ROOT / "tests" / file).exists():
            missing.append(file)
    assert not missing, sorted(missing)


def _version() -> str:
    """pyproject.toml's [project] version (tomllib is 3.11's; the package supports 3.10)."""
    project = (ROOT / "pyproject.toml").read_text(encoding="utf-8").split("[project]", 1)[1].split("\n[", 1)[0]
    (version,) = re.findall(r'^version = "(.+)"$', project, re.M)
    return version


def test_the_citation_is_valid_cff_and_names_this_version() -> None:
    text = (ROOT / "CITATION.cff").read_text(encoding="utf-8")
    for key in ("cff-version", "message", "title", "authors", "version", "date-released", "license"):
        assert re.search(rf"^{key}:", text, re.M), key
    assert re.search(r"^cff-version: 1\.2\.0$", text, re.M)
    assert re.search(rf"^version: {re.escape(_version())}$", text, re.M)
    assert re.search(r"^date-released: \"\d{4}-\d{2}-\d{2}\"$", text, re.M)
    assert re.search(r"^preferred-citation:\n(  .*\n)*  year: 1995$", text, re.M)
    cffconvert = pytest.importorskip("cffconvert")  # the test extra installs it
    cffconvert.Citation(text).validate()  # the CFF 1.2.0 schema; raises if the file breaks it


def test_the_changelog_has_this_version_released_on_the_citations_date() -> None:
    changelog = (ROOT / "CHANGELOG.md").read_text(encoding="utf-8")
    citation = (ROOT / "CITATION.cff").read_text(encoding="utf-8")
    (released,) = re.findall(r"^date-released: \"(.*)\"$", citation, re.M)
    assert "## [Unreleased]" in changelog
    assert f"## [{_version()}] - {released}" in changelog
    for heading in re.findall(r"^### (.*)$", changelog, re.M):
        assert heading in ("Added", "Changed", "Deprecated", "Removed", "Fixed", "Security"), heading
