"""Headless Chromium for looking at the labelling page: Debian's ``chromium``, driven by Playwright.

Playwright's own browser download cannot work on machines without internet access, so the page's
screenshot script and its browser test launch the system's Chromium by path. The flags keep a headless
Chromium from reaching for Google's services at start-up (on a closed network those attempts fail
noisily) and let it run as root in a container.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

CHROMIUM = Path("/usr/bin/chromium")
"""Where Debian's ``chromium`` package puts the browser (``apt-get install chromium``)."""

CHROMIUM_ARGS: tuple[str, ...] = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)
"""Launch flags for a headless Chromium on a closed network."""


def launch_chromium(playwright: Any, executable: Path = CHROMIUM) -> Any:
    """A headless Chromium browser from ``playwright.sync_api.sync_playwright()``'s ``playwright``."""
    return playwright.chromium.launch(executable_path=str(executable), args=list(CHROMIUM_ARGS))
