"""Following service log files and printing them with a per-service prefix."""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from pathlib import Path

from ad_arch.processes import read_log_tail

_READ_CHUNK = 64 * 1024


def prefix_width(names: list[str]) -> int:
    return max((len(name) for name in names), default=0)


class LogFollower:
    """Prints new lines of several log files as ``name | line``.

    Polling file offsets (rather than pipes) lets any process follow the logs:
    ``ad up`` attached, ``ad logs -f`` later, or several at once.
    """

    def __init__(
        self,
        sources: Mapping[str, Path],
        write: Callable[[str], None],
        *,
        prefix: bool = True,
        tail: int | None = None,
        as_json: bool = False,
    ) -> None:
        self.sources = dict(sources)
        self.write = write
        self.prefix = prefix
        # One JSON object per line, {"service": NAME, "line": TEXT}, instead of ``name | line``.
        self.as_json = as_json
        self.width = prefix_width(list(self.sources))
        self._offsets: dict[str, int] = {}
        self._partial: dict[str, bytes] = dict.fromkeys(self.sources, b"")
        for name, path in self.sources.items():
            if tail is None:
                self._offsets[name] = 0
                continue
            for line in read_log_tail(path, tail).splitlines():
                self._emit(name, line)
            self._offsets[name] = path.stat().st_size if path.exists() else 0

    def _emit(self, name: str, line: str) -> None:
        if self.as_json:
            self.write(json.dumps({"service": name, "line": line}) + "\n")
            return
        self.write(f"{name:<{self.width}} | {line}\n" if self.prefix else f"{line}\n")

    def pump(self) -> bool:
        """Print every complete line written since the last call; True if any."""
        wrote = False
        for name, path in self.sources.items():
            try:
                size = path.stat().st_size
            except FileNotFoundError:
                continue
            offset = self._offsets[name]
            if size < offset:  # truncated: a new run started
                offset = 0
                self._partial[name] = b""
            if size == offset:
                continue
            with path.open("rb") as log:
                log.seek(offset)
                data = log.read(max(0, min(size - offset, _READ_CHUNK * 16)))
            self._offsets[name] = offset + len(data)
            buffered = self._partial[name] + data
            *lines, rest = buffered.split(b"\n")
            self._partial[name] = rest
            for line in lines:
                self._emit(name, line.decode("utf-8", errors="replace").rstrip("\r"))
                wrote = True
        return wrote

    def flush(self) -> None:
        """Print unterminated last lines too (the writers have stopped)."""
        self.pump()
        for name, rest in self._partial.items():
            if rest:
                self._emit(name, rest.decode("utf-8", errors="replace"))
                self._partial[name] = b""


def format_log_tail(service: str, path: Path, lines: int) -> str:
    tail = read_log_tail(path, lines)
    body = tail if tail else "(no output)\n"
    return f"----- last {lines} lines of {service} ({path}) -----\n{body}----- end of {service} -----\n"
