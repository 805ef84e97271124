"""The documentation holds together: every relative link and image of README.md and docs/**/*.md names a file of
the repository (and, with an anchor, a heading of that page, as GitHub makes its anchors), and the README stays a
product page of at most 300 lines. No network: links with a scheme (https:, mailto:) are not followed."""

from __future__ import annotations

import re
from pathlib import Path
from urllib.parse import unquote

ROOT = Path(__file__).resolve().parents[1]
README_MAX_LINES = 300

_LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\[\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
_HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$")
_FENCE = re.compile(r"^\s*(```|~~~)")
_CODE_SPAN = re.compile(r"`+[^`]*`+")


def _pages(root: Path) -> list[Path]:
    return [root / "README.md"] + sorted((root / "docs").rglob("*.md"))


def _prose(text: str) -> list[tuple[int, str]]:
    """(line number, line) outside fenced code blocks, inline code spans blanked (a link written as code is not one)."""
    lines, fenced = [], False
    for number, line in enumerate(text.splitlines(), 1):
        if _FENCE.match(line):
            fenced = not fenced
            continue
        if not fenced:
            lines.append((number, _CODE_SPAN.sub("", line)))
    return lines


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, inline markup and punctuation dropped, spaces as hyphens."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a link in a heading keeps its text
    text = text.replace("`", "").lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(page: Path) -> set[str]:
    seen: dict[str, int] = {}
    out = set()
    for _, line in _prose(page.read_text(encoding="utf-8")):
        m = _HEADING.match(line)
        if not m:
            continue
        base = slug(m.group(2))
        n = seen.get(base, 0)
        seen[base] = n + 1
        out.add(base if n == 0 else f"{base}-{n}")
    return out


def broken_links(pages: list[Path], root: Path) -> tuple[list[str], int]:
    """Every relative link or image of the pages that does not resolve, and how many links were checked."""
    broken, checked = [], 0
    for page in pages:
        for number, line in _prose(page.read_text(encoding="utf-8")):
            for target in _LINK.findall(line):
                if re.match(r"^[a-zA-Z][a-zA-Z0-9+.-]*:", target):
                    continue  # https:, mailto: ...: not ours to check offline
                checked += 1
                path_part, _, anchor = target.partition("#")
                dest = (page.parent / unquote(path_part)).resolve() if path_part else page
                where = f"{page.relative_to(root)}:{number}: {target}"
                if not dest.exists() or root.resolve() not in (dest, *dest.parents):
                    broken.append(f"{where}: no such file in the repository")
                elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
                    broken.append(f"{where}: no heading with anchor #{anchor} in {dest.name}")
    return broken, checked


def test_every_relative_link_and_image_resolves():
    broken, checked = broken_links(_pages(ROOT), ROOT)
    assert not broken, "\n".join(broken)
    assert checked > 100, f"only {checked} links found: the link pattern no longer matches the pages"


def test_the_readme_is_a_product_page():
    lines = (ROOT / "README.md").read_text(encoding="utf-8").count("\n")
    assert lines <= README_MAX_LINES, f"README.md has {lines} lines (at most {README_MAX_LINES}): move detail to docs/"


def test_the_checker_finds_a_broken_file_anchor_and_image(tmp_path):
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "a.md").write_text("# A page\n\n## Some Section (v2)\n", encoding="utf-8")
    (tmp_path / "README.md").write_text(
        "# R\n\n[ok](docs/a.md#some-section-v2) [file](docs/missing.md) [anchor](docs/a.md#nope)\n"
        "![img](docs/none.png) `[code](not/checked.md)` [web](https://example.org/x)\n"
        "```\n[fenced](not/checked/either.md)\n```\n[self](#r)\n",
        encoding="utf-8")
    broken, checked = broken_links(_pages(tmp_path), tmp_path)
    assert checked == 5
    assert [b.split(": ")[1] for b in broken] == ["docs/missing.md", "docs/a.md#nope", "docs/none.png"]


def test_the_anchor_rule_is_githubs():
    assert slug("Quickstart (a fresh machine needs only Python >= 3.11)") == \
        "quickstart-a-fresh-machine-needs-only-python--311"
    assert slug("5. The controller, read carefully") == "5-the-controller-read-carefully"
    assert slug("`ca495e3` issue 7: the service") == "ca495e3-issue-7-the-service"
