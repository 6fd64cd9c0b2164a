"""A minimal Chrome DevTools Protocol client (over tornado's websocket) for tests/test_docs.py:
open pages in headless Chromium, collect console errors, exceptions and failed loads, check
that every image loaded, and save a screenshot of each page."""

from __future__ import annotations

import asyncio
import base64
import json
import subprocess
import time
from pathlib import Path

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--hide-scrollbars", "--window-size=1280,900", "--remote-debugging-port=0"]

IMAGES_JS = """(() => {
  const imgs = Array.from(document.images);
  return JSON.stringify({
    images: imgs.length,
    broken: imgs.filter(i => !(i.complete && i.naturalWidth > 0)).map(i => i.currentSrc || i.src),
    title: document.title,
    math: document.querySelectorAll("div.math, span.math").length,
    typeset: document.querySelectorAll("mjx-container").length,
    ready: document.readyState,
  });
})()"""


class _Session:
    """One DevTools websocket; ``session`` targets an attached page (flat sessions)."""

    def __init__(self, ws, session: str | None = None) -> None:
        self.ws, self.next_id, self.events, self.session = ws, 0, [], session

    def on(self, session: str) -> "_Session":
        other = _Session(self.ws, session)
        other.events = self.events
        other.counter = self
        return other

    def _ident(self) -> int:
        owner = getattr(self, "counter", self)
        owner.next_id += 1
        return owner.next_id

    async def call(self, method: str, params: dict | None = None, timeout: float = 30.0) -> dict:
        ident = self._ident()
        message = {"id": ident, "method": method, "params": params or {}}
        if self.session:
            message["sessionId"] = self.session
        await self.ws.write_message(json.dumps(message))
        deadline = time.monotonic() + timeout
        while True:
            message = await asyncio.wait_for(self.ws.read_message(), max(0.1, deadline - time.monotonic()))
            if message is None:
                raise RuntimeError("DevTools connection closed")
            data = json.loads(message)
            if data.get("id") == ident:
                if "error" in data:
                    raise RuntimeError(f"{method}: {data['error']}")
                return data.get("result", {})
            self.events.append(data)

    def page_events(self) -> list[dict]:
        return [e for e in self.events if e.get("sessionId") == self.session]

    async def wait_event(self, name: str, timeout: float) -> bool:
        if any(e.get("method") == name for e in self.page_events()):
            return True
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                message = await asyncio.wait_for(self.ws.read_message(), deadline - time.monotonic())
            except asyncio.TimeoutError:
                return False
            data = json.loads(message)
            self.events.append(data)
            if data.get("method") == name and data.get("sessionId") == self.session:
                return True
        return False

    async def drain(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            try:
                message = await asyncio.wait_for(self.ws.read_message(), deadline - time.monotonic())
            except asyncio.TimeoutError:
                return
            self.events.append(json.loads(message))


def _errors(events: list[dict]) -> list[str]:
    found = []
    for e in events:
        method, params = e.get("method"), e.get("params", {})
        if method == "Runtime.consoleAPICalled" and params.get("type") in ("error", "assert"):
            found.append("console." + params["type"] + ": " + " ".join(str(a.get("value", a.get("description", "")))
                                                                    for a in params.get("args", [])))
        elif method == "Runtime.exceptionThrown":
            found.append("exception: " + json.dumps(params.get("exceptionDetails", {}))[:500])
        elif method == "Log.entryAdded" and params.get("entry", {}).get("level") == "error":
            entry = params["entry"]
            found.append(f"log ({entry.get('source')}): {entry.get('text')} {entry.get('url', '')}")
        elif method == "Network.loadingFailed" and not params.get("canceled"):
            found.append(f"failed load: {params.get('errorText')} ({params.get('type')})")
    return found


async def _run(chromium: str, urls: dict[str, str], shots: Path, profile: Path) -> dict:
    from tornado.websocket import websocket_connect

    profile.mkdir(parents=True, exist_ok=True)
    proc = subprocess.Popen([chromium, *FLAGS, f"--user-data-dir={profile}", "about:blank"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        port_file = profile / "DevToolsActivePort"
        deadline = time.monotonic() + 60
        while not port_file.exists() or len(port_file.read_text().split()) < 2:
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"chromium did not start: {proc.stderr.read()[-2000:] if proc.poll() is not None else 'timeout'}")
            await asyncio.sleep(0.2)
        port, path = port_file.read_text().split()[:2]
        browser = _Session(await websocket_connect(f"ws://127.0.0.1:{port}{path}", max_message_size=64 << 20))
        report = {}
        for name, url in urls.items():
            target = await browser.call("Target.createTarget", {"url": "about:blank"})
            attached = await browser.call("Target.attachToTarget", {"targetId": target["targetId"], "flatten": True})
            page = browser.on(attached["sessionId"])
            for domain in ("Page", "Runtime", "Log", "Network"):
                await page.call(f"{domain}.enable")
            await page.call("Page.navigate", {"url": url})
            loaded = await page.wait_event("Page.loadEventFired", 60)
            await page.drain(1.0)
            deadline = time.monotonic() + 30  # MathJax typesets after the load event
            while True:
                state = json.loads((await page.call("Runtime.evaluate", {"expression": IMAGES_JS, "returnByValue": True}))
                                   ["result"]["value"])
                if state["typeset"] >= state["math"] or time.monotonic() > deadline:
                    break
                await page.drain(0.5)
            shot = await page.call("Page.captureScreenshot", {"format": "png"})
            (shots / f"{name}.png").write_bytes(base64.b64decode(shot["data"]))
            report[name] = {"url": url, "loaded": loaded, "images": state["images"], "broken_images": state["broken"],
                            "title": state["title"], "math": state["math"], "typeset": state["typeset"],
                            "errors": _errors(page.page_events())}
            await browser.call("Target.closeTarget", {"targetId": target["targetId"]})
        browser.ws.close()
        return report
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()


def open_pages(chromium: str, urls: dict[str, str], shots: Path, profile: Path) -> dict:
    """{name: {loaded, images, broken_images, title, math, typeset, errors}} for each url (math: the
    page's math elements, typeset: those MathJax rendered); screenshots in ``shots``."""
    return asyncio.run(_run(chromium, urls, shots, profile))
