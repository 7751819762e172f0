"""How much does `ad web` cost, and what frame rate does each browser get?

A router, the simulator in real time (camera 30 Hz 320x240, every sensor at its default rate),
long-term memory and the approach skills (object_center, watch, orientation, approach) as
processes; approach is kept running (activated with the shipped networks, and on each final report
the simulator is reset and it is activated again). `ad web` runs as its own process, and
``--browsers`` headless Chromium browsers (3 by default) open its page. For ``--duration`` seconds
it measures:

- the web server's CPU share: its process's CPU time (user + system) over wall time, in % of
  one core (target: under 15 %);
- per browser, the camera frames its page received per second (the page's own counter) and the
  frames the server skipped for it (a slot overwritten before it was sent);
- the camera's published rate over the same time, counted by a subscriber of this process.

    MUJOCO_GL=egl python bench/bench_web.py --duration 30 --browsers 3
"""

from __future__ import annotations

import argparse
import json
import tempfile
import threading
import time
import urllib.request
from pathlib import Path
from typing import Any

import psutil
import zenoh

from ad_arch.client import ActivationHandle
from ad_arch.errors import ADError
from ad_arch.testing import System, ad_command, free_port
from ad_arch.web.browser import Chromium, start_chromium
from experiments.training.launch import ALL_SKILLS, start_memory, start_simulator, start_skills
from schemas.sim import SimInfo, SimResetRequest

SHIPPED = {"network": "shipped"}


def wait_http(url: str, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while True:
        try:
            with urllib.request.urlopen(url, timeout=1.0):
                return
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


class KeepApproaching:
    """Approach again and again: on each final report, reset the simulator and activate it anew."""

    def __init__(self, system: System) -> None:
        self.system = system
        self.runs = 0
        self.outcomes: dict[str, int] = {}
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        client = self.system.client
        while not self.stop.is_set():
            try:
                handle: ActivationHandle = client.activate("approach", SHIPPED, timeout=3.0)
                while not self.stop.is_set() and handle.final is None:
                    self.stop.wait(0.2)
                final = handle.final or handle.deactivate()
                handle.close()
                self.runs += 1
                self.outcomes[final.state.value] = self.outcomes.get(final.state.value, 0) + 1
                client.query(self.system.keys.sim_ctl("reset"), SimResetRequest(), SimInfo, timeout=3.0)
            except ADError as exc:
                print(f"approach run: {exc}")
                self.stop.wait(0.5)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", type=float, default=30.0, help="seconds measured")
    parser.add_argument("--browsers", type=int, default=3, help="headless Chromium pages open on the view")
    parser.add_argument("--warmup", type=float, default=5.0, help="seconds before measuring")
    args = parser.parse_args()

    with tempfile.TemporaryDirectory() as tmp, System(log_dir=Path(tmp) / "logs") as system:
        start_simulator(system, lockstep=False)
        start_memory(system, Path(tmp) / "memory")
        start_skills(system, ALL_SKILLS, sim_clock=False)
        port = free_port()
        web = system.start("web", ad_command("web", "--listen", f"127.0.0.1:{port}"))
        url = f"http://127.0.0.1:{port}"
        wait_http(f"{url}/healthz")
        browsers: list[Chromium] = []
        keeper = KeepApproaching(system)
        frames = [0]

        def count(_sample: zenoh.Sample) -> None:
            frames[0] += 1
        camera = system.client.session.declare_subscriber(system.keys.sensor("camera"), count)
        try:
            for _ in range(args.browsers):
                browser = start_chromium()
                browser.driver.get(url + "/")
                browsers.append(browser)
            keeper.thread.start()
            time.sleep(args.warmup)

            def page_frames() -> list[int]:
                return [int(b.driver.execute_script("return window.adFramesReceived;")) for b in browsers]

            process = psutil.Process(web.pid)
            cpu0, wall0 = process.cpu_times(), time.monotonic()
            received0, published0 = page_frames(), frames[0]
            state0: dict[str, Any] = json.loads(urllib.request.urlopen(f"{url}/api/state").read())
            time.sleep(args.duration)
            cpu1, wall1 = process.cpu_times(), time.monotonic()
            received1, published1 = page_frames(), frames[0]
            state1: dict[str, Any] = json.loads(urllib.request.urlopen(f"{url}/api/state").read())
        finally:
            keeper.stop.set()
            camera.undeclare()
            for browser in browsers:
                browser.close()
        wall = wall1 - wall0
        cpu = (cpu1.user - cpu0.user) + (cpu1.system - cpu0.system)
        dropped0 = {b["name"]: b["dropped"].get("camera", 0) for b in state0["browsers"]}
        print(f"ad web with the approach system (approach runs: {keeper.outcomes}) and {args.browsers} "
              f"browsers, {wall:.1f} s measured:")
        print(f"  server CPU: {100.0 * cpu / wall:.1f} % of one core (target < 15 %)")
        print(f"  camera published: {(published1 - published0) / wall:.1f} fps; "
              f"encoded by the server: {(state1['camera_encoded'] - state0['camera_encoded']) / wall:.1f} fps")
        for i, (before, after) in enumerate(zip(received0, received1, strict=True)):
            print(f"  browser {i + 1}: {(after - before) / wall:.1f} fps received")
        for entry in state1["browsers"]:
            skipped = entry["dropped"].get("camera", 0) - dropped0.get(entry["name"], 0)
            print(f"  {entry['name']}: {skipped / wall:.2f} frames/s skipped by the server for it")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
