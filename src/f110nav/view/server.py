"""The view's web server: aiohttp on 127.0.0.1, the page, its static files and one websocket.

Sources publish items from any thread into a `Hub`; the server's own thread runs an asyncio
loop that sends each new batch to every connected page (a page that connects late first gets
the whole history, so a drive that ended stays on screen). A page that cannot keep up (its
queue of unsent batches fills) is disconnected rather than slowing the others or the source.
Requests whose Host header is not this server's loopback name are refused (a web page elsewhere
cannot read the drive through DNS rebinding), and so are websockets opened by a page of another
origin (browsers let any site connect to 127.0.0.1).
"""

from __future__ import annotations

import asyncio
import json
import math
import threading
from collections.abc import Mapping, Sequence
from importlib import resources
from typing import Any
from urllib.parse import urlsplit

from aiohttp import WSMsgType, web

from f110nav.view.timeline import MAX_GOALS, Item

LOOPBACK = ("127.0.0.1", "localhost", "::1")
#: Batches a page may have unsent before it is dropped.
_CLIENT_QUEUE = 256
#: After the first new item, wait this long [s] for the rest of its tick before sending.
_GATHER_S = 0.002


def _clean(value: Any) -> Any:
    """NaN and infinities as null (JSON has neither)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    return value


def dumps(message: Mapping[str, Any]) -> str:
    try:
        return json.dumps(message, allow_nan=False, separators=(",", ":"))
    except ValueError:
        return json.dumps(_clean(message), allow_nan=False, separators=(",", ":"))


class Hub:
    """The history and the connected pages; `publish` is safe from any thread."""

    def __init__(self, hello: Mapping[str, Any]) -> None:
        self.hello = dict(hello)
        self.history: list[Item] = []
        self._pending: list[Item] = []
        self._lock = threading.Lock()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._wake: asyncio.Event | None = None
        self._clients: set[asyncio.Queue[str | None]] = set()
        self.connected = threading.Event()  # a page has connected (at least once)

    def publish(self, items: Sequence[Item]) -> None:
        if not items:
            return
        with self._lock:
            self._pending.extend(items)
            loop, wake = self._loop, self._wake
        if loop is not None and wake is not None:
            loop.call_soon_threadsafe(wake.set)

    def _take(self) -> list[Item]:
        with self._lock:
            items, self._pending = self._pending, []
        return items

    def _remember(self, items: list[Item]) -> None:
        self.history.extend(items)
        newest = max((item["g"] for item in items if item["k"] == "goal"), default=-1)
        if newest >= MAX_GOALS:  # forget the oldest goals whole
            keep = newest - MAX_GOALS + 1
            self.history = [item for item in self.history if item.get("g", keep) < 0 or item.get("g", keep) >= keep]

    async def run(self) -> None:
        """Send new items to every page as they arrive (runs on the server's loop)."""
        self._loop, self._wake = asyncio.get_running_loop(), asyncio.Event()
        self._wake.set()  # whatever was published before the loop ran
        while True:
            await self._wake.wait()
            await asyncio.sleep(_GATHER_S)
            self._wake.clear()
            self._flush()

    def _flush(self) -> None:
        """Pending items into the history and to every page (on the loop thread)."""
        items = self._take()
        if not items:
            return
        self._remember(items)
        text = dumps({"type": "items", "items": items})
        for queue in list(self._clients):
            if queue.qsize() >= _CLIENT_QUEUE:
                self._clients.discard(queue)
                queue.put_nowait(None)  # too slow: close it
            else:
                queue.put_nowait(text)

    def attach(self) -> tuple[asyncio.Queue[str | None], list[str]]:
        """A new page: its queue, and what to send first (hello, the history so far)."""
        self._flush()  # on the loop thread: nothing is sent twice or lost
        queue: asyncio.Queue[str | None] = asyncio.Queue()
        self._clients.add(queue)
        self.connected.set()
        return queue, [dumps({"type": "hello", **self.hello}), dumps({"type": "items", "items": self.history})]

    def detach(self, queue: asyncio.Queue[str | None]) -> None:
        self._clients.discard(queue)


def _static() -> Any:
    return resources.files("f110nav.view") / "static"


def make_app(hub: Hub, *, host: str) -> web.Application:
    static = _static()

    @web.middleware
    async def loopback_host_only(request: web.Request, handler: Any) -> web.StreamResponse:
        name = (request.host or "").rsplit(":", 1)[0].strip("[]")
        if host in LOOPBACK and name not in LOOPBACK:
            raise web.HTTPForbidden(text="f110nav view: only http://127.0.0.1 may load this page\n")
        response: web.StreamResponse = await handler(request)
        return response

    async def index(request: web.Request) -> web.Response:
        return web.Response(text=(static / "index.html").read_text(encoding="utf-8"), content_type="text/html")

    async def asset(request: web.Request) -> web.Response:
        path = request.match_info["path"]
        if ".." in path.split("/"):
            raise web.HTTPNotFound()
        target = static.joinpath(*path.split("/"))
        if not target.is_file():
            raise web.HTTPNotFound()
        kinds = {".js": "text/javascript", ".css": "text/css", ".txt": "text/plain"}
        suffix = "." + path.rsplit(".", 1)[-1] if "." in path else ""
        return web.Response(body=target.read_bytes(), content_type=kinds.get(suffix, "application/octet-stream"))

    async def no_icon(request: web.Request) -> web.Response:
        return web.Response(status=204)

    async def history(request: web.Request) -> web.Response:
        """Everything shown so far as JSON (for scripts and tests that read the view without a page)."""
        return web.Response(text=dumps({**hub.hello, "items": hub.history}), content_type="application/json")

    async def socket(request: web.Request) -> web.WebSocketResponse:
        origin = urlsplit(request.headers.get("Origin", "")).hostname
        if host in LOOPBACK and origin is not None and origin not in LOOPBACK:
            # Browsers let any web site open a websocket to 127.0.0.1: only our own page may.
            raise web.HTTPForbidden(text="f110nav view: websocket from another origin\n")
        ws = web.WebSocketResponse(heartbeat=20.0)
        await ws.prepare(request)
        queue, first = hub.attach()

        async def drain() -> None:  # the page sends nothing we need; notice when it closes
            async for msg in ws:
                if msg.type == WSMsgType.ERROR:
                    break
            queue.put_nowait(None)

        reader = asyncio.ensure_future(drain())
        try:
            for text in first:
                await ws.send_str(text)
            while (text_or_none := await queue.get()) is not None:
                await ws.send_str(text_or_none)
        except (ConnectionResetError, RuntimeError):
            pass
        finally:
            hub.detach(queue)
            reader.cancel()
            await ws.close()
        return ws

    app = web.Application(middlewares=[loopback_host_only])
    app.router.add_get("/", index)
    app.router.add_get("/history.json", history)
    app.router.add_get("/ws", socket)
    app.router.add_get("/favicon.ico", no_icon)
    app.router.add_get("/static/{path:.+}", asset)
    return app


class ViewServer:
    """The server on its own thread; `start` returns once it listens (or raises OSError)."""

    def __init__(self, hub: Hub, *, host: str = "127.0.0.1", port: int = 0) -> None:
        self.hub = hub
        self.host = host
        self.port = port
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._stop: asyncio.Event | None = None

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        shown = "127.0.0.1" if self.host in ("0.0.0.0", "::") else host
        return f"http://{shown}:{self.port}/"

    def start(self) -> str:
        self._thread = threading.Thread(target=self._serve, name="f110nav-view", daemon=True)
        self._thread.start()
        self._ready.wait()
        if self._error is not None:
            raise self._error
        return self.url

    def stop(self) -> None:
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    def _serve(self) -> None:
        asyncio.run(self._main())

    async def _main(self) -> None:
        self._loop, self._stop = asyncio.get_running_loop(), asyncio.Event()
        runner = web.AppRunner(
            make_app(self.hub, host=self.host), access_log=None, handle_signals=False, shutdown_timeout=0.5
        )
        await runner.setup()
        try:
            site = web.TCPSite(runner, self.host, self.port)
            await site.start()
        except BaseException as error:
            self._error = error
            self._ready.set()
            await runner.cleanup()
            return
        self.port = int(runner.addresses[0][1])
        pump = asyncio.ensure_future(self.hub.run())
        self._ready.set()
        try:
            await self._stop.wait()
        finally:
            pump.cancel()
            await runner.cleanup()
