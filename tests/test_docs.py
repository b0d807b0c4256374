"""The README and docs/ hold together: every relative link and image resolves, and the pages stay short."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md"] + sorted((ROOT / "docs").rglob("*.md"))
LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
FENCE = re.compile(r"^```.*?^```", re.S | re.M)
CODE = re.compile(r"`[^`\n]*`")


def relative_targets(text: str):
    """The relative link and image targets of Markdown ``text`` (outside code), fragments dropped."""
    for target in LINK.findall(CODE.sub("", FENCE.sub("", text))):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target, re.I) or target.startswith("#"):
            continue  # a URL (http:, mailto:) or an anchor on the same page
        yield target.split("#", 1)[0]


def test_the_link_finder_finds_links_and_images_and_skips_urls_and_code():
    text = ("see [a](docs/a.md#x) and ![pic](images/p.png \"title\"), [web](https://x.org), [here](#top)\n"
            "```\n[not](a/link.md)\n```\n`f[i](p)` is code\n")
    assert list(relative_targets(text)) == ["docs/a.md", "images/p.png"]


@pytest.mark.parametrize("page", PAGES, ids=[str(p.relative_to(ROOT)) for p in PAGES])
def test_every_relative_link_and_image_resolves(page):
    missing = [t for t in relative_targets(page.read_text()) if not (page.parent / t).exists()]
    assert not missing, f"{page.relative_to(ROOT)} links to what is not there: {missing}"


def test_pages_stay_short():
    lengths = {p.relative_to(ROOT).as_posix(): len(p.read_text().splitlines()) for p in PAGES}
    assert lengths["README.md"] <= 250, lengths["README.md"]
    assert lengths["docs/learning.md"] <= 300, lengths["docs/learning.md"]
    long = {name: n for name, n in lengths.items() if name.startswith("docs/") and n > 400}
    assert not long, long


def test_every_image_under_docs_is_shown_somewhere():
    shown = {(page.parent / t).resolve() for page in PAGES for t in relative_targets(page.read_text())}
    images = [p for p in (ROOT / "docs").rglob("*") if p.suffix.lower() in (".png", ".jpg", ".jpeg", ".svg")]
    unused = sorted(str(p.relative_to(ROOT)) for p in images if p.resolve() not in shown)
    assert not unused, f"images no page shows: {unused}"
