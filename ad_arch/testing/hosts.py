"""Two hosts on one machine, for multi-host drills: network namespaces joined by a veth pair.

    with HostPair() as hosts:                  # root (CAP_NET_ADMIN) and `ip` needed
        hosts.start("a", "router", ad_command("router", "--listen", f"tcp/{hosts.a.address}:7447"))
        hosts.link_down()                      # the cable between them pulled, and put back:
        hosts.link_up()

Host A is ``10.77.0.1`` and host B ``10.77.0.2`` on their link (inside the namespaces, where no
other pair sees them). The machine itself (the test process) reaches host A at
``control_address`` over a second veth pair that no drill touches, so the test can watch the
robot while the hosts' link is down; its /24 is drawn at random from 10.128-227.x, so that pairs
made at once by several test runs do not share a route. Every name carries a
suffix unique to the pair, and every namespace and link is deleted on leaving the block, even
after a failure, with the processes started in them.
"""

from __future__ import annotations

import shutil
import subprocess
import uuid
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType

from ..errors import ADError
from ..processes import ManagedProcess, ProcessGroup

LINK_NET = "10.77.0"


class HostsUnavailable(ADError):
    """Network namespaces or veth links could not be made here."""


@dataclass(frozen=True)
class Host:
    name: str
    namespace: str
    address: str  # on the link between the hosts
    device: str  # its end of that link

    def command(self, argv: Sequence[str]) -> list[str]:
        """``argv`` run inside this host's namespace."""
        return ["ip", "netns", "exec", self.namespace, *argv]


def _ip(*args: str) -> None:
    result = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10)
    if result.returncode != 0:
        raise HostsUnavailable(
            f"`ip {' '.join(args)}` failed ({result.returncode}): {result.stderr.strip()}; network namespaces "
            "need root (CAP_NET_ADMIN) and the iproute2 tools")


class HostPair:
    """Hosts ``a`` and ``b`` (namespaces) on one veth link, and the processes started on them."""

    def __init__(self, *, log_dir: Path | None = None) -> None:
        suffix = uuid.uuid4().hex[:6]
        self.suffix = suffix
        self.a = Host("a", f"ad-a-{suffix}", f"{LINK_NET}.1", f"ada{suffix}")
        self.b = Host("b", f"ad-b-{suffix}", f"{LINK_NET}.2", f"adb{suffix}")
        # host A's address for the machine itself, over the control link
        draw = uuid.uuid4().int
        self._control_net = f"10.{128 + draw % 100}.{(draw >> 8) % 256}"
        self.control_address = f"{self._control_net}.1"
        self._control = (f"adc{suffix}", f"adm{suffix}")  # (in A, on the machine)
        self.log_dir = log_dir
        self.processes = ProcessGroup(stop_timeout=5.0)
        self._made: list[tuple[str, str]] = []  # ("netns"|"link", name), to delete

    def host(self, name: str) -> Host:
        return {"a": self.a, "b": self.b}[name]

    # lifecycle
    def __enter__(self) -> HostPair:
        try:
            self.make()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close(failed=exc_type is not None)

    def make(self) -> None:
        if shutil.which("ip") is None:
            raise HostsUnavailable("no `ip` command (iproute2) to make network namespaces with; install iproute2")
        a, b = self.a, self.b
        for host in (a, b):
            _ip("netns", "add", host.namespace)
            self._made.append(("netns", host.namespace))
            _ip("-n", host.namespace, "link", "set", "lo", "up")
        _ip("link", "add", a.device, "type", "veth", "peer", "name", b.device)
        self._made.append(("link", a.device))
        inside, outside = self._control
        _ip("link", "add", inside, "type", "veth", "peer", "name", outside)
        self._made.append(("link", outside))
        _ip("link", "set", a.device, "netns", a.namespace)
        _ip("link", "set", b.device, "netns", b.namespace)
        _ip("link", "set", inside, "netns", a.namespace)
        for host in (a, b):
            _ip("-n", host.namespace, "addr", "add", f"{host.address}/24", "dev", host.device)
            _ip("-n", host.namespace, "link", "set", host.device, "up")
        _ip("-n", a.namespace, "addr", "add", f"{self.control_address}/24", "dev", inside)
        _ip("-n", a.namespace, "link", "set", inside, "up")
        _ip("addr", "add", f"{self._control_net}.2/24", "dev", outside)
        _ip("link", "set", outside, "up")

    def close(self, *, failed: bool = False) -> None:
        """Stop every process, then delete every namespace and link made (deleting a namespace
        deletes the veth ends in it, and so their peers)."""
        try:
            self.processes.stop_all()
            if failed:
                self.processes.dump_log_tails()
        finally:
            for kind, name in reversed(self._made):
                args = ("netns", "delete", name) if kind == "netns" else ("link", "delete", name)
                subprocess.run(["ip", *args], capture_output=True, timeout=10)
            self._made.clear()

    # processes and faults
    def start(self, host: str, name: str, argv: Sequence[str], *,
              env: Mapping[str, str] | None = None) -> ManagedProcess:
        log = None if self.log_dir is None else self.log_dir / f"{host}-{name}.log"
        return self.processes.start(f"{host}/{name}", self.host(host).command(argv), env=env, log_path=log)

    def link_down(self) -> None:
        """The link between the hosts goes down (host B's end; A sees no carrier)."""
        _ip("-n", self.b.namespace, "link", "set", self.b.device, "down")

    def link_up(self) -> None:
        _ip("-n", self.b.namespace, "link", "set", self.b.device, "up")
