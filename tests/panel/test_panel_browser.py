"""The panel in a real browser: Debian's Chromium driven by playwright (``make test``
installs it; a browser download by playwright cannot work here).

``robocrane demo --panel`` on a free port; the page is opened, control taken, servo and a
mode button clicked (the controller's mode changes, asked over the command socket), the
scopes seen to update, a target outside the workspace typed (the violation named, nothing
moves), a feasible one previewed and confirmed (the platform gets there), and the 3-D
view's screenshot checked to have drawn. With ``ROBOCRANE_PANEL_SCREENSHOT=FILE`` the
page's screenshot is saved there (``docs/panel.png``).
"""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytestmark = pytest.mark.slow

CHROMIUM = "/usr/bin/chromium"
FLAGS = ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-quic",
         "--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
TIMEOUT_S = 90.0
"""Generous: two shared cores, a software renderer, the panel at nice 19."""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_for(what: str, fn: Callable[[], Any], timeout_s: float = TIMEOUT_S) -> Any:
    t_end = time.monotonic() + timeout_s
    last: Any = None
    while time.monotonic() < t_end:
        try:
            last = fn()
        except Exception as exc:  # (not there yet)
            last = exc
        if last and not isinstance(last, Exception):
            return last
        time.sleep(0.2)
    raise AssertionError(f"timed out waiting for {what} (last: {last!r})")


