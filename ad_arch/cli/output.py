"""How ``ad`` prints what it gets: messages as JSON, binary fields by size, reports on one line."""

from __future__ import annotations

import base64
import json
from typing import Any

from pydantic import BaseModel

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


def print_report(report: SkillReport, as_json: bool) -> None:
    """One line per report: ``[skill] state (final) progress=.. error=.. detail``, or its JSON."""
    if as_json:
        print(report.model_dump_json(), flush=True)
        return
    parts = [f"[{report.skill}] {report.state.value}{' (final)' if report.final else ''}"]
    if report.progress is not None:
        parts.append(f"progress={report.progress:.2f}")
    if report.error is not None:
        parts.append(f"error={report.error:g}")
    if report.detail:
        parts.append(report.detail)
    print(" ".join(parts), flush=True)


def exit_code(report: SkillReport) -> int:
    """The exit status of a command that waited for ``report``: 1 if the skill failed."""
    return 1 if report.state is SkillState.FAILED else 0
