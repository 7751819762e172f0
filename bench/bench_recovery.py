"""How fast every session recovers when the router is killed and restarted: ``python bench/bench_recovery.py``.

Brings up compose.yaml's approach system on the local launcher (``ad_arch.testing.ComposeSystem``:
free port, robot namespace of its own), then, ``--restarts`` times (compose.yaml allows the
router three restarts), kills the router with SIGKILL and lets the launcher's restart policy bring
it back. From the moment the new router accepts connections it times:

- ad_arch: until every skill's and the simulator's liveliness token is back (seen by a liveliness
  subscriber of this process), with the sessions' own reconnect settings (``ad_arch.zenoh_config``:
  retry every 50-250 ms);
- raw zenoh: until a bare eclipse-zenoh client session opened in this process with zenoh's
  default settings (only the router's endpoint set) has its liveliness token back: the baseline.

Target: every session back within 1 s. Prints medians, the worst case and the ratio to raw.
"""

from __future__ import annotations

import argparse
import json
import socket
import statistics
import sys
import time
from pathlib import Path

import zenoh

from ad_arch.testing import ComposeSystem

ROOT = Path(__file__).resolve().parent.parent
SERVICES = ["router", "memory", "sim", "object_center", "watch", "orientation", "approach"]
SKILLS = ["approach", "object_center", "orientation", "watch"]
TARGET_S = 1.0


def wait_until(condition, timeout: float, what: str) -> float:
    start = time.monotonic()
    while not condition():
        if time.monotonic() - start > timeout:
            raise TimeoutError(f"{what} not within {timeout} s")
    return time.monotonic() - start


def listening(port: int) -> bool:
    try:
        socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
        return True
    except OSError:
        return False


def raw_session(endpoint: str) -> zenoh.Session:
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps("client"))
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    config.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(config)


def tokens(session: zenoh.Session, prefix: str) -> set[str]:
    """The liveliness tokens under ``prefix`` (the router answers at once once it is reachable)."""
    try:
        return {str(r.ok.key_expr) for r in session.liveliness().get(f"{prefix}/**", timeout=1.0) if r.ok is not None}
    except zenoh.ZError:
        return set()


def back_after(session: zenoh.Session, prefix: str, keys: list[str], timeout: float, what: str) -> float:
    """Until every one of ``keys`` is a live token again; returns when (monotonic seconds)."""
    deadline = time.monotonic() + timeout
    while not set(keys) <= tokens(session, prefix):
        if time.monotonic() > deadline:
            raise TimeoutError(f"{what} not back within {timeout} s")
    return time.monotonic()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--restarts", type=int, default=3, choices=[1, 2, 3])
    parser.add_argument("--state-dir", type=Path, default=ROOT / ".ad" / "bench-recovery")
    args = parser.parse_args()
    ours: list[float] = []
    raw: list[float] = []
    with ComposeSystem(ROOT / "compose.yaml", SERVICES, state_dir=args.state_dir) as system:
        keys = system.keys
        raw_key = f"{keys.prefix}/alive/clients/raw-zenoh"
        ad_keys = [keys.alive_skill(s) for s in SKILLS] + [keys.alive_sim()]
        bare = raw_session(system.endpoint)
        token = bare.liveliness().declare_token(raw_key)
        session, prefix = system.client.session, f"{keys.prefix}/alive"
        back_after(session, prefix, [*ad_keys, raw_key], 30.0, "the system")
        for restart in range(args.restarts):
            old = system.kill("router")
            killed = time.monotonic()
            wait_until(lambda: not listening(system.port), 10.0, "the killed router's port to close")
            wait_until(lambda: listening(system.port), 60.0, "the restarted router")
            back = time.monotonic()
            ad_back = back_after(session, prefix, ad_keys, 30.0, "the skills and the simulator")
            raw_back = back_after(session, prefix, [raw_key], 60.0, "the raw zenoh session")
            ours.append(ad_back - back)
            raw.append(raw_back - back)
            print(f"restart {restart + 1}: router listening {back - killed:.2f} s after the kill; then "
                  f"ad_arch sessions back in {ours[-1]:.2f} s, raw zenoh (default settings) in {raw[-1]:.2f} s")
            system.wait_restarted("router", old)
        token.undeclare()
        bare.close()
    median_ours, median_raw = statistics.median(ours), statistics.median(raw)
    print(f"\nsessions back after a router restart: ad_arch median {median_ours:.2f} s (worst {max(ours):.2f} s), "
          f"raw zenoh median {median_raw:.2f} s; ratio {median_ours / median_raw:.2f}x raw")
    print(f"target: every session back within {TARGET_S:.0f} s: {'met' if max(ours) <= TARGET_S else 'missed'}")
    return 0 if max(ours) <= TARGET_S else 1


if __name__ == "__main__":
    sys.exit(main())
