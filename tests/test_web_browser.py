"""`ad web` in a real browser: the approach system (simulator in realtime, memory, the four skills),
`ad web` as a process, and a headless Chromium on the page.

One system and one browser for the module; the checks run in order (the approach is activated
from the page's form; the simulator is paused, resumed and reset from the page; then watch is
killed during a second approach). With ``CI`` set, a browser
that cannot start is a failure, not a skip. Screenshots of the whole page during the approach are
written to ``$AD_WEB_SCREENSHOTS`` (``docs/img`` regenerates the one in docs/web.md:
``AD_WEB_SCREENSHOTS=docs/img MUJOCO_GL=egl .venv/bin/python -m pytest -q tests/test_web_browser.py``).
"""

from __future__ import annotations

import base64
import json
import math
import os
import signal
import socket
import time
import urllib.error
import urllib.request
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from ad_arch import testing
from ad_arch.errors import BrowserUnavailable
from ad_arch.testing import System, ad_command, free_port
from ad_arch.web.browser import full_page_png, start_chromium
from experiments.training.launch import start_memory, start_simulator, start_skills
from schemas.control import SkillState

SKILLS = ["object_center", "watch", "orientation", "approach"]
WAIT_S = 30.0


def wait_for(condition: Callable[[], Any], what: str, timeout: float = WAIT_S, period: float = 0.05) -> Any:
    return testing.wait_for(condition, what, timeout, period)


def wait_http(url: str, timeout: float = WAIT_S) -> None:
    def answered() -> bool:
        try:
            with urllib.request.urlopen(url, timeout=1.0) as reply:
                return bool(reply.status == 200)
        except OSError:
            return False
    wait_for(answered, url, timeout, period=0.1)


class Page:
    """The page in the browser, read through the DOM and the page's own records."""

    def __init__(self, driver: Any) -> None:
        self.driver = driver
        self.start: tuple[float, float] | None = None  # the robot's ground truth before anything moved it

    def js(self, script: str, *args: Any) -> Any:
        return self.driver.execute_script(script, *args)

    def skill_rows(self) -> dict[str, dict[str, str]]:
        rows = self.js("""return [...document.querySelectorAll('#skills tbody tr')].map(
            r => [r.dataset.skill, {state: r.dataset.state, liveness: r.dataset.liveness}]);""")
        return dict(rows)

    def states_seen(self, skill: str) -> list[str]:
        return list(self.js("return window.adStates[arguments[0]] || [];", skill))

    def frame(self) -> int:
        return int(self.js("return Number(document.getElementById('camera-frame').dataset.frame);"))

    def truth(self) -> tuple[float, float] | None:
        xy = self.js("const d = document.getElementById('truth').dataset;"
                     "return d.x ? [Number(d.x), Number(d.y)] : null;")
        return None if xy is None else (float(xy[0]), float(xy[1]))

    def choose_skill(self, skill: str) -> None:
        self.js("""const s = document.getElementById('action-skill'); s.value = arguments[0];
                   s.dispatchEvent(new Event('change'));""", skill)
        wait_for(lambda: self.js("return !!document.getElementById('param-stop_distance');"), "approach's form")

    def set_field(self, name: str, value: str) -> None:
        self.js("""const i = document.getElementById('param-' + arguments[0]); i.value = arguments[1];""", name, value)

    def click(self, element_id: str) -> None:
        self.driver.find_element("id", element_id).click()

    def field_error(self, name: str) -> str:
        return str(self.js("""const e = document.querySelector('.field-error[data-error-for="' + arguments[0] + '"]');
                              return e ? e.textContent : '';""", name))

    def result(self) -> str:
        return str(self.js("return document.getElementById('action-result').textContent;"))

    def errors(self) -> str:
        return str(self.js("return document.getElementById('errors').textContent;"))

    def log_lines(self) -> list[str]:
        return list(self.js("return [...document.querySelectorAll('#log li')].map(l => l.textContent);"))


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[System, str]]:
    root = tmp_path_factory.mktemp("web")
    with System(log_dir=root / "logs") as system:
        start_simulator(system, lockstep=False)
        start_memory(system, root / "memory")
        start_skills(system, SKILLS, sim_clock=False)
        port = free_port()
        system.start("web", ad_command("web", "--listen", f"127.0.0.1:{port}"))
        url = f"http://127.0.0.1:{port}"
        wait_http(f"{url}/healthz")
        yield system, url


