"""The simulator and the approach's skills as zenoh peers (compose.peer.yaml, compose.hosted.peer.yaml).

Each peer still connects to the router and learns of the others from it, then connects to them
directly: the data between the simulator and the skills takes one hop, not two through the router.
What must hold is what holds for compose.yaml: the visual approach succeeds, every client (the
CLI) sees the skills, the frames' provenance reaches the turret's commands; and the peers hold a
TCP connection of their own to each other.
"""

from __future__ import annotations

import functools
import os
from pathlib import Path

import pytest
import yaml

from ad_arch.launcher.compose import load_compose, select_services
from ad_arch.launcher.validation import validate_compose_document
from ad_arch.testing import ComposeSystem, wait_for
from tests.approach_checks import approach_succeeds_and_is_seen

ROOT = Path(__file__).resolve().parent.parent
PEER_FLAGS = ["--zenoh-mode", "peer", "--listen", "tcp/127.0.0.1:0"]
SEPARATE = ["sim", "object_center", "watch", "orientation", "approach"]
HOSTED = ["sim", "skills"]
LAYOUTS = {
    "separate": (["compose.yaml"], ["compose.peer.yaml"], SEPARATE),
    "hosted": (["compose.yaml", "compose.hosted.yaml"], ["compose.hosted.peer.yaml"], HOSTED),
}


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_a_peer_override_only_adds_the_peer_flags_to_the_simulator_and_the_skills(layout: str) -> None:
    base, override, peers = LAYOUTS[layout]
    for name in override:
        validate_compose_document(yaml.safe_load((ROOT / name).read_text()), name)
    before = load_compose([ROOT / f for f in base], environ={}).project
    after = load_compose([ROOT / f for f in base + override], environ={}).project
    assert set(select_services(after)) == set(select_services(before))
    for name, service in after.services.items():
        expected = before.services[name].argv + (PEER_FLAGS if name in peers else [])
        assert service.argv == expected, name
        # The healthchecks and every other client stay as they were.
        assert service.environment == before.services[name].environment, name


def _sockets(pid: int) -> set[int]:
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:  # closed meanwhile
            continue
        if target.startswith("socket:["):
            inodes.add(int(target[8:-1]))
    return inodes


def _established(pid: int) -> set[tuple[int, int]]:
    """(local port, remote port) of the process's established loopback TCP connections."""
    mine = _sockets(pid)
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with open(table) as rows:
            for row in list(rows)[1:]:
                fields = row.split()
                local, remote, state, inode = fields[1], fields[2], fields[3], int(fields[9])
                if state == "01" and inode in mine:
                    found.add((int(local.rsplit(":", 1)[1], 16), int(remote.rsplit(":", 1)[1], 16)))
    return found


def connected(a: int, b: int) -> bool:
    """Whether processes a and b hold a TCP connection to each other (whichever opened it)."""
    theirs = {(remote, local) for local, remote in _established(b)}
    return bool(_established(a) & theirs)


@pytest.mark.scenario
@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_the_approach_succeeds_with_the_simulator_and_the_skills_as_peers(layout: str, tmp_path: Path) -> None:
    base, override, peers = LAYOUTS[layout]
    services = ["router", "memory", *peers]
    with ComposeSystem([ROOT / f for f in base + override], services, state_dir=tmp_path) as system:
        approach_succeeds_and_is_seen(system)
        # Past the router: the simulator holds a connection of its own with every skill process.
        sim = system.pid("sim")
        for name in peers[1:]:
            wait_for(functools.partial(connected, sim, system.pid(name)),
                     f"a direct connection between sim and {name}")
        assert not connected(system.pid("memory"), sim), "memory is a client: it talks to the router only"
