"""The report as a reader sees it: report.html rendered by a headless Chromium.

Skipped, visibly, where no Chromium is installed (`apt-get install chromium`); the same check by
hand: `python -m trajcheck.eval.report.browser REPORT.html SHOT.png`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scored_inputs import Scored
from typer.testing import CliRunner

from trajcheck.eval.cli import app
from trajcheck.eval.report.browser import find_chromium, screenshot

pytestmark = pytest.mark.skipif(
    find_chromium() is None, reason="no Chromium installed (apt-get install chromium)"
)


def _pixels(png: Path) -> np.ndarray:
    """(H, W, 3) uint8 of a PNG (matplotlib reads it; no other image library needed)."""
    import matplotlib.image as mpimg

    return (mpimg.imread(png)[..., :3] * 255).round().astype(np.uint8)


def _near(img: np.ndarray, rgb: tuple[int, int, int], tol: int = 12) -> np.ndarray:
    return (np.abs(img.astype(int) - np.array(rgb)) <= tol).all(-1)


def test_the_report_renders_with_its_table_and_figures(scored: Scored, tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["report", str(scored.scores), "--out", str(tmp_path / "r")])
    assert result.exit_code == 0, result.output
    shot = screenshot(tmp_path / "r" / "report.html", tmp_path / "shot.png", height=3000)
    img = _pixels(shot)
    assert img.shape == (3000, 1400, 3)
    rows = np.flatnonzero(~_near(img, (255, 255, 255), 0).all(1))
    # Text and tables from the top, the figure below them: not a blank or broken page.
    assert rows[0] < 100
    assert rows[-1] > 1500
    # The anomalous verdict in its colour (#b00), the figure's run curve and the flagged spans
    # in tab:red: the embedded PNG was decoded and drawn.
    assert _near(img, (187, 0, 0), 30).sum() > 50
    assert _near(img, (214, 39, 40), 20).sum() > 500