@pytest.fixture
def demo(tmp_path: Path, runtime_dir: Path) -> Iterator[dict[str, Any]]:
    if not os.path.exists(CHROMIUM):
        pytest.skip("Debian's chromium is not installed (make test installs it)")
    pytest.importorskip("playwright.sync_api")
    port = _free_port()
    sock = runtime_dir / "servo.sock"
    out, err = tmp_path / "demo.out", tmp_path / "demo.err"
    with open(out, "wb") as fo, open(err, "wb") as fe:
        proc = subprocess.Popen(
            [sys.executable, "-m", "robocrane.apps.cli", "demo", "--panel", "--port",
             str(port), "--socket", str(sock), "--duration", "900"],
            stdout=fo, stderr=fe, env=dict(os.environ))
    try:
        url = wait_for("the panel's address", lambda: next(
            (line.split(": ", 1)[1].strip() for line in out.read_text().splitlines()
             if line.startswith("robocrane panel: http")), None) if proc.poll() is None
            else pytest.fail(f"the demo ended: {err.read_text()[-2000:]}"))
        yield {"url": url, "socket": sock, "proc": proc, "err": err}
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def test_panel_in_a_real_browser(demo: dict[str, Any]) -> None:
    from playwright.sync_api import sync_playwright

    from robocrane.apps.channel import ChannelClient

    ctl = ChannelClient(demo["socket"], timeout_s=30.0)

    def status() -> dict[str, Any]:
        return ctl.status()

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
        page = browser.new_page(viewport={"width": 1600, "height": 1000})
        page.set_default_timeout(TIMEOUT_S * 1000)
        page.goto(demo["url"])
        page.wait_for_selector("#rc-status")
        wait_for("the first snapshot", lambda: "frame" in page.inner_text("#rc-status"))

        def click(name: str) -> None:
            page.get_by_role("button", name=name, exact=True).click()

        click("Take control")
        wait_for("control", lambda: "(you)" in page.inner_text("#rc-holder"))
        # stop the script's run (the operator takes over), reset, servo on
        # (on a loaded machine the page may take the first click before it shows this
        # browser in control: an operator clicks again, so does the test)
        # (the script's own run may have latched a fault already on a heavily loaded
        # machine — the real-time loop skips periods — which stops it as well)
        for _ in range(3):
            click("Stop")
            try:
                wait_for("stopping", lambda: status()["mode"] in ("stopping", "stopped",
                                                                   "fault"), timeout_s=15.0)
                break
            except AssertionError:
                continue
        try:
            wait_for("stopped", lambda: status()["mode"] in ("stopped", "fault"))
        except AssertionError as exc:
            raise AssertionError(f"{exc}; the controller's status: {status()}") from None
        click("Reset fault")
        wait_for("reset", lambda: status()["mode"] == "off")
        click("Servo on")
        wait_for("servo on in the controller", lambda: status()["mode"] == "rate")
        wait_for("the mode lit on the page", lambda: "RATE" in page.inner_text("#rc-mode"))
        click("Platform frame")
        wait_for("the platform frame in the controller",
                 lambda: status()["frame"] == "platform")
        wait_for("the frame on the page",
                 lambda: "frame platform" in page.inner_text("#rc-mode"))
        while status()["rate"] < 0.3:  # (the go-to's speed scales with the rate)
            click("Rate +")
            time.sleep(0.3)
        # the scopes update
        first = page.inner_text("#rc-scopes")
        wait_for("the scopes to update", lambda: page.inner_text("#rc-scopes") != first
                 and "samples" in page.inner_text("#rc-scopes"))

        target = page.locator("xpath=//label[text()='Target X Y Z [m] RX RY RZ [deg]']"
                              "/ancestor::div[contains(@class,'mantine-Flex-root')][1]//input")
        confirm = page.get_by_role("button", name="Confirm go-to", exact=True)
        # a target outside the workspace: named, and nothing moves
        before = status()["pose_command_xyzrpy"]
        target.fill("0, 0, 0.3, 0, 0, 0")

        def named() -> bool:
            click("Preview target")
            time.sleep(1.0)
            return "below the upper plane" in page.inner_text("#rc-preview")

        wait_for("the named violation", named)
        assert confirm.is_disabled()
        time.sleep(1.0)
        st = status()
        assert st["mode"] == "rate"
        assert np.allclose(st["pose_command_xyzrpy"], before, atol=1e-6)
        # a feasible target: 10 cm towards the middle of the workspace and 10 cm up (the
        # demo runs near the band's edge and, later, down on the work table: where it
        # stands when the browser takes over depends on how fast the page came up), and
        # 3° about Z: previewed, confirmed, reached
        x, y, z, rx, ry, rz = before
        towards = -np.array([x, y]) / max(float(np.hypot(x, y)), 1e-9)
        step = min(0.10, float(np.hypot(x, y)))
        goal = [x + step * towards[0], y + step * towards[1], z - 0.10, rx, ry,
                rz + math.radians(3.0)]
        target.fill(", ".join(f"{v:.4f}" for v in goal[:3])
                    + ", " + ", ".join(f"{math.degrees(v):.3f}" for v in goal[3:]))
        # (the typed value reaches the server on its own message: on a loaded machine a
        # click right after typing may preview the previous target, so preview again)
        def previewed() -> bool:
            click("Preview target")
            time.sleep(1.0)
            return "reachable" in page.inner_text("#rc-preview")

        try:
            wait_for("the preview to pass", previewed)
        except AssertionError as exc:
            raise AssertionError(f"{exc}; the preview says: "
                                 f"{page.inner_text('#rc-preview')!r}; target {goal}") from None
        wait_for("confirm enabled", lambda: confirm.is_enabled())
        confirm.click()
        wait_for("the go-to to start", lambda: status()["mode"] in ("goto", "rate")
                 and abs(status()["pose_command_xyzrpy"][0] - x) > 1e-3)
        keep = os.environ.get("ROBOCRANE_PANEL_SCREENSHOT")
        if keep:  # the page for the README: on the way to the previewed target (the ghost)
            for close in page.locator(".mantine-Notification-root button").all():
                try:
                    close.click(timeout=1000)
                except Exception:
                    pass
            page.evaluate("document.querySelector('#rc-status')?.scrollIntoView()")
            time.sleep(1.0)
            page.screenshot(path=keep)

        def arrived() -> bool:
            st = status()
            p_ = st["pose_estimate_xyzrpy"]
            return (st["mode"] == "rate" and abs(p_[0] - goal[0]) < 0.005
                    and abs(p_[1] - goal[1]) < 0.005 and abs(p_[5] - goal[5]) < 0.005)

        try:
            wait_for("the platform at the target", arrived, timeout_s=2 * TIMEOUT_S)
        except AssertionError as exc:
            raise AssertionError(f"{exc}; target {goal}; the controller's status: "
                                 f"{status()}") from None
        assert not status()["fault"]
        # the 3-D view drew (not blank)
        time.sleep(1.0)
        shot = page.locator("canvas").first.screenshot()
        from io import BytesIO

        from PIL import Image

        img = np.asarray(Image.open(BytesIO(shot)).convert("RGB")).astype(float)
        colours = len(np.unique(img.reshape(-1, 3).astype(np.uint8), axis=0))
        assert img.std() > 8.0 and colours > 50, (img.std(), colours)
        browser.close()
    ctl.close()
    proc = demo["proc"]
    proc.send_signal(signal.SIGINT)
    assert proc.wait(60) == 0, demo["err"].read_text()[-2000:]
    assert not demo["socket"].exists()
