"""Where Debian's Chromium is, for the tests that drive it through Playwright (the live page,
the web page)."""

from __future__ import annotations

import os
import shutil

import pytest


def chromium_path() -> str:
    path = os.environ.get("CHROMIUM") or shutil.which("chromium") or shutil.which(
        "chromium-browser")
    if not path:
        # CI installs it (.ci/run) and must not pass without these tests; elsewhere they skip.
        why = "no chromium on PATH: apt-get install -y chromium (or set CHROMIUM)"
        if os.environ.get("CI"):
            pytest.fail(why)
        pytest.skip(why)
    return path
