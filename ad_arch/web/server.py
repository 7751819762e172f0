"""The web view's HTTP and WebSocket server (aiohttp): :class:`WebServer`, :func:`serve`.

    GET  /            the page (``static/index.html``, ``app.js``, ``style.css``, shipped in the package)
    GET  /ws          the live feed: JSON text messages per view, the camera as binary JPEG messages;
                      the page sends its actions on the same socket (see :mod:`ad_arch.web.actions`)
    POST /api/action  one action as a JSON body (the same requests), answered with its result
    GET  /api/state   every view once, as JSON (for scripts and the benchmark; the page never polls it)
    GET  /healthz     200 once the server runs (compose's healthcheck)

Each browser has its own :class:`ClientFeed`: one slot per view holding only the latest value
not yet sent. The server writes a slot and moves on; a browser that reads slowly gets the newest
value when it is ready and misses the ones in between, so it never slows the server or the others.
The camera is decoded, downscaled and JPEG-encoded once per frame for every browser, at most
``camera_fps`` times a second, and only while a browser is connected.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import socket
import struct
from importlib import resources
from typing import Any

from ..errors import WebRequestError
from ..extras import require
from .actions import ActionResult, Actions, parse_action
from .observer import SystemObserver

log = logging.getLogger("ad.web")

web = require("aiohttp.web", "`ad web`")
cv2 = require("cv2", "`ad web` (its camera view)")

CAMERA_MAGIC = b"ADJ1"  # a camera message: magic, u32 header length, JSON header, JPEG bytes
VIEW_PERIODS_S = {"skills": 0.2, "actuators": 0.2, "robot": 0.1, "learning": 1.0}
VIEW_TICK_S = 0.05
SEND_BUFFER_BYTES = 64 * 1024
STATIC_FILES = {"index.html": "text/html", "app.js": "text/javascript", "style.css": "text/css"}


def _static(name: str) -> bytes:
    return resources.files("ad_arch.web").joinpath("static", name).read_bytes()


class ClientFeed:
    """One browser: the latest unsent message of each view, and the task that sends them."""

    def __init__(self, ws: Any, name: str) -> None:
        self.ws = ws
        self.name = name
        self.slots: dict[str, str | bytes] = {}
        self.wake = asyncio.Event()
        self.log_seq = 0
        self.sent: dict[str, int] = {}
        self.dropped: dict[str, int] = {}
        self.task: asyncio.Task[None] | None = None

    def offer(self, view: str, message: str | bytes) -> None:
        if view in self.slots:
            self.dropped[view] = self.dropped.get(view, 0) + 1
        self.slots[view] = message
        self.wake.set()

    async def run(self) -> None:
        while not self.ws.closed:
            await self.wake.wait()
            self.wake.clear()
            while self.slots:
                view = next(iter(self.slots))
                message = self.slots.pop(view)
                if isinstance(message, bytes):
                    await self.ws.send_bytes(message)
                else:
                    await self.ws.send_str(message)
                self.sent[view] = self.sent.get(view, 0) + 1


def encode_camera(observer: SystemObserver, width: int, quality: int) -> bytes | None:
    """The latest frame, downscaled to ``width`` px, object_center's detection drawn, as a camera message."""
    version, image, center = observer.camera()
    if image is None:
        return None
    pixels = image.to_array()
    if pixels.ndim == 3 and image.encoding.value == "rgb8":
        pixels = cv2.cvtColor(pixels, cv2.COLOR_RGB2BGR)
    scale = min(1.0, width / image.width)
    if scale < 1.0:
        pixels = cv2.resize(pixels, (round(image.width * scale), round(image.height * scale)),
                            interpolation=cv2.INTER_AREA)
    elif pixels.ndim == 3:
        pixels = pixels.copy()
    header: dict[str, Any] = {"frame": image.frame, "stamp": image.stamp, "version": version,
                              "width": pixels.shape[1], "height": pixels.shape[0], "source_width": image.width}
    # object_center reports in pixels of the frame it processed, from its centre (schemas.vision).
    if center is not None and center.found and center.x is not None and center.y is not None:
        factor = pixels.shape[1] / center.image_width
        cx = (center.x + center.image_width / 2.0) * factor
        cy = (center.y + center.image_height / 2.0) * factor
        radius = (center.radius or 1.0) * factor
        cv2.circle(pixels, (round(cx), round(cy)), max(1, round(radius)), (0, 255, 0), 2)
        cv2.drawMarker(pixels, (round(cx), round(cy)), (0, 255, 0), cv2.MARKER_CROSS, 10, 2)
        header["center"] = {"frame": center.frame, "x": center.x, "y": center.y, "radius": center.radius,
                            "colour": center.colour.value}
    elif center is not None:
        header["center"] = {"frame": center.frame, "found": False}
    ok, jpeg = cv2.imencode(".jpg", pixels, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        return None
    encoded = json.dumps(header).encode()
    jpeg_bytes: bytes = jpeg.tobytes()
    return CAMERA_MAGIC + struct.pack(">I", len(encoded)) + encoded + jpeg_bytes


class WebServer:
    """The aiohttp application over one observer and its actions."""

    def __init__(self, observer: SystemObserver, actions: Actions, *, camera_fps: float = 30.0,
                 camera_width: int = 320, jpeg_quality: int = 75) -> None:
        self.observer = observer
        self.actions = actions
        self.camera_period = 1.0 / camera_fps
        self.camera_width = camera_width
        self.jpeg_quality = jpeg_quality
        self.feeds: set[ClientFeed] = set()
        self.camera_encoded = 0
        self._counter = 0
        self.app = web.Application()
        self.app.add_routes([web.get("/", self._index), web.get("/static/{name}", self._file),
                             web.get("/ws", self._ws), web.post("/api/action", self._post_action),
                             web.get("/api/state", self._state), web.get("/healthz", self._health)])
        self.app.on_startup.append(self._start_broadcast)
        self.app.on_shutdown.append(self._close_feeds)
        self._tasks: list[asyncio.Task[None]] = []
        self._camera_frame = asyncio.Event()
        self._browsers = 0

    # ------------------------------------------------------------------ HTTP
    async def _index(self, request: Any) -> Any:
        return web.Response(body=_static("index.html"), content_type="text/html")

    async def _file(self, request: Any) -> Any:
        name = request.match_info["name"]
        if name not in STATIC_FILES:
            raise web.HTTPNotFound(text=f"no file {name!r}; the page's files are {', '.join(STATIC_FILES)}")
        return web.Response(body=_static(name), content_type=STATIC_FILES[name])

    async def _health(self, request: Any) -> Any:
        return web.json_response({"ok": True, "browsers": len(self.feeds)})

    async def _state(self, request: Any) -> Any:
        views = await asyncio.to_thread(self._views, tuple(VIEW_PERIODS_S))
        return web.json_response({"views": views, "camera_encoded": self.camera_encoded,
                                  "browsers": [{"name": f.name, "sent": f.sent, "dropped": f.dropped}
                                               for f in self.feeds]})

    async def _post_action(self, request: Any) -> Any:
        result = await self._answer(await request.read())
        return web.json_response(result.model_dump(mode="json"),
                                 status=400 if result.op == "invalid" else 200)

    async def _answer(self, text: str | bytes) -> ActionResult:
        try:
            action = parse_action(text)
        except WebRequestError as exc:
            return ActionResult(op="invalid", ok=False, error=str(exc))
        result = await asyncio.to_thread(self.actions.run, action)
        if action.op != "schema":
            self.observer.log("web", "action", action.op,
                              f"{action.model_dump_json(exclude={'id'})} -> "
                              f"{'ok' if result.ok else 'refused: ' + result.error}")
        return result

    # ------------------------------------------------------------------ WebSocket
    async def _ws(self, request: Any) -> Any:
        ws = web.WebSocketResponse(heartbeat=20.0, max_msg_size=1 << 20)
        sock = request.transport.get_extra_info("socket") if request.transport is not None else None
        if sock is not None:
            # A small kernel buffer: a browser that reads slowly holds a few frames there, not
            # seconds of them, and its slot then skips to the newest (skip, don't queue).
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SEND_BUFFER_BYTES)
        await ws.prepare(request)
        self._browsers += 1
        feed = ClientFeed(ws, f"browser-{self._browsers}")
        feed.task = asyncio.create_task(feed.run())
        self.feeds.add(feed)
        feed.offer("hello", json.dumps({"type": "hello", "robot": self.observer.keys.robot, "name": feed.name}))
        await self._send_views(feed)
        try:
            async for message in ws:
                if message.type == web.WSMsgType.TEXT:
                    result = await self._answer(message.data)
                elif message.type == web.WSMsgType.BINARY:
                    result = ActionResult(op="invalid", ok=False,
                                          error="binary messages are not actions; send a JSON text message")
                else:
                    continue
                self._counter += 1  # a result has a slot of its own: it is never replaced by a later one
                feed.offer(f"result-{self._counter}", result.model_dump_json() if result.op != "invalid" else
                           json.dumps({"type": "error", "error": result.error}))
        finally:
            self.feeds.discard(feed)
            feed.task.cancel()
            with contextlib.suppress(asyncio.CancelledError, ConnectionError):
                await feed.task
        return ws

    async def _send_views(self, feed: ClientFeed) -> None:
        views = await asyncio.to_thread(self._views, tuple(VIEW_PERIODS_S))
        for name, value in views.items():
            feed.offer(name, json.dumps({"type": name, **value}))

    def _views(self, names: tuple[str, ...]) -> dict[str, dict[str, Any]]:
        builders = {"skills": self.observer.skills_view, "actuators": self.observer.actuators_view,
                    "robot": self.observer.robot_view, "learning": self.observer.learning_view}
        return {name: builders[name]() for name in names}

    # ------------------------------------------------------------------ broadcast
    async def _start_broadcast(self, app: Any) -> None:
        loop = asyncio.get_running_loop()
        self._camera_frame = asyncio.Event()

        def wake() -> None:
            loop.call_soon_threadsafe(self._camera_frame.set)
        self.observer.on_camera = wake
        self._tasks = [asyncio.create_task(self._camera_loop()), asyncio.create_task(self._views_loop())]

    async def _close_feeds(self, app: Any) -> None:
        self.observer.on_camera = None
        for task in self._tasks:
            task.cancel()
        for feed in list(self.feeds):
            await feed.ws.close()

    async def _camera_loop(self) -> None:
        """A frame for every browser as each one arrives, at most ``camera_fps`` a second."""
        loop = asyncio.get_running_loop()
        sent_at = -1e9
        while True:
            await self._camera_frame.wait()
            wait = sent_at + self.camera_period - loop.time()
            if wait > 0:
                await asyncio.sleep(wait)  # the frames arriving meanwhile collapse into the latest
            self._camera_frame.clear()
            if not self.feeds:
                continue
            # On average one frame per period; a frame that came early after a late one may go at once.
            sent_at = max(sent_at + self.camera_period, loop.time() - self.camera_period)
            try:
                frame = await asyncio.to_thread(encode_camera, self.observer, self.camera_width, self.jpeg_quality)
            except Exception:  # a frame that cannot be drawn must not end the camera view
                log.exception("encoding a camera frame for the web view failed")
                continue
            if frame is not None:
                self.camera_encoded += 1
                for feed in self.feeds:
                    feed.offer("camera", frame)

    async def _views_loop(self) -> None:
        due = dict.fromkeys(VIEW_PERIODS_S, 0.0)
        log_version = -1
        loop = asyncio.get_running_loop()
        while True:
            await asyncio.sleep(VIEW_TICK_S)
            if not self.feeds:
                continue
            now = loop.time()
            try:
                names = tuple(name for name, at in due.items() if now >= at)
                if names:
                    for name in names:
                        due[name] = now + VIEW_PERIODS_S[name]
                    views = await asyncio.to_thread(self._views, names)
                    for name, value in views.items():
                        text = json.dumps({"type": name, **value})
                        for feed in self.feeds:
                            feed.offer(name, text)
                if self.observer.version("log") != log_version:
                    log_version = self.observer.version("log")
                    for feed in self.feeds:
                        lines = self.observer.log_since(feed.log_seq)
                        if lines:
                            feed.log_seq = lines[-1]["seq"]
                            feed.offer("log", json.dumps({"type": "log", "lines": lines}))
            except Exception:  # one bad view must not stop the feed of every other one
                log.exception("building the web view's messages failed")


async def serve(server: WebServer, host: str, port: int, *, started: asyncio.Event | None = None) -> None:
    """Run ``server`` on ``host:port`` until cancelled; prints the URL once it listens."""
    runner = web.AppRunner(server.app, access_log=None)
    await runner.setup()
    site = web.TCPSite(runner, host, port)
    await site.start()
    bound = runner.addresses[0]
    print(f"ad web: serving robot {server.observer.keys.robot!r} on http://{bound[0]}:{bound[1]}/", flush=True)
    if started is not None:
        started.set()
    try:
        await asyncio.Event().wait()
    finally:
        await runner.cleanup()
