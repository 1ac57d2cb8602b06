"""The README's screenshots of the Rerun web viewer (docs/figures/rerun_view.png, rerun_view_camera.png).

    PYTHONPATH=src python scripts/viewer_screenshot.py [--only paper|camera] [--out docs/figures]

``paper``: the paper's 50 s run (``snpd reproduce``), as ``snpd view RUN_DIR --serve`` shows it.
``camera``: ``examples/wedge_rendered.yaml`` for 15 s with ``--rerun FILE.rrd`` (the rendered camera's
frames with the tags found), served the same way. Each is opened in headless Chromium (Debian's
``chromium``, driven by ``playwright``; software rendering) at 1600 x 900, and captured once the
page has stopped changing (two screenshots 2 s apart alike, at most 180 s).
"""

from __future__ import annotations

import argparse
import contextlib
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

SHOTS = {"paper": "rerun_view.png", "camera": "rerun_view_camera.png"}


def find_chromium() -> str | None:
    """Debian's ``chromium`` (or ``chromium-browser``) on the PATH; None without it."""
    return shutil.which("chromium") or shutil.which("chromium-browser")


@contextlib.contextmanager
def browser_page(url: str, chromium: str):
    """A headless Chromium page at ``url``, 1600 x 900 (the README's screenshots), rendering in
    software (no GPU here); the browser closes when the block ends. Needs ``playwright``."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium, args=[
            "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--no-sandbox"])
        try:
            page = browser.new_page(viewport={"width": 1600, "height": 900})
            page.goto(url)
            yield page
        finally:
            browser.close()


def recording(kind: str, work: Path) -> Path:
    """The .rrd to show: the run made here, as the README's command makes it."""
    snpd = [sys.executable, "-m", "snpd.cli"]
    if kind == "paper":
        subprocess.run([*snpd, "reproduce", "--out", str(work / "paper"), "--quiet"], check=True)
        subprocess.run([*snpd, "view", str(work / "paper"), "--out", str(work / "paper.rrd")], check=True)
        return work / "paper.rrd"
    subprocess.run([*snpd, "reproduce", "--config", str(ROOT / "examples" / "wedge_rendered.yaml"), "--duration", "15",
                    "--out", str(work / "wedge"), "--rerun", str(work / "wedge.rrd"), "--quiet"], check=True)
    return work / "wedge.rrd"


def screenshot(rrd: Path, out: Path, chromium: str) -> None:
    from snpd.report.rerun_server import web_viewer

    with web_viewer(rrd, "viewer_screenshot.py") as viewer:
        if viewer is None:
            raise SystemExit("the web viewer did not start")
        with browser_page(viewer.url, chromium) as page:
            deadline, last = time.monotonic() + 180, b""
            while True:
                time.sleep(2)
                shot = page.screenshot()
                if shot == last or time.monotonic() > deadline:
                    break
                last = shot
    out.write_bytes(shot)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="viewer_screenshot.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", choices=list(SHOTS), help="only this screenshot")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "figures", help="folder for the PNGs")
    args = ap.parse_args(argv)
    chromium = find_chromium()
    if chromium is None:
        ap.error("needs Chromium (Debian: apt-get install chromium)")
    with tempfile.TemporaryDirectory() as work:
        for kind in [args.only] if args.only else list(SHOTS):
            screenshot(recording(kind, Path(work)), args.out / SHOTS[kind], chromium)
            print(f"wrote {args.out / SHOTS[kind]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
