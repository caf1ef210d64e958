"""The manifest of a saved atlas: what the format is, and checks that a reader applies first.

``manifest.json`` names the format (``slamrt-atlas``) and its version, the atlas' dimension and
sensor type, its counts, and for every file of the checkpoint its path and sha256. It is the
last file a save writes, so it always describes a complete checkpoint. A manifest is read only
from a regular file of at most ``MAX_MANIFEST_BYTES`` nesting at most ``MAX_JSON_DEPTH`` levels.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

from slamrt.errors import MapStoreError
from slamrt.io.limits import regular_size

FORMAT_NAME = "slamrt-atlas"
FORMAT_VERSION = 1
MANIFEST = "manifest.json"


#: Largest manifest read (one entry per file: a long run's is well under 1 MB).
MAX_MANIFEST_BYTES = 64 << 20
#: Deepest nesting of lists and objects in a manifest (ours nests 3 levels).
MAX_JSON_DEPTH = 32


def json_depth(text: str) -> int:
    """The deepest nesting of ``[`` / ``{`` in JSON ``text`` (brackets inside strings excepted),
    found without recursion so that a hostile file cannot exhaust the stack."""
    depth = deepest = 0
    for token in _JSON_TOKENS.findall(text):
        if token in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif token in "]}":
            depth -= 1
    return deepest


_JSON_TOKENS = re.compile(r'"(?:[^"\\]|\\.)*"|[\[\]{}]')


class UnreadableFormatError(MapStoreError):
    """The manifest is another format's, or a newer version of ours: never read or overwrite."""


def read_manifest(path: Path) -> dict[str, Any]:
    """Read and check a manifest (format, version, fields); file hashes are not checked.

    Raises:
        MapStoreError: no manifest, bad JSON, another format, or a newer format version.
    """
    if not path.exists():
        raise MapStoreError(f"no saved atlas here: {MANIFEST} not found", path=path)
    regular_size(path, error=MapStoreError, what=MANIFEST, limit=MAX_MANIFEST_BYTES)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise MapStoreError(f"no saved atlas here: {MANIFEST} not found", path=path) from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise MapStoreError(f"cannot read {MANIFEST}: {exc}", path=path) from exc
    depth = json_depth(text)
    if depth > MAX_JSON_DEPTH:
        raise MapStoreError(
            f"{MANIFEST} nests {depth} levels deep (at most {MAX_JSON_DEPTH})", path=path
        )
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise MapStoreError(
            f"{MANIFEST} is not valid JSON (truncated or edited?): {exc.msg}",
            path=path,
            line=exc.lineno,
            column=exc.colno,
        ) from exc
    if not isinstance(data, dict) or data.get("format") != FORMAT_NAME:
        raise UnreadableFormatError(f"{MANIFEST} is not a {FORMAT_NAME} manifest", path=path)
    version = data.get("format_version")
    if not isinstance(version, int) or version < 1:
        raise MapStoreError(f"{MANIFEST} has an invalid format_version {version!r}", path=path)
    if version > FORMAT_VERSION:
        raise UnreadableFormatError(
            f"atlas format version {version} is newer than this slamrt reads ({FORMAT_VERSION})",
            path=path,
        )
    problems = [
        key
        for key, kind in (
            ("dimension", int),
            ("sensor", str),
            ("files", dict),
            ("counts", dict),
        )
        if not isinstance(data.get(key), kind)
    ]
    if problems or data["dimension"] not in (2, 3):
        raise MapStoreError(
            f"{MANIFEST} lacks or has bad fields: {problems or ['dimension']}", path=path
        )
    return data


def check_compatible(
    manifest: dict[str, Any],
    *,
    dimension: int | None = None,
    sensor: str | None = None,
    path: str | Path | None = None,
) -> None:
    """Refuse a saved atlas a session of ``dimension`` / ``sensor`` cannot continue from."""
    saved_dim, saved_sensor = manifest.get("dimension"), manifest.get("sensor", "")
    if dimension is not None and saved_dim != dimension:
        raise MapStoreError(
            f"the saved atlas is {saved_dim}D but this session is {dimension}D", path=path
        )
    if sensor and saved_sensor and sensor != saved_sensor:
        raise MapStoreError(
            f"the saved atlas was built with sensor {saved_sensor!r}, this session uses {sensor!r}",
            path=path,
        )
