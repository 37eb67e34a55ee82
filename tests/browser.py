"""The live map from the outside, for tests and benchmarks: its websocket feed as a browser sees it, and
a real headless Chromium driven over the Chrome DevTools Protocol (CDP: a websocket of JSON commands,
https://chromedevtools.github.io/devtools-protocol/), with aiohttp as the only client library."""

from __future__ import annotations

import asyncio
import base64
import contextlib
import json
import os
import shutil
import signal
import subprocess
import tempfile
import threading
import time
from collections.abc import AsyncIterator, Callable
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import aiohttp

CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")


def chromium() -> str | None:
    return next((p for p in map(shutil.which, CHROMIUM_NAMES) if p), None)


def ws_url(page_url: str) -> str:
    """The feed of a map page URL (http://host:port/#token=...)."""
    u = urlsplit(page_url)
    token = u.fragment.split("token=", 1)[1]
    return f"ws://{u.netloc}/ws?token={token}"


class MapFeed:
    """One browser's websocket: every message it is sent, in order."""

    def __init__(self, ws: aiohttp.ClientWebSocketResponse):
        self.ws = ws
        self.received: list[dict[str, Any]] = []

    async def next(self, timeout_s: float = 10.0) -> dict[str, Any]:
        msg = await self.ws.receive(timeout=timeout_s)
        if msg.type != aiohttp.WSMsgType.TEXT:
            raise ConnectionError(f"the feed ended: {msg.type!r}")
        obj: dict[str, Any] = json.loads(msg.data)
        self.received.append(obj)
        return obj

    async def until(self, pred: Callable[[dict[str, Any]], bool], timeout_s: float) -> dict[str, Any] | None:
        """The first message `pred` holds for within `timeout_s`, or None."""
        end = time.monotonic() + timeout_s
        while (left := end - time.monotonic()) > 0:
            try:
                m = await self.next(left)
            except TimeoutError:
                return None
            if pred(m):
                return m
        return None

    async def send(self, obj: Any) -> None:
        await self.ws.send_str(obj if isinstance(obj, str) else json.dumps(obj))


@contextlib.asynccontextmanager
async def map_feed(page_url: str, **headers: str) -> AsyncIterator[MapFeed]:
    async with aiohttp.ClientSession() as http, http.ws_connect(ws_url(page_url), headers=headers or None) as ws:
        yield MapFeed(ws)


class Page:
    """A page in headless Chromium, driven over CDP."""

    def __init__(self, ws: aiohttp.ClientWebSocketResponse):
        self.ws = ws
        self._id = 0

    async def call(self, method: str, **params: Any) -> dict[str, Any]:
        self._id += 1
        await self.ws.send_json({"id": self._id, "method": method, "params": params})
        while True:
            msg = await self.ws.receive_json(timeout=30)
            if msg.get("id") == self._id:
                if "error" in msg:
                    raise RuntimeError(f"CDP {method}: {msg['error']}")
                result: dict[str, Any] = msg.get("result", {})
                return result

    async def evaluate(self, expression: str) -> Any:
        r = await self.call("Runtime.evaluate", expression=expression, returnByValue=True)
        return r.get("result", {}).get("value")

    async def wait_for(self, expression: str, timeout_s: float) -> Any:
        """The value of `expression` once it is truthy, or None after `timeout_s`."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            v = await self.evaluate(expression)
            if v:
                return v
            await asyncio.sleep(0.2)
        return None

    async def screenshot(self, path: Path) -> Path:
        r = await self.call("Page.captureScreenshot", format="png")
        path.write_bytes(base64.b64decode(r["data"]))
        return path


@contextlib.asynccontextmanager
async def headless_page(url: str, width: int = 1400, height: int = 900) -> AsyncIterator[Page]:
    """`url` open in a fresh headless Chromium (its own profile), for as long as the block runs."""
    exe = chromium()
    if exe is None:
        raise FileNotFoundError("no Chromium on this machine")
    with tempfile.TemporaryDirectory(prefix="swarm-chromium-", ignore_cleanup_errors=True) as profile:
        # its own process group (start_new_session): its renderers and helpers are killed with it
        proc = subprocess.Popen(
            [exe, "--headless=new", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-extensions",
             f"--user-data-dir={profile}", "--remote-debugging-port=0", f"--window-size={width},{height}", url],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True,
        )  # fmt: skip
        try:
            devtools = await asyncio.wait_for(asyncio.to_thread(_devtools_address, proc), 60)
            async with aiohttp.ClientSession() as http:
                page_ws = None
                for _ in range(100):
                    async with http.get(f"http://{devtools}/json/list") as r:
                        pages = [t for t in await r.json() if t.get("type") == "page"]
                    if pages:
                        page_ws = pages[0]["webSocketDebuggerUrl"]
                        break
                    await asyncio.sleep(0.1)
                if page_ws is None:
                    raise RuntimeError("Chromium opened no page")
                async with http.ws_connect(page_ws, max_msg_size=64 * 2**20) as ws:
                    yield Page(ws)
        finally:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)


def _devtools_address(proc: subprocess.Popen[str]) -> str:
    """host:port from Chromium's 'DevTools listening on ws://127.0.0.1:PORT/devtools/browser/...' line."""
    assert proc.stderr is not None
    for line in proc.stderr:
        if "DevTools listening on ws://" in line:  # then keep draining its log, or a full pipe stalls it
            threading.Thread(target=proc.stderr.read, daemon=True).start()
            return line.split("ws://", 1)[1].split("/", 1)[0]
    raise RuntimeError(f"Chromium exited ({proc.wait()}) before opening its DevTools port")
