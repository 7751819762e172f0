"""Compose variable interpolation and ``.env`` files.

Follows the Compose specification's interpolation rules: ``$VAR``,
``${VAR}``, ``${VAR:-default}`` / ``${VAR-default}``,
``${VAR:?error}`` / ``${VAR?error}``, ``${VAR:+replacement}`` /
``${VAR+replacement}`` (defaults may nest further expressions), and ``$$``
for a literal ``$``. Only values are interpolated, never mapping keys.
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ad_arch.errors import ComposeFileInvalid, ComposeInterpolationError

_NAME = re.compile(r"[_A-Za-z][_A-Za-z0-9]*")
_OPERATORS = (":-", ":?", ":+", "-", "?", "+")


class Interpolator:
    """Substitutes variables from one mapping; remembers which were unset."""

    def __init__(self, variables: Mapping[str, str]) -> None:
        self.variables = variables
        self.unset_names: set[str] = set()

    def interpolate(self, text: str, where: str) -> str:
        pieces: list[str] = []
        index = 0
        while index < len(text):
            dollar = text.find("$", index)
            if dollar < 0:
                pieces.append(text[index:])
                break
            pieces.append(text[index:dollar])
            following = text[dollar + 1 : dollar + 2]
            if following == "$":
                pieces.append("$")
                index = dollar + 2
            elif following == "{":
                value, index = self._braced(text, dollar + 2, where)
                pieces.append(value)
            else:
                name = _NAME.match(text, dollar + 1)
                if name is None:
                    raise ComposeInterpolationError(
                        f"{where}: invalid interpolation in {text!r} at position {dollar}; "
                        "write $$ for a literal dollar sign, or ${NAME} for a variable"
                    )
                pieces.append(self._lookup(name.group()) or "")
                index = name.end()
        return "".join(pieces)

    def _lookup(self, name: str) -> str | None:
        value = self.variables.get(name)
        if value is None:
            self.unset_names.add(name)
        return value

    def _braced(self, text: str, start: int, where: str) -> tuple[str, int]:
        name_match = _NAME.match(text, start)
        if name_match is None:
            raise ComposeInterpolationError(
                f"{where}: invalid variable name in {text!r} at position {start}; "
                "use ${NAME} with a letter or underscore first"
            )
        name = name_match.group()
        position = name_match.end()
        if text.startswith("}", position):
            return self._lookup(name) or "", position + 1
        operator = next((op for op in _OPERATORS if text.startswith(op, position)), None)
        if operator is None:
            raise ComposeInterpolationError(
                f"{where}: invalid interpolation ${{{name}...}} in {text!r}; "
                "supported forms are ${VAR}, ${VAR:-default}, ${VAR-default}, ${VAR:?error}, "
                "${VAR?error}, ${VAR:+value} and ${VAR+value}"
            )
        argument_start = position + len(operator)
        argument_end = _closing_brace(text, argument_start)
        if argument_end < 0:
            raise ComposeInterpolationError(f"{where}: unclosed ${{ in {text!r}; add the missing '}}'")
        raw_argument = text[argument_start:argument_end]
        value = self.variables.get(name)
        is_set = value is not None
        is_set_and_not_empty = bool(value)
        present = is_set_and_not_empty if operator.startswith(":") else is_set
        kind = operator[-1]
        if kind == "-":
            result = value if present else self.interpolate(raw_argument, where)
        elif kind == "+":
            result = self.interpolate(raw_argument, where) if present else ""
        else:
            if not present:
                detail = self.interpolate(raw_argument, where) or ("is empty" if is_set else "is not set")
                raise ComposeInterpolationError(
                    f"{where}: required variable {name} is missing a value: {detail}; "
                    f"set {name} in the environment or in the project's .env file"
                )
            result = value
        return result or "", argument_end + 1

    def interpolate_tree(self, node: Any, where: str = "") -> Any:
        """Interpolate every string value in a parsed YAML document."""
        if isinstance(node, str):
            return self.interpolate(node, where or "<root>")
        if isinstance(node, dict):
            return {
                key: self.interpolate_tree(value, f"{where}.{key}" if where else str(key))
                for key, value in node.items()
            }
        if isinstance(node, list):
            return [self.interpolate_tree(item, f"{where}[{index}]") for index, item in enumerate(node)]
        return node


def _closing_brace(text: str, start: int) -> int:
    depth = 0
    index = start
    while index < len(text):
        if text.startswith("$$", index):
            index += 2
            continue
        if text.startswith("${", index):
            depth += 1
            index += 2
            continue
        if text[index] == "}":
            if depth == 0:
                return index
            depth -= 1
        index += 1
    return -1


def _unquote_dotenv_value(raw: str, interpolator: Interpolator, where: str) -> str:
    raw = raw.strip()
    if raw.startswith("'"):
        end = raw.find("'", 1)
        if end < 0:
            raise ComposeFileInvalid(f"{where}: unterminated single quote; close the quoted value")
        return raw[1:end]
    if raw.startswith('"'):
        chars: list[str] = []
        index = 1
        escapes = {"n": "\n", "t": "\t", "r": "\r", '"': '"', "\\": "\\", "$": "$$"}
        while index < len(raw) and raw[index] != '"':
            if raw[index] == "\\" and index + 1 < len(raw) and raw[index + 1] in escapes:
                chars.append(escapes[raw[index + 1]])
                index += 2
            else:
                chars.append(raw[index])
                index += 1
        if index >= len(raw):
            raise ComposeFileInvalid(f"{where}: unterminated double quote; close the quoted value")
        return interpolator.interpolate("".join(chars), where)
    comment = re.search(r"\s#", raw)
    if comment:
        raw = raw[: comment.start()]
    return interpolator.interpolate(raw.strip(), where)


def parse_env_file(path: Path, outer: Mapping[str, str] | None = None) -> dict[str, str]:
    """Read a Compose ``.env``/``env_file``: ``KEY=VALUE`` lines, ``#`` comments, quotes.

    ``${VAR}`` in unquoted and double-quoted values is interpolated from the
    variables defined above it in the file, then from ``outer``. A bare
    ``KEY`` line takes KEY's value from ``outer`` (left out if unset there).
    """
    outer = os.environ if outer is None else outer
    values: dict[str, str] = {}
    text = path.read_text(encoding="utf-8")
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        if stripped.startswith("export "):
            stripped = stripped[len("export ") :].lstrip()
        where = f"{path}:{number}"
        key, separator, raw_value = stripped.partition("=")
        key = key.strip()
        if not _NAME.fullmatch(key) and not re.fullmatch(r"[^\s=]+", key):
            raise ComposeFileInvalid(f"{where}: {key!r} is not a variable name; write KEY=VALUE")
        if not separator:
            if key in outer:
                values[key] = outer[key]
            continue
        interpolator = Interpolator({**outer, **values})
        values[key] = _unquote_dotenv_value(raw_value, interpolator, where)
    return values
