"""JSON for ``--json`` output that is always valid JSON: NaN and infinities become ``null``.

Python's ``json`` writes ``NaN`` and ``Infinity``, which no JSON parser is required to accept.
:func:`dumps` replaces every non-finite float by ``null`` and, when it replaced any, adds a
``"notes"`` entry naming the fields (e.g. ``"input_chi2 is not finite (NaN): written as
null"``).
"""

from __future__ import annotations

import json
import math
from typing import Any


def finite(value: Any, notes: list[str], where: str = "") -> Any:
    """``value`` with every non-finite float replaced by None (each noted in ``notes``)."""
    if isinstance(value, float) and not math.isfinite(value):
        notes.append(f"{where or 'value'} is not finite ({value!r}): written as null")
        return None
    if isinstance(value, dict):
        return {k: finite(v, notes, f"{where}.{k}" if where else str(k)) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite(v, notes, f"{where}[{i}]") for i, v in enumerate(value)]
    return value


def dumps(obj: dict[str, Any]) -> str:
    """``obj`` as strict JSON (no NaN or Infinity; a ``notes`` list says what became null)."""
    notes: list[str] = []
    clean = finite(obj, notes)
    if notes:
        clean["notes"] = [*clean.get("notes", []), *notes]
    return json.dumps(clean, allow_nan=False, default=_plain)


def _plain(value: Any) -> Any:
    """numpy scalars and paths as plain JSON values."""
    if hasattr(value, "item"):
        item = value.item()
        return None if isinstance(item, float) and not math.isfinite(item) else item
    return str(value)
