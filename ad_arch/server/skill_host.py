"""A skill host: several skills served by one process, over one zenoh session.

``ad run watch orientation approach object_center`` serves the four skills in one process.
Each is its own :class:`~ad_arch.server.SkillServer`, as in a process of its own: its keys, its
liveliness token, its activation protocol, its active object (a thread), its heartbeat. So a
client sees each skill exactly as it sees a skill process, and one skill's step that raises
fails only that skill's activation. What they share is the session (its threads and buffers,
most of a skill process's memory) and the in-process hand-over of data objects between them
(:mod:`.local_bus`).

A hang is not isolated the same way: a step that never returns holds the thread it runs on. An
input-driven skill steps on its publisher's thread (as it steps on zenoh's delivery thread in a
process of its own), so a sibling downstream of a hung skill stops with it; each one's
heartbeat says so to its own activator. Skills whose hangs must not spread belong in separate
processes (or set ``step_on_delivery = False``).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import zenoh

from ..errors import SkillContractError
from ..skill import Skill
from ..zenoh_config import ZenohOptions, open_session
from .core import SkillServer, serve_until_signal
from .local_bus import LocalBus

log = logging.getLogger("ad.server")


class SkillHostProcess:
    """Serves ``skills`` in this process: ``start()``, then their protocols until ``stop()``."""

    def __init__(self, skills: Sequence[type[Skill]], options: ZenohOptions, *,
                 duplicate_probe_timeout: float = 1.0) -> None:
        names = [cls.name for cls in skills]
        twice = sorted({name for name in names if names.count(name) > 1})
        if twice:
            raise SkillContractError(f"a skill host serves each skill once; {', '.join(twice)} "
                                     "named more than once: list each skill once")
        if not skills:
            raise SkillContractError("a skill host needs at least one skill; name them (`ad run watch approach`)")
        self.skill_classes = list(skills)
        self.options = options
        self.bus = LocalBus()
        self._probe_timeout = duplicate_probe_timeout
        self.session: zenoh.Session | None = None
        self.servers: list[SkillServer] = []

    def start(self) -> None:
        """Open the session and start every skill's server, in order; none is left running if one fails."""
        self.session = session = open_session(self.options)
        try:
            for cls in self.skill_classes:
                server = SkillServer(cls, self.options, duplicate_probe_timeout=self._probe_timeout,
                                     session=session, bus=self.bus)
                server.start()
                self.servers.append(server)
        except BaseException:
            self.stop()
            raise
        log.info("skill host serving %s", ", ".join(s.name for s in self.servers))

    def server(self, name: str) -> SkillServer:
        for server in self.servers:
            if server.name == name:
                return server
        raise KeyError(name)

    def stop(self) -> None:
        """Stop every skill (deactivating the active ones, with their final reports), then the session."""
        servers, self.servers = self.servers, []
        for server in reversed(servers):
            try:
                server.stop()
            except Exception:  # the others must still stop
                log.exception("skill %s did not stop cleanly", server.name)
        if self.session is not None:
            self.session.close()
            self.session = None


def run_skills(skills: Sequence[type[Skill]], options: ZenohOptions) -> None:
    """Serve ``skills`` in one process until SIGTERM or SIGINT; used by ``ad run A B ...``."""
    serve_until_signal(SkillHostProcess(skills, options))
