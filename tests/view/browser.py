"""Headless Chromium (Debian's) driven by Playwright, kept off the network.

Only http://127.0.0.1 is loaded: every other request the page makes is aborted and remembered
(the tests assert there was none), names other than localhost resolve nowhere, anything that
would still use the network goes to a closed local port, and Chromium's own background
traffic (updates, metrics, sync, safe browsing, DNS prefetch) is switched off.
"""

from __future__ import annotations

import math
import os
import re
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import pytest

sync_api = pytest.importorskip("playwright.sync_api", reason="the dev extra installs playwright (CI always has it)")

CHROMIUM_FLAGS = [
    "--no-first-run",
    "--no-default-browser-check",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-default-apps",
    "--disable-extensions",
    "--disable-domain-reliability",
    "--disable-breakpad",
    "--disable-client-side-phishing-detection",
    "--metrics-recording-only",
    "--no-pings",
    "--dns-prefetch-disable",
    "--disable-features=OptimizationHints,MediaRouter,Translate,AutofillServerCommunication,"
    "CertificateTransparencyComponentUpdater,InterestFeedContentSuggestions",
    "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1, EXCLUDE localhost",
    "--proxy-server=http://127.0.0.1:9",  # a closed port: nothing gets out even if asked to
    "--proxy-bypass-list=127.0.0.1;localhost",
]
LOCAL = re.compile(r"^(http|ws)://127\.0\.0\.1:\d+/")
URL = re.compile(r"view: (http://127\.0\.0\.1:\d+/)")


def chromium() -> str:
    """Debian's Chromium binary (scripts/test.sh installs it): F110NAV_CHROMIUM, else the usual places."""
    for candidate in (os.environ.get("F110NAV_CHROMIUM"), "/usr/lib/chromium/chromium", shutil.which("chromium")):
        if candidate and Path(candidate).exists():
            return candidate
    pytest.fail("no Chromium: `apt-get install chromium` (scripts/test.sh does it as root)")


class Browser:
    """One headless Chromium; `page()` opens a page that may only load from 127.0.0.1."""

    def __init__(self) -> None:
        self._playwright = sync_api.sync_playwright().start()
        self._browser = self._playwright.chromium.launch(executable_path=chromium(), args=CHROMIUM_FLAGS)
        self.blocked: list[str] = []
        self.errors: list[str] = []

    def page(self, url: str) -> Any:
        assert LOCAL.match(url), url
        context = self._browser.new_context(viewport={"width": 1400, "height": 1000}, service_workers="block")

        def guard(route: Any) -> None:
            if LOCAL.match(route.request.url):
                route.continue_()
            else:
                self.blocked.append(route.request.url)
                route.abort()

        context.route("**/*", guard)
        page = context.new_page()
        page.on("pageerror", lambda error: self.errors.append(str(error)))
        page.goto(url)
        return page

    def close(self) -> None:
        self._browser.close()
        self._playwright.stop()


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    running = Browser()
    try:
        yield running
    finally:
        running.close()
    assert not running.blocked, f"the page tried to leave 127.0.0.1: {running.blocked}"
    assert not running.errors, f"errors on the page: {running.errors}"


def read_url(stream: IO[str], timeout: float = 60.0) -> tuple[str, list[str]]:
    """The view's address from the line it prints (and the lines before it)."""
    lines: list[str] = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = stream.readline()
        if not line:
            break
        lines.append(line)
        found = URL.search(line)
        if found:
            return found.group(1), lines
    raise AssertionError(f"no view address printed: {''.join(lines)}")


def f110nav(*args: str, env: dict[str, str], stdout: Any = subprocess.PIPE) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "f110nav.cli", *args],
        env={**env, "PYTHONUNBUFFERED": "1"},
        stdout=stdout,
        stderr=subprocess.PIPE,
        text=True,
    )


def text(page: Any, element: str) -> str:
    return str(page.inner_text(f"#{element}"))


def numbers(line: str) -> list[float]:
    return [float(n) for n in re.findall(r"-?\d+\.\d+", line)]


def p95(values: list[float]) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, math.floor(0.95 * len(ordered)))]


def keep_screenshot(page: Any, path: Path) -> None:
    """Save one for the test's artifacts; F110NAV_VIEW_SCREENSHOT=docs/view.png refreshes the README's."""
    page.screenshot(path=str(path), full_page=True)
    target = os.environ.get("F110NAV_VIEW_SCREENSHOT")
    if target:
        shutil.copyfile(path, target)
