"""Look at the built documentation site as a reader would (issue 19): headless Chromium
screenshots of the front page, the gallery index and one API page must not be blank, every
<img src> of every page must resolve to a file, and no page may show raw MyST or reST markup.

    python .ci/check_site.py docs/_build/html OUT_DIR   # exit 1 and one line per problem
"""

import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
from PIL import Image

SCREENSHOTS = {
    "front.png": "index.html",
    "gallery.png": "auto_examples/index.html",
    "api.png": "api/reverb_twin.core.twin.html",
}
CHROMIUM = [
    "chromium",
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--hide-scrollbars",
    "--window-size=1280,2000",
]
# Markup that only shows on a page when it failed to render.
RAW_MARKUP = ("```{", ":param", "{ref}`", "{doc}`", ":class:`", ":func:`", ":mod:`", "](")
# Text inside these elements is code, shown as written.
CODE_TAGS = {"pre", "code", "script", "style", "tt"}


class Page(HTMLParser):
    """The image sources and the visible prose (code excluded) of one HTML page."""

    def __init__(self) -> None:
        super().__init__()
        self.images: list[str] = []
        self.prose: list[str] = []
        self._code_depth = 0

    def handle_starttag(self, tag, attrs):
        if tag in CODE_TAGS:
            self._code_depth += 1
        if tag == "img":
            self.images.append(dict(attrs).get("src") or "")

    def handle_endtag(self, tag):
        if tag in CODE_TAGS and self._code_depth:
            self._code_depth -= 1

    def handle_data(self, data):
        if not self._code_depth:
            self.prose.append(data)


def page_problems(html: Path, root: Path) -> list[str]:
    """Missing images and raw markup on one page."""
    page = Page()
    page.feed(html.read_text(encoding="utf-8"))
    where = html.relative_to(root)
    problems = []
    for src in page.images:
        if src.startswith(("http://", "https://", "data:")):
            continue
        target = (html.parent / src.split("#")[0].split("?")[0]).resolve()
        if not src or not target.is_file():
            problems.append(f"{where}: <img src={src!r}> is missing")
    text = " ".join(page.prose)
    problems += [f"{where}: raw markup {m!r} in the text" for m in RAW_MARKUP if m in text]
    return problems


def blank(png: Path) -> bool:
    """A screenshot is blank if (nearly) every pixel has the background's colour."""
    pixels = np.asarray(Image.open(png).convert("L"), dtype=np.float64)
    background = np.median(pixels)
    return float(np.mean(np.abs(pixels - background) > 16)) < 0.01


def main(root: Path, out: Path) -> int:
    out.mkdir(parents=True, exist_ok=True)
    problems = []
    for html in sorted(root.rglob("*.html")):
        if "_modules" not in html.parts and "_sources" not in html.parts:
            problems += page_problems(html, root)
    for name, page in SCREENSHOTS.items():
        target = root / page
        if not target.is_file():
            problems.append(f"{page} was not built")
            continue
        shot = out / name
        subprocess.run(
            [*CHROMIUM, f"--screenshot={shot}", target.resolve().as_uri()],
            check=True,
            capture_output=True,
            timeout=120,
        )
        if not shot.is_file() or blank(shot):
            problems.append(f"{page}: the screenshot {shot} is blank")
    for line in problems:
        print(line)
    print(f"{len(problems)} problems; screenshots in {out}")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1]), Path(sys.argv[2])))
