"""Open the built documentation in headless Chromium and check what a reader sees.

    python docs/check_site.py site          (after ``make docs``; Chromium from Debian's
                                             ``chromium`` package, or $CHROMIUM)

For the index and the env page: a screenshot (kept in ``site/_screenshots/``) that is not
blank, the rendered DOM contains the page's key content (so the docstrings were imported and
rendered, not left as raw reStructuredText), and every image the page references exists.
Exits non-zero with the reason on the first failure.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

PAGES = {
    "index.html": ["coverage-env", "Voronoi", "Quick start", "The environment"],
    "environment.html": [
        "Action Space",
        "Observation Space",
        "Rewards",
        "Infos",
        "VoronoiCoverageEnv",
        "Box(-1, 1, (2,), float32)",
    ],
}
RAW_RST = re.compile(r"^={5,} ={5,}|:func:`|:class:`|\.\. automodule::", re.M)


def _chromium() -> str:
    for name in (os.environ.get("CHROMIUM"), "chromium", "chromium-browser", "google-chrome"):
        if name and shutil.which(name):
            return str(shutil.which(name))
    raise SystemExit("check_site: no Chromium found (apt-get install chromium, or set CHROMIUM)")


def _run(browser: str, *args: str) -> str:
    with tempfile.TemporaryDirectory() as profile:
        cmd = [
            browser,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-dev-shm-usage",
            "--hide-scrollbars",
            f"--user-data-dir={profile}",
            *args,
        ]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    if proc.returncode != 0:
        raise SystemExit(f"check_site: {' '.join(cmd)} failed:\n{proc.stderr[-2000:]}")
    return proc.stdout


def _not_blank(png: Path) -> float:
    from PIL import Image

    img = Image.open(png).convert("L")
    hist = img.histogram()
    total = sum(hist)
    near_white = sum(hist[245:])
    return 1.0 - near_white / total


def check(site: Path) -> list[Path]:
    browser = _chromium()
    shots = site / "_screenshots"
    shots.mkdir(exist_ok=True)
    out = []
    for page, needles in PAGES.items():
        html = site / page
        if not html.is_file():
            raise SystemExit(f"check_site: {html} was not built")
        url = html.resolve().as_uri()
        dom = _run(browser, "--dump-dom", "--virtual-time-budget=3000", url)
        text = re.sub(r"<[^>]+>", " ", dom)
        text = re.sub(r"\s+", " ", text).replace("&amp;", "&")
        missing = [n for n in needles if n not in text]
        if missing:
            raise SystemExit(f"check_site: {page} does not show {missing}")
        if RAW_RST.search(text):
            raise SystemExit(f"check_site: {page} shows raw reStructuredText")
        for src in re.findall(r'<img[^>]+src="([^"]+)"', dom):
            if "://" in src or src.startswith("data:"):
                continue
            if not (html.parent / src.split("#")[0]).is_file():
                raise SystemExit(f"check_site: {page} references a missing image {src}")
        png = shots / (Path(page).stem + ".png")
        _run(browser, f"--screenshot={png}", "--window-size=1280,1400", url)
        inked = _not_blank(png)
        if inked < 0.02:
            raise SystemExit(f"check_site: the screenshot of {page} is blank ({inked:.1%} inked)")
        print(f"check_site: {page} ok ({inked:.0%} of the screenshot inked) -> {png}")
        out.append(png)
    return out


if __name__ == "__main__":
    check(Path(sys.argv[1] if len(sys.argv) > 1 else "site"))
