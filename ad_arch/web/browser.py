"""A headless Chromium driven by selenium, for the web view's tests and benchmark: :func:`start_chromium`.

Debian's ``chromium`` and ``chromium-driver`` (``apt-get install chromium chromium-driver``). The
flags turn off everything that reaches for the network on its own (updates, sync, field trials):
on a machine without one, Chromium would otherwise flood the log with refused connections.
Each browser gets a fresh profile directory, removed when it quits.
"""

from __future__ import annotations

import shutil
import tempfile
from typing import Any

from ..errors import BrowserUnavailable

CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--disable-dev-shm-usage")
CHROMIUM_BINARIES = ("chromium", "chromium-browser", "google-chrome")
DRIVER_BINARIES = ("chromedriver", "chromium-driver")


class Chromium:
    """A selenium ``webdriver.Chrome`` (``.driver``) on a headless Chromium with a fresh profile."""

    def __init__(self, driver: Any, profile: str) -> None:
        self.driver = driver
        self.profile = profile

    def close(self) -> None:
        try:
            self.driver.quit()
        finally:
            shutil.rmtree(self.profile, ignore_errors=True)

    def __enter__(self) -> Chromium:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def start_chromium(*, width: int = 1400, height: int = 1000) -> Chromium:
    """A headless Chromium; BrowserUnavailable says why none starts."""
    try:
        from selenium import webdriver
        from selenium.common.exceptions import WebDriverException
        from selenium.webdriver.chrome.service import Service
    except ImportError as exc:
        raise BrowserUnavailable(f"selenium is not installed ({exc}); install the 'test' extra") from None
    binary = next((path for name in CHROMIUM_BINARIES if (path := shutil.which(name))), None)
    driver_path = next((path for name in DRIVER_BINARIES if (path := shutil.which(name))), None)
    if binary is None or driver_path is None:
        raise BrowserUnavailable("no chromium and chromedriver on PATH; install them with "
                                 "`apt-get install -y chromium chromium-driver`")
    profile = tempfile.mkdtemp(prefix="ad-web-chromium-")
    options = webdriver.ChromeOptions()
    options.binary_location = binary
    for flag in (*CHROMIUM_FLAGS, f"--user-data-dir={profile}", f"--window-size={width},{height}"):
        options.add_argument(flag)
    try:
        driver = webdriver.Chrome(options=options, service=Service(executable_path=driver_path))
    except WebDriverException as exc:
        shutil.rmtree(profile, ignore_errors=True)
        raise BrowserUnavailable(f"chromium did not start: {exc.msg}") from None
    return Chromium(driver, profile)


def full_page_png(driver: Any) -> bytes:
    """A screenshot of the whole page, below the window's fold too (Chromium's DevTools protocol)."""
    import base64

    shot = driver.execute_cdp_cmd("Page.captureScreenshot", {"format": "png", "captureBeyondViewport": True})
    return base64.b64decode(shot["data"])
