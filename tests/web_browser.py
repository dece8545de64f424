"""Headless Chromium driven over the DevTools protocol for the dashboard tests (standard library only).

Chromium is started with ``--remote-debugging-pipe``: it reads protocol commands from file
descriptor 3 and writes replies and events to descriptor 4, each message JSON ended by a NUL
byte. No debugging port is opened, and ``--host-resolver-rules`` keeps the browser on the loopback.
"""

from __future__ import annotations

import base64
import json
import os
import shutil
import subprocess
import tempfile
import threading
import time
from pathlib import Path

CANDIDATES = ("/usr/lib/chromium/chromium", "chromium", "chromium-browser")


def find_chromium() -> str | None:
    for name in CANDIDATES:
        path = name if os.path.isabs(name) else shutil.which(name)
        if path and os.access(path, os.X_OK):
            return path
    return None


class BrowserError(RuntimeError):
    pass


class Chromium:
    """One headless Chromium process with one page, attached through the DevTools pipe.

    Parameters
    ----------
    width, height : int
        Viewport size in CSS pixels.
    """

    def __init__(self, width: int = 1600, height: int = 1200, timeout_s: float = 20.0):
        binary = find_chromium()
        if binary is None:
            raise BrowserError("chromium not found (apt-get install chromium)")
        self.timeout_s = timeout_s
        self._profile = tempfile.TemporaryDirectory(prefix="assys-chromium-")
        to_browser_r, self._to_browser = os.pipe()
        self._from_browser, from_browser_w = os.pipe()

        def wire_pipes():  # in the child: the protocol expects exactly descriptors 3 and 4
            high_r = os.dup(to_browser_r) if to_browser_r < 10 else to_browser_r
            high_w = os.dup(from_browser_w) if from_browser_w < 10 else from_browser_w
            os.dup2(high_r, 3)
            os.dup2(high_w, 4)

        args = [
            binary,
            "--headless",
            "--remote-debugging-pipe",
            f"--user-data-dir={self._profile.name}",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-dev-shm-usage",
            "--no-first-run",
            "--no-default-browser-check",
            "--disable-extensions",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--disable-default-apps",
            "--disable-domain-reliability",
            "--disable-client-side-phishing-detection",
            "--metrics-recording-only",
            "--mute-audio",
            "--hide-scrollbars",
            "--host-resolver-rules=MAP * ~NOTFOUND , EXCLUDE 127.0.0.1",  # nothing but the loopback
            f"--window-size={width},{height}",
            "about:blank",
        ]
        self._proc = subprocess.Popen(
            args,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            close_fds=False,
            preexec_fn=wire_pipes,
        )
        os.close(to_browser_r)
        os.close(from_browser_w)
        self._next_id = 0
        self._replies: dict[int, dict] = {}
        self._cond = threading.Condition()
        self._closed = False
        self._reader = threading.Thread(target=self._read_loop, daemon=True)
        self._reader.start()
        self._stderr_tail: list[bytes] = []
        threading.Thread(target=self._drain_stderr, daemon=True).start()
        try:
            self.session = self._attach_page()
            self.send("Page.enable")
            self.send("Runtime.enable")
            self.send(
                "Emulation.setDeviceMetricsOverride", width=width, height=height, deviceScaleFactor=1, mobile=False
            )
        except Exception:
            self.close()
            raise

    # ------------------------------------------------------------ protocol plumbing
    def _drain_stderr(self) -> None:
        for line in self._proc.stderr:
            self._stderr_tail = (self._stderr_tail + [line])[-20:]

    def _read_loop(self) -> None:
        buffer = b""
        while True:
            try:
                chunk = os.read(self._from_browser, 1 << 16)
            except OSError:
                chunk = b""
            if not chunk:
                break
            buffer += chunk
            while b"\0" in buffer:
                raw, buffer = buffer.split(b"\0", 1)
                message = json.loads(raw)
                if "id" in message:
                    with self._cond:
                        self._replies[message["id"]] = message
                        self._cond.notify_all()
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    def send(self, method: str, session: str | None = "page", **params):
        """Send one command and wait for its result (dict); raises BrowserError on a protocol error."""
        with self._cond:
            self._next_id += 1
            msg_id = self._next_id
        message = {"id": msg_id, "method": method, "params": params}
        if session == "page":
            session = getattr(self, "session", None)
        if session:
            message["sessionId"] = session
        os.write(self._to_browser, json.dumps(message).encode() + b"\0")
        deadline = time.monotonic() + self.timeout_s
        with self._cond:
            while msg_id not in self._replies:
                left = deadline - time.monotonic()
                if self._closed or left <= 0:
                    tail = b"".join(self._stderr_tail).decode(errors="replace")[-1500:]
                    raise BrowserError(
                        f"no reply to {method} ({'browser exited' if self._closed else 'timeout'}); "
                        f"chromium said: {tail}"
                    )
                self._cond.wait(left)
            reply = self._replies.pop(msg_id)
        if "error" in reply:
            raise BrowserError(f"{method} failed: {reply['error']}")
        return reply.get("result", {})

    def _attach_page(self) -> str:
        deadline = time.monotonic() + self.timeout_s
        while True:
            targets = self.send("Target.getTargets", session=None)["targetInfos"]
            pages = [t for t in targets if t["type"] == "page"]
            if pages:
                break
            if time.monotonic() > deadline:
                raise BrowserError("chromium opened no page")
            time.sleep(0.05)
        return self.send("Target.attachToTarget", session=None, targetId=pages[0]["targetId"], flatten=True)[
            "sessionId"
        ]

    # ------------------------------------------------------------ page helpers
    def navigate(self, url: str) -> None:
        self.send("Page.navigate", url=url)

    def evaluate(self, expression: str):
        """The value of a JavaScript expression in the page (promises awaited)."""
        result = self.send("Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in result:
            raise BrowserError(
                f"page script failed: {result['exceptionDetails'].get('text')} "
                f"{result['exceptionDetails'].get('exception', {}).get('description', '')}"
            )
        return result["result"].get("value")

    def wait_for(self, expression: str, timeout_s: float = 10.0, interval_s: float = 0.05):
        """Poll a JavaScript expression until it is truthy; return its value or raise BrowserError."""
        deadline = time.monotonic() + timeout_s
        value = None
        while time.monotonic() < deadline:
            try:
                value = self.evaluate(expression)
            except BrowserError:
                value = None  # the page may be between documents
            if value:
                return value
            time.sleep(interval_s)
        raise BrowserError(f"timed out after {timeout_s} s waiting for: {expression} (last value {value!r})")

    def click(self, selector: str) -> None:
        """A real mouse click (press and release) at the centre of the element."""
        box = self.evaluate(
            f"(() => {{ const r = document.querySelector({json.dumps(selector)}).getBoundingClientRect();"
            " return [r.left + r.width / 2, r.top + r.height / 2, r.width, r.height]; })()"
        )
        x, y, w, h = box
        if w <= 0 or h <= 0:
            raise BrowserError(f"{selector} is not visible")
        self.send("Input.dispatchMouseEvent", type="mouseMoved", x=x, y=y)
        self.send("Input.dispatchMouseEvent", type="mousePressed", x=x, y=y, button="left", clickCount=1)
        self.send("Input.dispatchMouseEvent", type="mouseReleased", x=x, y=y, button="left", clickCount=1)

    def screenshot(self, path: Path, full_page: bool = True) -> Path:
        params = {"format": "png"}
        if full_page:
            params["captureBeyondViewport"] = True
            height = self.evaluate("document.documentElement.scrollHeight")
            width = self.evaluate("document.documentElement.scrollWidth")
            params["clip"] = {"x": 0, "y": 0, "width": width, "height": height, "scale": 1}
        data = self.send("Page.captureScreenshot", **params)["data"]
        path = Path(path)
        path.write_bytes(base64.b64decode(data))
        return path

    def close(self) -> None:
        try:
            if self._proc.poll() is None:
                try:
                    self.send("Browser.close", session=None)
                except BrowserError:
                    pass
                try:
                    self._proc.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    self._proc.kill()
                    self._proc.wait(timeout=5)
        finally:
            for fd in (self._to_browser, self._from_browser):
                try:
                    os.close(fd)
                except OSError:
                    pass
            self._profile.cleanup()

    def __enter__(self) -> "Chromium":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def main(argv=None) -> int:
    """Save a screenshot of the dashboard showing the AVOID scene: ``python tests/web_browser.py OUT.png``."""
    import argparse
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from web_fake import avoiding_fake

    from assys.web import DashboardServer

    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("out", type=Path)
    parser.add_argument("--state", default=None, help="show this state instead of AVOID (e.g. FAULT)")
    parser.add_argument("--width", type=int, default=1600)
    parser.add_argument("--height", type=int, default=1200)
    parser.add_argument("--demo", action="store_true", help="the real supervisor on the demo cell, shot in AVOID")
    args = parser.parse_args(argv)
    if args.demo:
        return _demo_screenshot(args)
    fake = avoiding_fake()
    if args.state:
        fake.set_state(
            args.state, "camera cam2 frozen: no new frame for 180 ms" if args.state == "FAULT" else "scripted"
        )
    fake.advance(1)
    with DashboardServer(fake) as server, Chromium(args.width, args.height) as browser:
        browser.navigate(server.url)
        browser.wait_for(
            "[0, 1, 2].every((i) => document.getElementById(`view-img-${i}`)?.complete"
            " && document.getElementById(`view-img-${i}`).naturalWidth > 0)"
        )
        time.sleep(0.5)
        browser.screenshot(args.out)
    print(args.out)
    return 0


def _demo_screenshot(args) -> int:
    from assys.sim.scenario import DemoCell
    from assys.web import DashboardServer

    with DemoCell() as cell:
        supervisor = cell.make_supervisor()
        supervisor.start()
        try:
            with DashboardServer(supervisor, refresh_ms=100) as server, Chromium(args.width, args.height) as browser:
                browser.navigate(server.url)
                wanted = args.state or "AVOID"
                browser.wait_for(
                    f"document.getElementById('state').textContent === '{wanted}'", timeout_s=60, interval_s=0.01
                )
                time.sleep(0.25)
                browser.screenshot(args.out)
        finally:
            supervisor.stop()
    print(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
