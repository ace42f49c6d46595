"""Redraw the app's screenshots in docs/ (``app_page.png``, ``app_compare.png``) from the shipped agents.

    MUJOCO_GL=egl python scripts/screenshots.py [--out docs] [--seed 11] [--steps 30]

Serves the app as ``python -m app`` does (the default checkpoint, compare mode over ``checkpoints/``) on a free
loopback port, opens it in Debian's chromium through Playwright (``scripts/install.sh --dev`` installs both),
lets the agent walk ``--steps`` steps in the room of ``--seed``, asks the room's first suggested question, clicks the
first object of the knowledge list so the timeline follows it, and saves the page; then the compare page of the
same room, after a few seconds of play.  Nothing here is typed in: the page shows what the served agents answer.
"""

from __future__ import annotations

import argparse
import shutil
import socket
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
CHROMIUM_ARGS = ["--no-sandbox", "--disable-background-networking", "--disable-component-update", "--no-first-run"]
VIEWPORT = {"width": 1400, "height": 900}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default=str(REPO / "docs"), help="folder for app_page.png and app_compare.png")
    p.add_argument("--seed", type=int, default=11, help="room seed of both pages")
    p.add_argument("--steps", type=int, default=30, help="agent steps before the picture")
    args = p.parse_args(argv)

    import uvicorn
    from playwright.sync_api import sync_playwright

    from app.main import create_app
    from app.settings import ServerSettings, default_checkpoint

    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        sys.exit("error: Debian's chromium is not installed (bash scripts/install.sh --dev)")
    checkpoint = default_checkpoint()
    if checkpoint is None:
        sys.exit("error: the shipped checkpoint is not here (checkpoints/); nothing to show")
    port = _free_port()
    settings = ServerSettings(port=port, checkpoint=checkpoint, seed=0, start_playing=False, viser=False)
    server = uvicorn.Server(uvicorn.Config(create_app(settings), host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 120
    while not server.started:
        if time.monotonic() > deadline or not thread.is_alive():
            sys.exit("error: the app server did not start")
        time.sleep(0.1)
    url = f"http://127.0.0.1:{port}/"
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport=VIEWPORT, bypass_csp=True)
            page.goto(f"{url}?seed={args.seed}")
            page.wait_for_function("document.getElementById('ego').naturalWidth > 0", timeout=60_000)
            page.wait_for_function("document.querySelectorAll('#suggestions .chip').length >= 1", timeout=60_000)
            for _ in range(args.steps):
                page.click("#step")
                page.wait_for_timeout(60)
            page.locator("#suggestions .chip").first.click()
            page.wait_for_function("document.querySelectorAll('#answers li').length === 5", timeout=30_000)
            page.locator("#objects li").first.click()
            page.wait_for_timeout(1500)
            page.screenshot(path=str(out / "app_page.png"), full_page=True)
            print(f"wrote {out / 'app_page.png'}: {page.locator('#agent-info').inner_text()}")
            page.close()

            page = browser.new_page(viewport=VIEWPORT, bypass_csp=True)
            page.goto(f"{url}?compare&seed={args.seed}")
            page.wait_for_function("document.querySelectorAll('#compare .column').length >= 2", timeout=60_000)
            page.wait_for_function("document.querySelectorAll('#suggestions .chip').length >= 1", timeout=60_000)
            page.click("#play")  # the group walks a few seconds, then holds still for the picture
            page.wait_for_timeout(3000)
            page.click("#pause")
            page.fill("#question", page.locator("#suggestions .chip").first.inner_text())
            page.wait_for_function(
                "[...document.querySelectorAll('#compare .column')].every((c) => c.querySelectorAll('.answers li')"
                ".length === 5)",
                timeout=60_000,
            )
            page.wait_for_timeout(1500)
            page.screenshot(path=str(out / "app_compare.png"))
            print(f"wrote {out / 'app_compare.png'}: {page.locator('#agent-info').inner_text()}")
            browser.close()
    finally:
        server.should_exit = True
        thread.join(timeout=30)


if __name__ == "__main__":
    main()
