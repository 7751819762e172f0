"""How ``ad`` prints what it gets: messages as JSON, binary fields by size, reports on one line;
and how a long command (a demo, a training run) says what it does and ends with one JSON object."""

from __future__ import annotations

import base64
import json
import sys
from collections.abc import Callable
from typing import Any, TextIO

from pydantic import BaseModel
from pydantic_core import to_json

from schemas import Message
from schemas.control import SkillReport, SkillState


def show(value: object, as_json: bool) -> str:
    """``value`` as indented JSON for a terminal (binary fields as their size), or as one JSON line
    (binary fields in base64) with ``as_json``."""
    if isinstance(value, BaseModel):
        data: Any = value.model_dump(mode="json")
        if not as_json and isinstance(value, Message):
            for name in type(value).binary_fields:  # pixels are no use on a terminal
                raw = getattr(value, name)
                if isinstance(raw, (bytes, memoryview)):
                    data[name] = f"<{memoryview(raw).nbytes} bytes>"
    elif isinstance(value, bytes):
        data = f"<{len(value)} bytes>"
    else:
        data = value
    if as_json:
        return json.dumps(data, default=_json_default)
    return json.dumps(data, indent=2, default=_json_default)


def one_line(value: object) -> str:
    """``value`` as one line of JSON for a terminal: binary fields as their size, as :func:`show` does."""
    return json.dumps(json.loads(show(value, False)))


def _json_default(value: object) -> object:
    if isinstance(value, bytes):
        return base64.b64encode(value).decode()
    return str(value)


def json_line(value: object) -> str:
    """``value`` as one line of strict JSON: models, dataclasses, enums and paths as JSON would
    hold them, binary fields in base64, NaN and infinities as null."""
    return to_json(value, bytes_mode="base64", inf_nan_mode="null").decode()


def print_json(value: object) -> None:
    """The one JSON object a command prints on stdout with ``--json``: what it measured or wrote."""
    print(json_line(value), flush=True)


def progress(as_json: bool, stream: TextIO | None = None) -> Callable[[str], None]:
    """Where a command's progress lines go: ``stream`` (stdout unless given); with ``--json``,
    stderr on a terminal and nowhere otherwise, so that stdout holds the JSON object alone and a
    script's stderr holds only errors."""
    def say(text: str) -> None:
        if as_json:
            if sys.stderr.isatty():
                print(text, file=sys.stderr, flush=True)
            return
        print(text, file=stream if stream is not None else sys.stdout, flush=True)
    return say


def report_line(report: SkillReport) -> str:
    """A report on one line: ``[skill] state (final) progress=.. error=.. detail``."""
    parts = [f"[{report.skill}] {report.state.value}{' (final)' if report.final else ''}"]
    if report.progress is not None:
        parts.append(f"progress={report.progress:.2f}")
    if report.error is not None:
        parts.append(f"error={report.error:g}")
    if report.detail:
        parts.append(report.detail)
    return " ".join(parts)


def print_report(report: SkillReport, as_json: bool) -> None:
    """One line per report (:func:`report_line`), or its JSON."""
    print(report.model_dump_json() if as_json else report_line(report), flush=True)


def exit_code(report: SkillReport) -> int:
    """The exit status of a command that waited for ``report``: 1 if the skill failed."""
    return 1 if report.state is SkillState.FAILED else 0