@pytest.fixture(scope="module")
def page(live: tuple[System, str]) -> Iterator[Page]:
    try:
        browser = start_chromium()
    except BrowserUnavailable as exc:
        if os.environ.get("CI"):
            pytest.fail(f"CI is set but no browser starts: {exc}")
        pytest.skip(str(exc))
    driver = browser.driver
    try:
        driver.get(live[1] + "/")
        wait_for(lambda: driver.execute_script("return window.adSocket && window.adSocket.readyState === 1;"),
                 "the page's WebSocket")
        yield Page(driver)
    finally:
        browser.close()


def screenshot(page: Page, name: str) -> None:
    out = Path(os.environ.get("AD_WEB_SCREENSHOTS") or Path(os.environ.get("TMPDIR", "/tmp")) / "ad-web-shots")
    out.mkdir(parents=True, exist_ok=True)
    (out / name).write_bytes(full_page_png(page.driver))


def test_every_skill_is_listed_with_its_state(page: Page) -> None:
    rows = wait_for(lambda: (r := page.skill_rows()) and all(s in r for s in SKILLS) and r, "every skill's row")
    for skill in SKILLS:
        assert rows[skill] == {"state": "idle", "liveness": "alive"}, (skill, rows[skill])
    page.start = wait_for(page.truth, "the ground truth")


def test_the_camera_image_updates(page: Page) -> None:
    first = wait_for(lambda: page.frame() >= 0 and page.frame(), "a camera frame", timeout=10) or 0
    wait_for(lambda: page.frame() > first + 5, "the frame number to rise", timeout=10)
    assert page.js("return document.getElementById('camera').naturalWidth;") == 320


def test_an_invalid_parameter_shows_the_skills_field_error_and_activates_nothing(
        page: Page, live: tuple[System, str]) -> None:
    page.choose_skill("approach")
    page.set_field("max_speed", "5")
    page.click("activate")
    error = wait_for(lambda: page.field_error("max_speed"), "max_speed's field error", timeout=10)
    assert "less than or equal to 0.8" in error
    assert "max_speed" in page.result()
    assert page.field_error("stop_distance") == ""
    assert live[0].client.status("approach").state is SkillState.IDLE


def test_activating_approach_from_the_form_moves_the_robot_and_it_succeeds(page: Page) -> None:
    page.choose_skill("approach")  # a fresh form, with the defaults
    page.js("""const s = document.getElementById('param-network'); s.value = JSON.stringify('shipped');""")
    start = wait_for(page.truth, "the ground truth")
    page.click("activate")
    wait_for(lambda: "active" in page.states_seen("approach"), "approach active", timeout=10)
    wait_for(lambda: math.dist(page.truth() or start, start) > 0.3, "the robot to move", timeout=60)
    # The screenshot shows the approach well under way (or at its end, if it is quicker than that).
    wait_for(lambda: math.dist(page.truth() or start, start) > 0.8 or "succeeded" in page.states_seen("approach"),
             "the approach under way", timeout=60)
    screenshot(page, "web_approach.png")
    wait_for(lambda: page.states_seen("approach")[-1:] == ["succeeded"], "approach to succeed", timeout=90,
             period=0.2)
    seen = page.states_seen("approach")
    assert seen.index("active") < seen.index("succeeded"), seen
    assert math.dist(page.truth() or start, start) > 0.3
    legend = wait_for(lambda: page.js("return document.getElementById('learning-legend').textContent;"),
                      "the learning curves", timeout=5)
    assert "watch" in legend and "orientation" in legend and "network" in legend, legend


def test_bad_input_gets_an_error_in_the_page_and_changes_nothing(page: Page, live: tuple[System, str]) -> None:
    system, url = live
    before = system.client.list_skills()
    page.js("window.adSocket.send('{not json');")
    wait_for(lambda: "not JSON" in page.errors(), "the page's error for a malformed message", timeout=10)
    page.js("window.adSocket.send(JSON.stringify({op: 'activate', skill: 'approach', params: {}, extra: 1}));")
    wait_for(lambda: "extra" in page.errors(), "the page's error for an unknown field", timeout=10)
    request = urllib.request.Request(f"{url}/api/action", data=b"\xff garbage", method="POST")
    with pytest.raises(urllib.error.HTTPError) as refused:
        urllib.request.urlopen(request, timeout=5)
    assert refused.value.code == 400 and "not JSON" in json.loads(refused.value.read())["error"]
    after = system.client.list_skills()
    assert [(s.skill, s.state, s.activation_id) for s in after] == [(s.skill, s.state, s.activation_id)
                                                                    for s in before]
    frame = page.frame()
    wait_for(lambda: page.frame() > frame, "the page to keep updating", timeout=10)


