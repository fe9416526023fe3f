# SPDX-License-Identifier: MIT
"""Opening a QA page in headless Chromium: what its console said, which
elements it drew, and a screenshot. For the tests and tools/qa_pages.py;
needs selenium (the test extra) and Debian's chromium and chromium-driver
packages (tools/setup.sh installs them), never a downloaded browser."""

from __future__ import annotations

import contextlib
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import List, Optional

CHROMIUM = "/usr/bin/chromium"
CHROMEDRIVER = "/usr/bin/chromedriver"

# The elements a page must have drawn: the timeline, the gap table and the
# playback, each a Plotly plot or a table.
EXPECTED_ELEMENTS = {
    "timeline": "#timeline-plot.js-plotly-plot .main-svg",
    "gap table": "table#gap-table",
    "playback": "#playback-plot.js-plotly-plot canvas, #playback-plot.js-plotly-plot .gl-container",
}


@dataclass
class PageCheck:
    """What the browser made of a page."""

    console_errors: List[str] = field(default_factory=list)
    missing_elements: List[str] = field(default_factory=list)
    screenshot: Optional[Path] = None
    load_seconds: float = 0.0

    @property
    def ok(self) -> bool:
        return not self.console_errors and not self.missing_elements


def browser_available() -> bool:
    return os.access(CHROMIUM, os.X_OK) and os.access(CHROMEDRIVER, os.X_OK)


@contextlib.contextmanager
def chromium(width: int = 1400, height: int = 1000):
    """A headless Chromium under selenium, for one or more check_page calls."""
    driver = _driver(width, height)
    try:
        yield driver
    finally:
        driver.quit()


def _driver(width: int, height: int):
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for arg in (
        "--headless=new",
        "--no-sandbox",  # as root, as in CI
        "--disable-dev-shm-usage",
        f"--window-size={width},{height}",
        # WebGL (the 3-D playback) on the CPU: there is no GPU here.
        "--use-angle=swiftshader",
        "--enable-unsafe-swiftshader",
        "--hide-scrollbars",
    ):
        options.add_argument(arg)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    return webdriver.Chrome(service=Service(executable_path=CHROMEDRIVER), options=options)


def check_page(
    page: os.PathLike,
    screenshot: Optional[os.PathLike] = None,
    driver=None,
    width: int = 1400,
    load_timeout_s: float = 300.0,
    draw_timeout_s: float = 120.0,
) -> PageCheck:
    """Open `page` (a local HTML file), wait until its plots are drawn, and
    report the console's errors (SEVERE entries), the expected elements it
    lacks, and a full-page screenshot written to `screenshot`. Opens its
    own browser unless given one (`chromium()`). A page that lacks an
    element is given `draw_timeout_s` to draw it."""
    if driver is None:
        with chromium(width) as own:
            return check_page(page, screenshot, own, width, load_timeout_s, draw_timeout_s)
    from selenium.common.exceptions import TimeoutException
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    check = PageCheck()
    driver.set_window_size(width, 1000)
    driver.get_log("browser")  # drop what an earlier page left
    driver.set_page_load_timeout(load_timeout_s)
    start = time.monotonic()
    driver.get(Path(page).resolve().as_uri())
    try:
        WebDriverWait(driver, draw_timeout_s).until(
            lambda d: all(d.find_elements(By.CSS_SELECTOR, css) for css in EXPECTED_ELEMENTS.values())
        )
    except TimeoutException:
        pass  # the missing ones are named below
    check.load_seconds = time.monotonic() - start
    check.missing_elements = [
        name for name, css in EXPECTED_ELEMENTS.items() if not driver.find_elements(By.CSS_SELECTOR, css)
    ]
    if screenshot is not None:
        height = driver.execute_script("return document.documentElement.scrollHeight")
        driver.set_window_size(width, min(int(height) + 20, 16000))
        time.sleep(1.0)  # let the plots redraw at the new size
        driver.save_screenshot(os.fspath(screenshot))
        check.screenshot = Path(screenshot)
    check.console_errors = [entry["message"] for entry in driver.get_log("browser") if entry.get("level") == "SEVERE"]
    return check
