"""Shared by the e2e modules: where their screenshots go, and their marks (slow; skipped where Debian's
chromium is missing). The server and the page come from ``benchmarks.browser``."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from benchmarks.browser import CHROMIUM

SHOTS = Path(os.environ.get("RETINAV_E2E_SHOTS", "out/e2e"))
SHOTS.mkdir(parents=True, exist_ok=True)
E2E_MARKS = [
    pytest.mark.slow,
    pytest.mark.skipif(
        not Path(CHROMIUM).exists(), reason="Debian's chromium is not installed (.ci/run installs it)"
    ),
]
