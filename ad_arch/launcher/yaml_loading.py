"""Reading compose YAML the way Compose does.

Compose reads YAML 1.2, where only true/false are booleans: PyYAML's YAML
1.1 defaults would turn ``restart: no`` into ``False`` and ``on``/``yes``
into booleans, and parse unquoted ``1:30`` as a base-60 integer. Duplicate
keys are an error in Compose; PyYAML would silently keep the last one.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import yaml

from ad_arch.errors import ComposeFileInvalid

_BOOL = "tag:yaml.org,2002:bool"
_INT = "tag:yaml.org,2002:int"
_FLOAT = "tag:yaml.org,2002:float"
_TIMESTAMP = "tag:yaml.org,2002:timestamp"
_MERGE = "tag:yaml.org,2002:merge"


class ComposeYamlLoader(yaml.SafeLoader):
    """SafeLoader with YAML 1.2 core-schema scalars and duplicate-key detection."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: dict[Any, int] = {}
        for key_node, _ in node.value:
            if key_node.tag == _MERGE or not isinstance(key_node, yaml.ScalarNode):
                continue
            line = key_node.start_mark.line + 1
            if key_node.value in seen:
                raise ComposeFileInvalid(
                    f"{key_node.start_mark.name}:{line}: duplicate key {key_node.value!r} "
                    f"(first at line {seen[key_node.value]}); keep only one"
                )
            seen[key_node.value] = line
        return super().construct_mapping(node, deep=deep)


def _construct_int(loader: yaml.SafeLoader, node: yaml.ScalarNode) -> int:
    text = str(loader.construct_scalar(node))
    if text.startswith(("0o", "0x")):
        return int(text, 0)
    return int(text, 10)


ComposeYamlLoader.yaml_implicit_resolvers = {
    first: [(tag, regex) for tag, regex in resolvers if tag not in (_BOOL, _INT, _FLOAT, _TIMESTAMP)]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
ComposeYamlLoader.add_implicit_resolver(_BOOL, re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$"), list("tTfF"))
ComposeYamlLoader.add_implicit_resolver(
    _INT, re.compile(r"^(?:[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+)$"), list("-+0123456789")
)
ComposeYamlLoader.add_implicit_resolver(
    _FLOAT,
    re.compile(
        r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?"
        r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$"
    ),
    list("-+.0123456789"),
)
ComposeYamlLoader.add_constructor(_INT, _construct_int)


def read_compose_yaml(path: Path) -> dict[str, Any]:
    """The compose file's top-level mapping."""
    try:
        with path.open(encoding="utf-8") as stream:
            document = yaml.load(stream, Loader=ComposeYamlLoader)  # a SafeLoader subclass
    except FileNotFoundError as error:
        raise ComposeFileInvalid(f"{path} disappeared while reading it; check the path") from error
    except yaml.YAMLError as error:
        raise ComposeFileInvalid(f"{path} is not valid YAML: {error}; fix the syntax") from error
    if document is None:
        raise ComposeFileInvalid(f"{path} is empty; define at least one service under 'services:'")
    if not isinstance(document, dict):
        raise ComposeFileInvalid(
            f"{path} must be a mapping at the top level (services:, name:, ...), not a {type(document).__name__}"
        )
    return document
