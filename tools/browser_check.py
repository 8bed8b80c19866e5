"""Check the docs site's results page in a real browser: headless Chromium, driven by Playwright.

    python tools/browser_check.py            # build the site, serve it on 127.0.0.1, check, screenshot
    python tools/browser_check.py --no-build # check the site already in build/site

Needs Chromium (Debian: `apt-get install chromium`, at /usr/bin/chromium or --chromium PATH) and
Playwright's Python package (`pip install -e '.[browser]'`); Playwright's own browser download is
not used. The site is served on loopback only, and every request the page makes to another host
is refused and counted as a failure. It checks that the results page has its tables, that every
image on it loaded, that a click on a numeric column's header sorts the first table ascending
and a second click descending; it saves a full-page screenshot (build/browser-check/results.png)
and exits 1 naming each failed check.
"""

from __future__ import annotations

import argparse
import functools
import http.server
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

ROOT = Path(__file__).resolve().parents[1]
FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
         "--disable-component-update", "--disable-sync"]


class _Quiet(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - the base class's name
        pass


def _serve(site: Path) -> tuple[http.server.ThreadingHTTPServer, str]:
    handler = functools.partial(_Quiet, directory=str(site))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server, f"http://127.0.0.1:{server.server_address[1]}"


def _column(page: Any, col: int) -> list[float]:
    """The leading numbers of the first table's column ``col`` (rows without one left out)."""
    return page.evaluate(
        """col => Array.from(document.querySelector('article table').tBodies[0].rows)
             .map(r => (r.cells[col] || r.cells[0]).textContent.trim().replace(/\\u2212/g, '-'))
             .map(t => t.match(/^[+-]?(\\d+\\.?\\d*|\\.\\d+)/)).filter(m => m).map(m => parseFloat(m[0]))""", col)


def _numeric_column(page: Any) -> int | None:
    """The first column of the first table whose every cell starts with a number (a sortable check)."""
    n = page.evaluate("() => document.querySelector('article table').tHead.rows[0].cells.length")
    rows = page.evaluate("() => document.querySelector('article table').tBodies[0].rows.length")
    for col in range(1, n):
        if rows >= 2 and len(_column(page, col)) == rows and len(set(_column(page, col))) > 1:
            return col
    return None


def check(url: str, chromium: str, shot: Path) -> list[str]:
    from playwright.sync_api import sync_playwright

    failures: list[str] = []
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium, args=FLAGS)
        page = browser.new_page(viewport={"width": 1280, "height": 900})

        def route(r: Any) -> None:
            if urlparse(r.request.url).hostname == "127.0.0.1":
                r.continue_()
            else:
                failures.append(f"the page asked another host: {r.request.url}")
                r.abort()

        page.route("**/*", route)
        page.goto(f"{url}/results/", wait_until="load")
        tables = page.locator("article table").count()
        if tables == 0:
            failures.append("the results page has no table")
        broken = page.evaluate("() => Array.from(document.images).filter(i => !i.complete || !i.naturalWidth).map(i => i.src)")
        failures += [f"image did not load: {src}" for src in broken]
        images = page.evaluate("() => document.images.length")
        col = _numeric_column(page) if tables else None
        if col is None and tables:
            failures.append("the first table has no numeric column to sort")
        elif col is not None:
            header = page.locator("article table").first.locator("thead th").nth(col)
            header.click()
            up = _column(page, col)
            header.click()
            down = _column(page, col)
            if up != sorted(up):
                failures.append(f"a click on column {col} did not sort it ascending: {up}")
            if down != sorted(down, reverse=True):
                failures.append(f"a second click on column {col} did not sort it descending: {down}")
        shot.parent.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(shot), full_page=True)
        browser.close()
    print(f"results page: {tables} tables, {images} images, sorted column {col}; screenshot {shot}")
    return failures


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-build", action="store_true", help="check build/site as it is")
    ap.add_argument("--chromium", default="/usr/bin/chromium", help="the Chromium binary (default /usr/bin/chromium)")
    ap.add_argument("--screenshot", default=str(ROOT / "build" / "browser-check" / "results.png"))
    a = ap.parse_args()
    if not Path(a.chromium).exists():
        print(f"--chromium {a.chromium}: no such file; install Chromium (Debian: apt-get install chromium) or name it")
        return 1
    try:
        import playwright  # noqa: F401
    except ImportError:
        print("playwright is not installed; pip install -e '.[browser]'")
        return 1
    if not a.no_build:
        subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--quiet"], cwd=ROOT, check=True)
    server, url = _serve(ROOT / "build" / "site")
    try:
        failures = check(url, a.chromium, Path(a.screenshot))
    finally:
        server.shutdown()
    for f in failures:
        print(f"FAIL: {f}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
