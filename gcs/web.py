"""The live map's web server: the page and its assets (shipped in gcs/static), and a websocket feed.

aiohttp runs on its own asyncio loop in a thread, so the ground station's polling loop stays as it
is: that loop owns the picture and the MAVLink socket, and talks to this server only through two
thread-safe doors, `publish` / `send_to` (messages out) and `inbox` (what browsers said). A slow
browser never holds the others up: each has a sender task that sends its direct messages in order,
then only the newest map state, dropping the ones it had no time for.

Access: every websocket carries the session's token (the page reads it from the URL's fragment, which
browsers never send to a server or put in a Referer); a wrong or missing token, or a cross-site Origin,
gets 403. Messages from browsers are JSON objects of at most MAX_MESSAGE_BYTES; anything else is
counted, reported to the ground station's loop and dropped, and the connection stays up.
"""

from __future__ import annotations

import asyncio
import hmac
import ipaddress
import json
import logging
import queue
import secrets
import socket
import threading
from collections import deque
from dataclasses import dataclass, field
from importlib import resources
from typing import Any
from urllib.parse import urlsplit

from aiohttp import WSMsgType, web

log = logging.getLogger("swarm-gcs.web")

MAX_MESSAGE_BYTES = 16 * 1024  # an operator's message is a few dozen bytes
STATIC_FILES = {"index.html": "text/html", "map.js": "text/javascript", "map.css": "text/css"}
MAX_DIRECT = 64  # replies waiting for one browser; a reader that far behind is dropped
WS_HEARTBEAT_S = 10.0  # ping browsers so a vanished one is noticed and dropped


class WebError(RuntimeError):
    """The server cannot start: one line saying why."""


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@dataclass
class _Client:
    cid: int
    ws: web.WebSocketResponse
    wake: asyncio.Event = field(default_factory=asyncio.Event)
    direct: deque[str] = field(default_factory=deque)
    latest: str | None = None


@dataclass(frozen=True)
class Event:
    """What a browser did: "open", "message" (with its JSON object), "bad" (with the reason), "close"."""

    kind: str
    client: int
    body: Any = None


