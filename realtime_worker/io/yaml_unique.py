"""YAML reading for every hevbench file: PyYAML's safe loader, refusing duplicate keys.

PyYAML keeps the last of two equal keys in a mapping without a word, so a value written twice
in a vehicle or bench file (a setting added at the top while the shipped one further down
stays) is silently replaced. ``safe_load`` here raises a ``yaml.YAMLError`` naming the key and
both lines instead, so the callers' existing "not valid YAML" handling reports it.
"""

from __future__ import annotations

from typing import Any

import yaml
from yaml.constructor import ConstructorError
from yaml.nodes import MappingNode


class _UniqueKeyLoader(yaml.SafeLoader):
    def construct_mapping(self, node: MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: dict[Any, int] = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            line = key_node.start_mark.line + 1
            try:
                first = seen.get(key)
            except TypeError:  # an unhashable key: the base class reports it
                break
            if first is not None:
                raise ConstructorError(
                    "while reading a mapping", node.start_mark,
                    f"found duplicate key {key!r} (line {line}; first at line {first})",
                    key_node.start_mark)
            seen[key] = line
        return super().construct_mapping(node, deep=deep)


def safe_load(text: str) -> Any:
    """``yaml.safe_load`` that refuses a key given twice in one mapping."""
    return yaml.load(text, Loader=_UniqueKeyLoader)  # noqa: S506 (a SafeLoader subclass)
