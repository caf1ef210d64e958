"""Where each key of a TOML text is: key path -> 1-based line, found by scanning the text.

``tomllib`` returns plain dicts without positions; config errors still have to point at the line
of the offending key. This scanner understands table headers (``[a.b]``, ``[[a]]``), bare,
quoted and dotted keys, comments, and skips the inside of multi-line strings. Keys inside inline
tables or arrays resolve to the line of the key that holds them (``line_of`` falls back to the
longest known prefix of the path).
"""

from __future__ import annotations

import re
from collections.abc import Sequence

_BARE = r"[A-Za-z0-9_\-]+"
_QUOTED = r"\"(?:[^\"\\]|\\.)*\"|'[^']*'"
_PART = rf"\s*(?:{_BARE}|{_QUOTED})\s*"
_KEY = re.compile(rf"^({_PART}(?:\.{_PART})*)=")
_HEADER = re.compile(rf"^\[\[?({_PART}(?:\.{_PART})*)\]\]?\s*(?:#.*)?$")
_PART_RE = re.compile(rf"{_BARE}|{_QUOTED}")


def _split_key(text: str) -> tuple[str, ...]:
    parts = []
    for match in _PART_RE.finditer(text):
        part = match.group(0)
        if part[0] in "\"'":
            part = part[1:-1]
        parts.append(part)
    return tuple(parts)


def key_lines(text: str) -> dict[tuple[str, ...], int]:
    """Map every key path (tables included) of a TOML text to the 1-based line defining it."""
    lines: dict[tuple[str, ...], int] = {}
    table: tuple[str, ...] = ()
    in_string: str | None = None
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if in_string is not None:
            if raw.count(in_string) % 2 == 1:
                in_string = None
            continue
        header = _HEADER.match(line)
        if header:
            table = _split_key(header.group(1))
            lines.setdefault(table, number)
            continue
        key = _KEY.match(line)
        if key:
            path = table + _split_key(key.group(1))
            lines.setdefault(path, number)
            rest = line[key.end() :]
            for quote in ('"""', "'''"):
                if rest.count(quote) % 2 == 1:
                    in_string = quote
    return lines


def line_of(lines: dict[tuple[str, ...], int], path: Sequence[str | int]) -> int | None:
    """The line of ``path``, or of its longest prefix that has one; None if none does."""
    parts = tuple(str(p) for p in path)
    for end in range(len(parts), 0, -1):
        if parts[:end] in lines:
            return lines[parts[:end]]
    return None
