"""`ad web` without a browser: its request checks, the per-browser latest-value slots, and the server
as a process over a ticker, spoken to with WebSocket and HTTP clients (several at once)."""

from __future__ import annotations

import asyncio
import json
import signal
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import aiohttp
import pytest

from ad_arch.errors import ConfigError, WebRequestError
from ad_arch.testing import ComposeSystem, System, ad_command, free_port
from ad_arch.web.actions import ActivateRequest, SimRequest, parse_action
from ad_arch.web.cli import parse_listen
from ad_arch.web.server import ClientFeed
from schemas.control import SkillState


@pytest.mark.parametrize(("text", "says"), [
    ("{not json", "not JSON"),
    (b"\xff\xfe", "not JSON"),
    ("[1, 2]", "JSON object"),
    ('{"op": "explode"}', "'op' is one of"),
    ('{"op": "activate"}', "skill"),
    ('{"op": "activate", "skill": "ticker", "params": 3}', "params"),
    ('{"op": "sim", "service": "teleport"}', "service"),
    ('{"op": "deactivate", "skill": "ticker", "extra": true}', "extra"),
])
def test_a_malformed_request_is_refused_saying_what_is_wrong(text: str | bytes, says: str) -> None:
    with pytest.raises(WebRequestError, match=says):
        parse_action(text)


def test_valid_requests_parse_to_their_types() -> None:
    assert parse_action('{"op": "activate", "skill": "ticker", "params": {"limit": 3}, "id": 7}') == \
        ActivateRequest(op="activate", skill="ticker", params={"limit": 3}, id=7)
    assert parse_action('{"op": "sim", "service": "pause"}') == SimRequest(op="sim", service="pause")


@pytest.mark.parametrize("bad", ["8080", "host:", ":80", "host:http", "host:70000"])
def test_listen_must_be_host_and_port(bad: str) -> None:
    with pytest.raises(ConfigError, match="HOST:PORT"):
        parse_listen(bad)
    assert parse_listen("127.0.0.1:0") == ("127.0.0.1", 0) and parse_listen("[::1]:8080") == ("::1", 8080)


class _SlowSocket:
    """Stands in for a browser's socket that takes ``delay`` per message (pure logic of the slots)."""

    closed = False

    def __init__(self, delay: float, last: bytes) -> None:
        self.delay = delay
        self.received: list[str | bytes] = []
        self.last = last
        self.got_last = asyncio.Event()

    async def send_str(self, text: str) -> None:
        await asyncio.sleep(self.delay)  # readiness-ok: the browser's slowness being simulated
        self.received.append(text)
        if text == self.last:
            self.got_last.set()

    async def send_bytes(self, data: bytes) -> None:
        await self.send_str(data)  # type: ignore[arg-type]


def test_a_slow_browser_gets_the_latest_value_and_never_holds_up_the_writer() -> None:
    async def scenario() -> tuple[_SlowSocket, ClientFeed, float]:
        socket = _SlowSocket(delay=0.05, last=b"frame 199")
        feed = ClientFeed(socket, "slow")
        task = asyncio.create_task(feed.run())
        loop = asyncio.get_running_loop()
        started = loop.time()
        for i in range(200):  # the server offers 200 frames, far faster than this browser reads
            feed.offer("camera", f"frame {i}".encode())
            await asyncio.sleep(0)  # readiness-ok: yields to the feed's task, no time passes
        offering = loop.time() - started
        await asyncio.wait_for(socket.got_last.wait(), 5.0)  # until the newest frame has gone out
        task.cancel()
        return socket, feed, offering

    socket, feed, offering = asyncio.run(scenario())
    assert offering < 0.5  # offering never waited on the browser
    assert socket.received[-1] == b"frame 199"  # the newest frame arrived
    assert len(socket.received) < 20 and feed.dropped["camera"] == 200 - len(socket.received)