class MapServer:
    def __init__(self, host: str, port: int, token: str | None = None):
        self.host, self.port = host, port
        self.token = token or secrets.token_urlsafe(18)
        self.inbox: queue.Queue[Event] = queue.Queue()
        self.bad_messages = 0
        self.refused = 0  # connections without the token or from another site
        self._clients: dict[int, _Client] = {}
        self._next_id = 1
        self._loop: asyncio.AbstractEventLoop | None = None
        self._runner: web.AppRunner | None = None
        self._thread: threading.Thread | None = None
        self._stopped: asyncio.Event | None = None

    # ---- the ground station's side (its own thread)
    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/#token={self.token}"

    def start(self) -> None:
        """Bind and serve; raises WebError (port taken, address not ours) before returning."""
        try:
            family = socket.AF_INET6 if ":" in self.host else socket.AF_INET
            sock = socket.socket(family, socket.SOCK_STREAM)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.bind((self.host, self.port))
            sock.listen(64)
        except OSError as exc:
            raise WebError(f"cannot serve the map on {self.host}:{self.port}: {exc.strerror or exc}") from None
        self.port = sock.getsockname()[1]  # the kernel's choice when asked for port 0
        ready: queue.Queue[BaseException | None] = queue.Queue()
        self._thread = threading.Thread(target=self._serve, args=(sock, ready), name="swarm-gcs-web", daemon=True)
        self._thread.start()
        try:
            err = ready.get(timeout=30)
        except queue.Empty:
            err = TimeoutError("its server did not start within 30 s")
        if err is not None:
            raise WebError(f"cannot serve the map on {self.host}:{self.port}: {err}")

    def clients(self) -> int:
        return len(self._clients)

    @property
    def serving(self) -> bool:
        return self._loop is not None and self._thread is not None and self._thread.is_alive()

    def publish(self, text: str) -> None:
        """The newest map state, to every browser (one that is behind skips to it)."""
        self._call(self._fan_out, text)

    def send_to(self, cid: int, text: str, replaces_state: bool = False) -> None:
        """A message to one browser, after what it was sent before (a browser that lets MAX_DIRECT pile
        up unread is disconnected; it gets the whole picture again when it reconnects). With
        `replaces_state` (a whole picture), a map state published before it is not sent after it."""
        self._call(self._queue_direct, cid, text, replaces_state)

    def _call(self, fn: Any, *args: Any) -> None:
        if self.serving:
            assert self._loop is not None
            try:
                self._loop.call_soon_threadsafe(fn, *args)
            except RuntimeError:  # its loop closed under us: the map is gone, the ground station goes on
                pass

    def close(self) -> None:
        if self._loop is not None and self._stopped is not None:
            self._loop.call_soon_threadsafe(self._stopped.set)
        if self._thread is not None:
            self._thread.join(timeout=10)

    # ---- the server's loop
    def _fan_out(self, text: str) -> None:
        for c in self._clients.values():
            c.latest = text
            c.wake.set()

    def _queue_direct(self, cid: int, text: str, replaces_state: bool = False) -> None:
        c = self._clients.get(cid)
        if c is None:
            return
        if replaces_state:
            c.latest = None
        if len(c.direct) >= MAX_DIRECT:
            log.warning("browser %d: %d messages unread, disconnected", cid, len(c.direct))
            asyncio.ensure_future(c.ws.close())
            return
        c.direct.append(text)
        c.wake.set()

    def _serve(self, sock: socket.socket, ready: queue.Queue[BaseException | None]) -> None:
        loop = asyncio.new_event_loop()
        asyncio.set_event_loop(loop)
        try:
            loop.run_until_complete(self._main(sock, ready))
        except BaseException as exc:  # never silently: the caller is waiting for `ready`
            ready.put(exc)
        finally:
            loop.close()

    async def _main(self, sock: socket.socket, ready: queue.Queue[BaseException | None]) -> None:
        app = web.Application()
        app.router.add_get("/", self._page)
        app.router.add_get("/static/{name}", self._asset)
        app.router.add_get("/ws", self._socket)
        app.router.add_get("/check", self._check)
        self._runner = web.AppRunner(app, access_log=None, handle_signals=False)
        await self._runner.setup()
        await web.SockSite(self._runner, sock).start()
        self._stopped = asyncio.Event()
        self._loop = asyncio.get_running_loop()
        ready.put(None)
        await self._stopped.wait()
        for c in list(self._clients.values()):
            await c.ws.close()
        await self._runner.cleanup()

    async def _page(self, request: web.Request) -> web.StreamResponse:
        return self._file("index.html")

    async def _asset(self, request: web.Request) -> web.StreamResponse:
        name = request.match_info["name"]
        if name not in STATIC_FILES or name == "index.html":
            raise web.HTTPNotFound()
        return self._file(name)

    @staticmethod
    def _file(name: str) -> web.Response:
        body = resources.files("gcs").joinpath("static", name).read_bytes()
        return web.Response(body=body, content_type=STATIC_FILES[name], headers={"Cache-Control": "no-cache"})

    def _allowed(self, request: web.Request) -> str | None:
        """Why this websocket is refused, or None."""
        if not hmac.compare_digest(request.query.get("token", "").encode(), self.token.encode()):
            return "missing or wrong token"
        origin = request.headers.get("Origin")
        if origin is not None and urlsplit(origin).netloc != request.host:
            return f"cross-site origin {origin}"
        return None

    async def _check(self, request: web.Request) -> web.StreamResponse:
        """Whether a token is this server's: the page asks after a websocket closes, because browsers
        do not tell a page why its websocket handshake failed."""
        why = self._allowed(request)
        return web.Response(status=403 if why else 204)

    async def _socket(self, request: web.Request) -> web.StreamResponse:
        why = self._allowed(request)
        if why is not None:
            self.refused += 1
            log.warning("refused a websocket from %s: %s", request.remote, why)
            raise web.HTTPForbidden(text=f"swarm-gcs: {why}\n")
        ws = web.WebSocketResponse(heartbeat=WS_HEARTBEAT_S, max_msg_size=MAX_MESSAGE_BYTES)
        await ws.prepare(request)
        c = _Client(self._next_id, ws)
        self._next_id += 1
        self._clients[c.cid] = c
        self.inbox.put(Event("open", c.cid))
        sender = asyncio.create_task(self._sender(c))
        try:
            async for msg in ws:
                if msg.type == WSMsgType.TEXT:
                    self._received(c.cid, msg.data)
                elif msg.type in (WSMsgType.BINARY, WSMsgType.ERROR):
                    self._bad(c.cid, "not a text message" if msg.type == WSMsgType.BINARY else str(ws.exception()))
        finally:
            sender.cancel()
            self._clients.pop(c.cid, None)
            self.inbox.put(Event("close", c.cid))
        return ws

    def _received(self, cid: int, data: str) -> None:
        try:
            obj = json.loads(data)
        except (ValueError, RecursionError):  # RecursionError: nested deeper than the parser goes
            self._bad(cid, "not JSON")
            return
        if not isinstance(obj, dict) or not isinstance(obj.get("type"), str):
            self._bad(cid, "not a JSON object with a type")
            return
        self.inbox.put(Event("message", cid, obj))

    def _bad(self, cid: int, why: str) -> None:
        self.bad_messages += 1
        log.warning("browser %d: dropped a bad message (%s)", cid, why)
        self.inbox.put(Event("bad", cid, why))

    async def _sender(self, c: _Client) -> None:
        try:
            while not c.ws.closed:
                await c.wake.wait()
                c.wake.clear()
                while c.direct:
                    await c.ws.send_str(c.direct.popleft())
                if c.latest is not None:
                    text, c.latest = c.latest, None
                    await c.ws.send_str(text)
        except (ConnectionError, RuntimeError):  # the browser went away mid-send: its handler cleans up
            pass
