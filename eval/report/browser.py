"""Look at a report as a reader would: report.html rendered by a headless Chromium, as a PNG.

    python -m trajcheck.eval.report.browser REPORT.html SHOT.png [--width 1400] [--height 4000]

Uses the system's Chromium (Debian: `apt-get install chromium`; `chromium`, `chromium-browser`
or `google-chrome` on PATH, or $CHROMIUM), headless, with a fresh profile and nothing that
reaches the network (no first-run, background networking, component updates or sync). The page
is opened from the file itself: report.html needs nothing else (figures embedded).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

__all__ = ["CHROMIUM_FLAGS", "find_chromium", "screenshot"]

#: Headless, no sandbox (containers run as root), nothing fetched or synced.
CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--hide-scrollbars",
)

_NAMES = ("chromium", "chromium-browser", "google-chrome")


def find_chromium() -> str | None:
    """The Chromium executable: $CHROMIUM, else the first of `_NAMES` on PATH; None if none."""
    given = os.environ.get("CHROMIUM")
    if given:
        return given
    return next((p for name in _NAMES if (p := shutil.which(name))), None)


def screenshot(
    page: str | Path,
    out: str | Path,
    *,
    width: int = 1400,
    height: int = 4000,
    timeout_s: float = 120.0,
) -> Path:
    """Render `page` (an HTML file) headless at width x height CSS pixels into the PNG `out`.

    Raises FileNotFoundError when no Chromium is found, RuntimeError (with Chromium's output)
    when it writes no screenshot.
    """
    exe = find_chromium()
    if exe is None:
        raise FileNotFoundError("no Chromium found (install chromium, or set $CHROMIUM)")
    out = Path(out).resolve()
    out.unlink(missing_ok=True)
    with tempfile.TemporaryDirectory(prefix="trajcheck-chromium-") as profile:
        cmd = [
            exe,
            *CHROMIUM_FLAGS,
            f"--user-data-dir={profile}",
            f"--window-size={width},{height}",
            f"--screenshot={out}",
            Path(page).resolve().as_uri(),
        ]
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, check=False)
    if not out.is_file():
        raise RuntimeError(f"{exe} wrote no screenshot (exit {done.returncode}): {done.stderr}")
    return out


def main(argv: list[str] | None = None) -> int:
    """The command line above; prints the screenshot's path."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("page", type=Path, help="report.html (or any HTML file)")
    parser.add_argument("out", type=Path, help="the screenshot, PNG")
    parser.add_argument("--width", type=int, default=1400)
    parser.add_argument("--height", type=int, default=4000)
    args = parser.parse_args(argv)
    try:
        print(screenshot(args.page, args.out, width=args.width, height=args.height))
    except (FileNotFoundError, RuntimeError) as err:
        print(f"Error: {err}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