@pytest.fixture(scope="module")
def web(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[System, str]]:
    with System(log_dir=tmp_path_factory.mktemp("web-logs")) as system:
        system.start_skill("ticker")
        system.start_skill("sequencer")
        port = free_port()
        process = system.start("web", ad_command("web", "--listen", f"127.0.0.1:{port}"))
        url = f"http://127.0.0.1:{port}"

        async def healthy() -> None:
            async with aiohttp.ClientSession() as http:
                for _ in range(300):
                    try:
                        async with http.get(f"{url}/healthz") as reply:
                            if reply.status == 200:
                                return
                    except aiohttp.ClientError:
                        pass
                    assert process.poll() is None, process.log_tail()
                    await asyncio.sleep(0.05)  # readiness-ok: a port starting to serve sends no signal
                raise AssertionError(f"ad web did not serve:\n{process.log_tail()}")
        asyncio.run(healthy())
        yield system, url


async def _until(ws: aiohttp.ClientWebSocketResponse, kind: str, check: Any = None, timeout: float = 10.0) -> Any:
    async def read() -> Any:
        while True:
            message = await ws.receive()
            if message.type != aiohttp.WSMsgType.TEXT:
                continue
            data = json.loads(message.data)
            if data.get("type") == kind and (check is None or check(data)):
                return data
    return await asyncio.wait_for(read(), timeout)


def test_the_feed_lists_the_skill_and_actions_go_through_with_field_errors(web: tuple[System, str]) -> None:
    system, url = web

    async def session() -> None:
        async with aiohttp.ClientSession() as http, http.ws_connect(f"{url}/ws") as ws:
            skills = await _until(ws, "skills",
                                  lambda d: any(s["name"] == "ticker" and s["state"] for s in d["skills"]))
            ticker = next(s for s in skills["skills"] if s["name"] == "ticker")
            assert ticker["state"] == "idle" and ticker["liveness"] == "alive" and ticker["level"] == "automatic"

            await ws.send_str(json.dumps({"op": "schema", "skill": "ticker", "id": 1}))
            schema = await _until(ws, "result", lambda d: d["id"] == 1)
            assert set(schema["value"]["schema"]["properties"]) >= {"increment", "limit"}

            await ws.send_str(json.dumps({"op": "activate", "skill": "ticker", "params": {"increment": 0}, "id": 2}))
            refused = await _until(ws, "result", lambda d: d["id"] == 2)
            assert not refused["ok"] and "greater than or equal to 1" in refused["field_errors"]["increment"]
            assert system.client.status("ticker").state is SkillState.IDLE

            await ws.send_str("{garbage")
            error = await _until(ws, "error")
            assert "not JSON" in error["error"]

            await ws.send_str(json.dumps({"op": "sim", "service": "pause", "id": 3}))
            no_sim = await _until(ws, "result", lambda d: d["id"] == 3)
            assert not no_sim["ok"] and "simulator" in no_sim["error"]

            await ws.send_str(json.dumps({"op": "activate", "skill": "ticker", "params": {"limit": 3}, "id": 4}))
            assert (await _until(ws, "result", lambda d: d["id"] == 4))["ok"]
            await _until(ws, "log", lambda d: any(ln["source"] == "ticker" and ln["state"] == "succeeded"
                                                  for ln in d["lines"]))
    asyncio.run(session())


def test_many_browsers_at_once_each_get_the_views(web: tuple[System, str]) -> None:
    _, url = web

    async def browsers() -> None:
        async with aiohttp.ClientSession() as http:
            sockets = [await http.ws_connect(f"{url}/ws") for _ in range(6)]
            try:
                views = await asyncio.gather(*(_until(ws, "skills") for ws in sockets))
                assert all(any(s["name"] == "ticker" for s in v["skills"]) for v in views)
                async with http.get(f"{url}/api/state") as reply:
                    state = await reply.json()
                assert len(state["browsers"]) == 6
            finally:
                for ws in sockets:
                    await ws.close()
    asyncio.run(browsers())


def test_a_malformed_form_post_gets_400_and_the_server_keeps_serving(web: tuple[System, str]) -> None:
    _, url = web
    for body in (b"", b"{\"op\": \"activate\", \"skill\": 5}", b"\x00\x01"):
        request = urllib.request.Request(f"{url}/api/action", data=body, method="POST")
        with pytest.raises(urllib.error.HTTPError) as refused:
            urllib.request.urlopen(request, timeout=5)
        assert refused.value.code == 400 and json.loads(refused.value.read())["error"]
    with urllib.request.urlopen(f"{url}/healthz", timeout=5) as reply:
        assert json.loads(reply.read())["ok"] is True
    with urllib.request.urlopen(f"{url}/", timeout=5) as reply:
        assert b"app.js" in reply.read()


