"""Headless chromium driven by Selenium (Debian's chromium and chromedriver, no download):
for the browser test and `facear bench web`. Selenium is a dev dependency."""

from __future__ import annotations

import os
import shutil
from typing import Any

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMEDRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"


def unavailable_reason() -> str | None:
    try:
        import selenium  # noqa: F401, PLC0415 - a dev-only package: may be missing
    except ImportError:
        return "selenium is not installed (pip install -e '.[dev]')"
    for path, package in ((CHROMIUM, "chromium"), (CHROMEDRIVER, "chromium-driver")):
        if not os.path.exists(path):
            return f"{path} missing (apt install {package})"
    return None


def headless_chromium(width: int = 1280, height: int = 1500) -> Any:
    """A selenium.webdriver.Chrome on Debian's chromedriver (never Selenium Manager, which
    would download a driver)."""
    reason = unavailable_reason()
    if reason:
        raise RuntimeError(reason)
    from selenium import webdriver  # noqa: PLC0415 - dev-only, checked above
    from selenium.webdriver.chrome.service import Service  # noqa: PLC0415

    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for arg in (
        "--headless=new",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-dev-shm-usage",
        f"--window-size={width},{height}",
        "--no-first-run",
    ):
        options.add_argument(arg)
    return webdriver.Chrome(service=Service(executable_path=CHROMEDRIVER), options=options)
