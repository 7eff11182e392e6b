"""Headless Chromium for the page tests: Debian's Chromium driven by Selenium with the system chromedriver
(never Selenium Manager, never the network). ``open_browser`` is the fixture body; ``BROWSER_MARKS`` the
marks (and the skip where Chromium is not installed) of every test that uses it."""

from __future__ import annotations

from pathlib import Path

import pytest

CHROMIUM = Path("/usr/bin/chromium")
CHROMEDRIVER = Path("/usr/bin/chromedriver")

BROWSER_MARKS = [
    pytest.mark.browser, pytest.mark.slow,
    pytest.mark.skipif(not (CHROMIUM.is_file() and CHROMEDRIVER.is_file()),
                       reason=f"no headless browser: {CHROMIUM} or {CHROMEDRIVER} missing "
                              "(apt-get install chromium chromium-driver)"),
]


def open_browser(profile: Path):
    """A headless Chromium session (logging the console) with its profile in ``profile``; quit it when done."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = str(CHROMIUM)
    for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--autoplay-policy=no-user-gesture-required",
                 "--window-size=1400,1000", f"--user-data-dir={profile}"):
        options.add_argument(flag)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    # The driver's path is given: Selenium Manager is never asked to find (or download) one.
    return webdriver.Chrome(service=Service(executable_path=str(CHROMEDRIVER)), options=options)


def severe_console_entries(browser) -> list:
    """The console's errors since the last call (Chromium hands each entry out once)."""
    return [entry for entry in browser.get_log("browser") if entry["level"] == "SEVERE"]


def external_requests(browser) -> list[str]:
    """Resources the page asked for, other than data: URIs."""
    return browser.execute_script(
        "return performance.getEntriesByType('resource').map(e => e.name).filter(n => !n.startsWith('data:'));")


def undecoded_images(browser) -> list[str]:
    """The ``alt`` (or ``src`` head) of every ``<img>`` on the page that did not decode."""
    return browser.execute_script(
        "return Array.from(document.images).filter(i => !(i.complete && i.naturalWidth > 0))"
        ".map(i => i.alt || i.src.slice(0, 60));")