def test_the_compose_web_service_comes_up_healthy_and_serves_the_page(tmp_path: Path) -> None:
    listen = f"127.0.0.1:{free_port()}"
    compose = Path(__file__).resolve().parents[1] / "compose.yaml"
    with ComposeSystem(compose, ["web"], state_dir=tmp_path / "state", env={"AD_WEB_LISTEN": listen},
                       up_timeout=60) as system:  # `ad up` returns once the healthcheck passes
        assert system.service("web").status == "healthy"
        with urllib.request.urlopen(f"http://{listen}/", timeout=5) as reply:
            assert b"app.js" in reply.read()


def test_the_tree_shows_a_sequencers_child_and_current_step(web: tuple[System, str]) -> None:
    _, url = web
    steps = [{"name": "count", "skills": [{"skill": "ticker", "params": {"limit": 100}}], "on_success": "succeed"}]

    def shown(view: dict[str, Any]) -> bool:
        sequencer = next((s for s in view["skills"] if s["name"] == "sequencer"), {})
        return sequencer.get("step") == "count" and {"from": "sequencer", "to": "ticker"} in view["edges"]

    async def session() -> None:
        async with aiohttp.ClientSession() as http, http.ws_connect(f"{url}/ws") as ws:
            await ws.send_str(json.dumps({"op": "activate", "skill": "sequencer", "params": {"steps": steps}, "id": 1}))
            assert (await _until(ws, "result", lambda d: d["id"] == 1))["ok"]
            await _until(ws, "skills", shown)
            await ws.send_str(json.dumps({"op": "deactivate", "skill": "sequencer", "id": 2}))
            assert (await _until(ws, "result", lambda d: d["id"] == 2))["ok"]
    asyncio.run(session())


def test_a_stopped_skill_is_marked_not_responding_or_dead_then_alive_again(web: tuple[System, str]) -> None:
    """SIGSTOP: the skill stops answering its status (not responding), and once its session's lease
    runs out its liveliness token goes too (dead); after SIGCONT it is back."""
    system, url = web

    def liveness(*names: str) -> Any:
        return lambda view: next((s["liveness"] for s in view["skills"] if s["name"] == "ticker"), None) in names

    async def session() -> None:
        async with aiohttp.ClientSession() as http, http.ws_connect(f"{url}/ws") as ws:
            await _until(ws, "skills", liveness("alive"))
            system.processes["ticker"].signal(signal.SIGSTOP)
            try:
                hung = await _until(ws, "skills", liveness("not_responding", "dead"), timeout=3)
                assert liveness("not_responding", "dead")(hung)
            finally:
                system.processes["ticker"].signal(signal.SIGCONT)
            back = await _until(ws, "skills", liveness("alive"), timeout=10)
            assert liveness("alive")(back)
    asyncio.run(session())


def test_under_the_secure_profile_the_view_runs_with_the_user_roles_config(tmp_path: Path) -> None:
    pytest.importorskip("cryptography")
    from ad_arch.security.profile import USER
    from ad_arch.security.testing import secure_system

    with secure_system(tmp_path) as system:
        system.start_skill("ticker")
        port = free_port()
        system.start("web", ad_command("web", "--listen", f"127.0.0.1:{port}"), role=USER)
        url = f"http://127.0.0.1:{port}"

        async def session() -> None:
            async with aiohttp.ClientSession() as http:
                for _ in range(300):
                    try:
                        ws = await http.ws_connect(f"{url}/ws")
                        break
                    except aiohttp.ClientError:
                        await asyncio.sleep(0.05)  # readiness-ok: a port starting to serve sends no signal
                else:
                    raise AssertionError(system.processes["web"].log_tail())
                async with ws:
                    await _until(ws, "skills", lambda d: any(s["name"] == "ticker" and s["state"] == "idle"
                                                             for s in d["skills"]))
                    await ws.send_str(json.dumps({"op": "activate", "skill": "ticker", "params": {"limit": 2},
                                                  "id": 1}))
                    assert (await _until(ws, "result", lambda d: d["id"] == 1))["ok"]
                    await _until(ws, "log", lambda d: any(ln["source"] == "ticker" and ln["state"] == "succeeded"
                                                          for ln in d["lines"]))
        asyncio.run(session())
