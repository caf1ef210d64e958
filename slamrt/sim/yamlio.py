"""YAML with line numbers for world and scenario files.

``load_yaml`` composes the document (``yaml.compose`` keeps every node's start mark) and turns
it into plain Python values whose containers remember where they came from: :class:`YDict`
and :class:`YList` carry ``line`` (their own) and ``lines`` (each key's or item's line, 1-based).
A :class:`Where` (file + node) turns any problem into a :class:`~slamrt.errors.ConfigError`
naming ``file:line``. Merge keys (``<<: *anchor``) and anchors work as in safe YAML, so a world
can repeat a piece of geometry exactly (e.g. the aliased corridor stretches).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from slamrt.errors import ConfigError


class YDict(dict[Any, Any]):
    """A mapping that remembers its line and the line of each key."""

    line: int = 0
    lines: dict[Any, int]


class YList(list[Any]):
    """A sequence that remembers its line and the line of each item."""

    line: int = 0
    lines: list[int]


def _line(node: yaml.Node) -> int:
    return node.start_mark.line + 1


def _convert(node: yaml.Node, loader: yaml.SafeLoader) -> Any:
    if isinstance(node, yaml.MappingNode):
        loader.flatten_mapping(node)  # resolves merge keys ("<<")
        out = YDict()
        out.line, out.lines = _line(node), {}
        for key_node, value_node in node.value:
            key = loader.construct_object(key_node, deep=True)
            out[key] = _convert(value_node, loader)
            out.lines[key] = _line(key_node)
        return out
    if isinstance(node, yaml.SequenceNode):
        items = YList(_convert(child, loader) for child in node.value)
        items.line, items.lines = _line(node), [_line(child) for child in node.value]
        return items
    return loader.construct_object(node, deep=True)


def load_yaml(path: str | Path, text: str | None = None) -> YDict:
    """Read a YAML file whose top level is a mapping, keeping line numbers.

    Raises:
        ConfigError: unreadable file, YAML syntax error (with its line), or not a mapping.
    """
    p = Path(path)
    try:
        source = p.read_text(encoding="utf-8") if text is None else text
    except OSError as e:
        raise ConfigError(f"cannot read ({e.strerror or e})", path=p) from e
    loader = yaml.SafeLoader(source)
    try:
        node = loader.get_single_node()
        if node is None:
            raise ConfigError("empty file: expected a YAML mapping", path=p, line=1)
        data = _convert(node, loader)
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        line = mark.line + 1 if mark is not None else None
        raise ConfigError(f"YAML syntax error: {e.problem or e}", path=p, line=line) from e
    except yaml.YAMLError as e:
        raise ConfigError(f"YAML error: {e}", path=p) from e
    finally:
        loader.dispose()
    if not isinstance(data, YDict):
        raise ConfigError("expected a YAML mapping at the top level", path=p, line=1)
    return data


class Where:
    """Error reporting for one file: ``where.error(msg, container, key)`` -> ConfigError."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)

    def line_of(self, container: Any, key: Any = None) -> int | None:
        """The line of ``container[key]`` (or of the container itself) when known."""
        if key is not None:
            lines = getattr(container, "lines", None)
            if isinstance(lines, dict) and key in lines:
                return lines[key]
            if isinstance(lines, list) and isinstance(key, int) and 0 <= key < len(lines):
                return lines[key]
        line = getattr(container, "line", 0)
        return line or None

    def error(self, message: str, container: Any = None, key: Any = None) -> ConfigError:
        """A ConfigError at the line of ``container[key]``."""
        return ConfigError(message, path=self.path, line=self.line_of(container, key))

    def mapping(self, container: Any, key: Any, what: str) -> YDict:
        """``container[key]`` as a mapping, else an error naming ``what``."""
        value = container[key] if key is not None else container
        if not isinstance(value, YDict):
            raise self.error(f"{what} must be a mapping", container, key)
        return value

    def number(self, container: Any, key: Any, what: str, *, positive: bool = False) -> float:
        """``container[key]`` as a float (bools refused), else an error naming ``what``."""
        value = container[key]
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.error(f"{what} must be a number, not {value!r}", container, key)
        if positive and value <= 0:
            raise self.error(f"{what} must be positive, not {value!r}", container, key)
        return float(value)

    def point(self, container: Any, key: Any, what: str) -> tuple[float, float]:
        """``container[key]`` as an ``[x, y]`` pair."""
        value = container[key]
        if (
            not isinstance(value, list)
            or len(value) != 2
            or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
        ):
            raise self.error(f"{what} must be [x, y] (two numbers), not {value!r}", container, key)
        return float(value[0]), float(value[1])

    def points(
        self, container: Any, key: Any, what: str, minimum: int
    ) -> list[tuple[float, float]]:
        """``container[key]`` as a list of at least ``minimum`` ``[x, y]`` pairs."""
        value = container[key]
        if not isinstance(value, list) or len(value) < minimum:
            raise self.error(f"{what} must be a list of at least {minimum} [x, y]", container, key)
        return [self.point(value, i, f"{what} point {i + 1}") for i in range(len(value))]

    def unknown_keys(self, container: YDict, allowed: set[str], what: str) -> None:
        """Refuse keys outside ``allowed`` (a typo must not be silently ignored)."""
        for key in container:
            if key not in allowed:
                known = ", ".join(sorted(allowed))
                raise self.error(f"unknown key {key!r} in {what} (known: {known})", container, key)
