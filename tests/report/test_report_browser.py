"""The report as a person opens it: a real headless Chromium renders index.html, and the
screenshot's first screen shows the verdict table (its pass and fail rows), then the first
plot begins below it."""

from __future__ import annotations

import pathlib
import shutil
import subprocess
import tempfile

import numpy as np
import pytest
from PIL import Image

from cabletow.report import FAIL_COLOR, PASS_COLOR, make_report
from tests.conftest import missing
from tests.replay.golden import DATA

SCREEN = (1280, 900)
"""One laptop screen [px]: what 'the first screen' means here."""


def _rgb(hex_color: str) -> np.ndarray:
    return np.array([int(hex_color[i:i + 2], 16) for i in (1, 3, 5)])


def _rows_with(img: np.ndarray, rgb: np.ndarray, tol: int = 3) -> np.ndarray:
    """Row indices [px] holding at least 20 pixels of colour ``rgb``."""
    hit = (np.abs(img[:, :, :3].astype(int) - rgb).max(axis=2) <= tol).sum(axis=1)
    return np.nonzero(hit >= 20)[0]


def test_the_first_screen_is_the_verdict_then_the_first_plot(tmp_path: pathlib.Path) -> None:
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        missing("chromium", "apt-get install -y chromium (the Makefile's test target installs it)")
    make_report(str(DATA / "full_stack_takeoff.mcap"), tmp_path)
    shot = tmp_path / "screen.png"
    with tempfile.TemporaryDirectory() as profile:
        r = subprocess.run([chromium, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                            "--no-first-run", "--disable-background-networking", "--disable-component-update",
                            "--disable-sync", f"--user-data-dir={profile}", "--hide-scrollbars",
                            f"--window-size={SCREEN[0]},{SCREEN[1]}", f"--screenshot={shot}",
                            (tmp_path / "index.html").as_uri()], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and shot.exists(), r.stderr[-2000:]
    img = np.asarray(Image.open(shot).convert("RGB"))
    assert img.shape[:2] == (SCREEN[1], SCREEN[0])
    passed, failed = _rows_with(img, _rgb(PASS_COLOR)), _rows_with(img, _rgb(FAIL_COLOR))
    # this 3.5 s log passes some thresholds and fails others (it ends at take-off): both show
    assert passed.size > 50 and failed.size > 30, (passed.size, failed.size)
    table_bottom = max(passed.max(), failed.max())
    assert table_bottom < SCREEN[1] // 2  # the verdict is the top of the page
    line = np.abs(img[table_bottom:].astype(int) - [31, 119, 180]).max(axis=2) <= 12  # matplotlib's first colour
    assert line.sum() > 300, "the first plot does not start on the first screen, below the verdict"
