"""Render a report.html to PNG with headless Chromium (checks that the page renders).

Usage:
    python scripts/screenshot_report.py OUT/report.html [-o shot.png] [--size 1200,2400]

Needs a Chromium binary (Debian: ``apt-get update && apt-get install -y chromium``); the
binary is looked up as chromium, chromium-browser, google-chrome (or $CHROMIUM). Nothing is
fetched from the network: the report is self-contained and the browser runs with background
networking, component updates and sync off, in a throw-away profile.

Exit status 0 when the screenshot was written and is a non-blank PNG, 1 otherwise, 2 when no
browser is found.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

CANDIDATES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")


def find_chromium() -> str | None:
    """Path of a Chromium-like browser, or None."""
    env = os.environ.get("CHROMIUM")
    if env and shutil.which(env):
        return shutil.which(env)
    for name in CANDIDATES:
        p = shutil.which(name)
        if p:
            return p
    return None


def screenshot(html_path: str | os.PathLike, png_path: str | os.PathLike,
               size: tuple[int, int] = (1200, 2400), timeout_s: float = 120.0,
               browser: str | None = None) -> Path:
    """Screenshot ``html_path`` into ``png_path`` with headless Chromium; returns the PNG path.

    Raises FileNotFoundError without a browser, RuntimeError when no PNG comes out.
    """
    browser = browser or find_chromium()
    if browser is None:
        raise FileNotFoundError("no chromium binary found (apt-get install -y chromium)")
    html_path = Path(html_path).resolve()
    png_path = Path(png_path).resolve()
    png_path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="ects-chromium-") as profile:
        cmd = [browser, "--headless", "--no-sandbox", "--disable-gpu",
               "--disable-background-networking", "--disable-component-update",
               "--disable-sync", "--no-first-run", "--hide-scrollbars",
               f"--user-data-dir={profile}", f"--screenshot={png_path}",
               f"--window-size={size[0]},{size[1]}", html_path.as_uri()]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
    if not png_path.exists() or png_path.stat().st_size == 0:
        raise RuntimeError(f"chromium wrote no screenshot (exit {proc.returncode}): "
                           f"{proc.stderr.strip()[-500:]}")
    return png_path


def is_blank(png_path: str | os.PathLike) -> bool:
    """True when the image has (almost) a single colour: the page did not render."""
    import matplotlib.image as mpimg
    import numpy as np

    img = mpimg.imread(str(png_path))
    return float(np.std(img[..., :3])) < 1e-3


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("html", help="report.html to render")
    ap.add_argument("-o", "--out", help="PNG to write (default: beside the HTML, screenshot.png)")
    ap.add_argument("--size", default="1200,2400", help="window size W,H in pixels")
    args = ap.parse_args(argv)
    w, h = (int(v) for v in args.size.split(","))
    out = args.out or str(Path(args.html).with_name("screenshot.png"))
    try:
        png = screenshot(args.html, out, (w, h))
    except FileNotFoundError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except (RuntimeError, subprocess.TimeoutExpired) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    if is_blank(png):
        print(f"error: {png} is blank", file=sys.stderr)
        return 1
    print(png)
    return 0


if __name__ == "__main__":
    sys.exit(main())
