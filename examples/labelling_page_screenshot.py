"""Save a PNG screenshot of the labelling page as a labeller sees it, over a real labelling directory.

Starts the labelling server on a free port of 127.0.0.1, opens the page in headless Chromium (Debian's
``/usr/bin/chromium``, driven by Playwright: ``pip install playwright==1.65.2``, no ``playwright install``),
waits until a pair's clips are shown (or "Nothing to label yet" is), and saves the screenshot. Nothing is
labelled.

    python examples/labelling_page_screenshot.py --dir LABEL_DIR --token TOKEN --out docs/labelling_page.png
"""

from __future__ import annotations

import argparse
import threading
import time
from pathlib import Path

from pbrl_envs.human.browser import CHROMIUM, launch_chromium
from pbrl_envs.human.server import make_server
from pbrl_envs.human.store import LabelStore

PAGE_READY = """() => {
    const status = document.getElementById("status").textContent;
    return !document.getElementById("btn-left").disabled || status === "Nothing to label yet"
        || document.getElementById("status").dataset.kind === "error";
}"""
"""True once the page shows a pair ready to answer, the empty state, or an error."""


def screenshot(
    label_dir: Path, token: str, out: Path, *, chromium: Path, width: int, height: int, settle_s: float
) -> None:
    """Serve ``label_dir``, open the page with ``token`` in Chromium and save a PNG to ``out``.

    Raises:
        ValueError: ``token`` is no labeller's token in ``label_dir``.
    """
    from playwright.sync_api import sync_playwright

    store = LabelStore(label_dir, create=False)
    if store.labeller_for_token(token) is None:
        raise ValueError(f"the token is not a labeller's token in {store.directory}")
    server = make_server(store, port=0)
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
    thread.start()
    try:
        with sync_playwright() as playwright:
            browser = launch_chromium(playwright, chromium)
            try:
                page = browser.new_page(viewport={"width": width, "height": height})
                page.goto(f"{server.url}/?token={token}")
                page.wait_for_function(PAGE_READY, timeout=30_000)
                time.sleep(settle_s)  # let the clips play a few frames
                out.parent.mkdir(parents=True, exist_ok=True)
                page.screenshot(path=str(out), full_page=True)
            finally:
                browser.close()
    finally:
        server.shutdown()
        server.server_close()
        thread.join(timeout=10)


def main() -> None:
    """Parse the command line and save the screenshot."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--dir", type=Path, required=True, help="the labelling directory (holds labels.sqlite)"
    )
    parser.add_argument(
        "--token", required=True, help="a labeller's token (pbrl-label add-labeller prints one)"
    )
    parser.add_argument("--out", type=Path, default=Path("docs/labelling_page.png"), help="PNG to write")
    parser.add_argument("--chromium", type=Path, default=CHROMIUM, help="Chromium binary")
    parser.add_argument("--width", type=int, default=1200, help="viewport width in pixels")
    parser.add_argument("--height", type=int, default=860, help="viewport height in pixels")
    parser.add_argument("--settle", type=float, default=0.5, help="seconds to wait once the page is ready")
    args = parser.parse_args()
    screenshot(
        args.dir,
        args.token,
        args.out,
        chromium=args.chromium,
        width=args.width,
        height=args.height,
        settle_s=args.settle,
    )
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