def test_a_stalled_browser_is_skipped_for_and_never_slows_the_page(page: Page, live: tuple[System, str]) -> None:
    """A client that opens the feed and stops reading: once the socket's buffers are full its camera
    slot is overwritten (frames skipped for it), while the page goes on receiving frames."""
    _, url = live
    host, port = url.removeprefix("http://").split(":")
    stalled = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    stalled.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    stalled.connect((host, int(port)))
    try:
        key = base64.b64encode(os.urandom(16)).decode()
        stalled.sendall(f"GET /ws HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                        f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n".encode())
        assert b"101" in stalled.recv(64)  # switched protocols; from now on it reads nothing
        first, started = page.frame(), time.monotonic()

        def skipped() -> int:
            with urllib.request.urlopen(f"{url}/api/state", timeout=5) as reply:
                return max(b["dropped"].get("camera", 0) for b in json.loads(reply.read())["browsers"])
        wait_for(lambda: skipped() >= 10, "frames skipped for the stalled client", timeout=20, period=0.5)
        page_fps = (page.frame() - first) / (time.monotonic() - started)
        assert page_fps > 5.0, page_fps
    finally:
        stalled.close()


def test_the_log_filters_by_skill_and_event_name(page: Page) -> None:
    page.js("""const s = document.getElementById('log-skill'); s.value = 'approach';
               s.dispatchEvent(new Event('change'));""")
    sources = page.js("return [...document.querySelectorAll('#log li')].map(l => l.dataset.source);")
    assert sources and set(sources) == {"approach"}, sources
    page.js("""const s = document.getElementById('log-skill'); s.value = '';
               s.dispatchEvent(new Event('change'));
               const n = document.getElementById('log-name'); n.value = 'found';
               n.dispatchEvent(new Event('input'));""")
    names = page.js("return [...document.querySelectorAll('#log li')].map(l => l.dataset.name);")
    assert names and all("found" in name for name in names), names
    page.js("""const n = document.getElementById('log-name'); n.value = ''; n.dispatchEvent(new Event('input'));""")


def test_the_simulators_pause_resume_and_reset_from_the_page(page: Page) -> None:
    def clock() -> str:
        return str(page.js("return document.getElementById('clock').textContent;"))

    page.click("sim-pause")
    wait_for(lambda: "(paused)" in clock(), "the clock paused", timeout=10)
    paused_at = clock()
    page.click("sim-resume")
    wait_for(lambda: "(paused)" not in clock() and clock() != paused_at, "the clock running again", timeout=10)
    moved = wait_for(page.truth, "the ground truth")
    page.click("sim-reset")
    wait_for(lambda: "sim: done" in page.result(), "the reset's answer", timeout=10)
    assert page.start is not None and math.dist(moved, page.start) > 0.3
    wait_for(lambda: math.dist(page.truth() or moved, page.start or moved) < 0.05, "the robot back at its start",
             timeout=10)


def test_killing_watch_marks_it_dead_within_1s_and_shows_approachs_failed_report(
        page: Page, live: tuple[System, str]) -> None:
    system, _ = live
    # The previous check reset the simulator: the robot is far from the target, so this approach
    # is still under way when watch is killed.
    page.choose_skill("approach")
    page.js("""const s = document.getElementById('param-network'); s.value = JSON.stringify('shipped');""")
    page.click("activate")
    wait_for(lambda: page.skill_rows()["approach"]["state"] == "active"
             and page.skill_rows()["watch"]["state"] == "active", "approach and watch active", timeout=15)
    killed_at = time.time()
    system.processes["watch"].signal(signal.SIGKILL)
    wait_for(lambda: page.skill_rows()["watch"]["liveness"] == "dead", "watch marked dead", timeout=5, period=0.02)
    dead_after = float(page.js("return window.adDeadAt['watch'];")) / 1000.0 - killed_at
    assert dead_after < 1.0, dead_after
    failed = wait_for(lambda: [line for line in page.log_lines() if " approach report failed" in line],
                      "approach's failed report in the log", timeout=10)
    assert "watch" in failed[-1], failed
    wait_for(lambda: page.skill_rows()["approach"]["state"] == "failed", "approach's row failed", timeout=2)
