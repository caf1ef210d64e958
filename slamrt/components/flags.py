"""The status flags: the standard ones of the paper and a small helper to hold them.

Guards in charts name these flags. A component declares the flags it reports (with their
initial values) in its ``flags`` class attribute; the standard flags below exist in every run
whether or not a component reports them, so that charts can always name them.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Iterator, Mapping, MutableMapping
from types import MappingProxyType

#: The standard flags and their initial values (the paper's Table I).
STANDARD_FLAGS: Mapping[str, bool] = MappingProxyType(
    {
        "initialized": False,
        "able_to_track": False,
        "able_to_localize": False,
        "able_to_relocalize": False,
        "consistent_map": True,
        "repaired": False,
    }
)

_FLAG_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_RESERVED = frozenset({"and", "or", "not", "true", "false", "True", "False", "None", "In"})


def is_valid_flag_name(name: object) -> bool:
    """Whether ``name`` can be used as a flag in a chart guard (an identifier, not a keyword)."""
    return isinstance(name, str) and bool(_FLAG_NAME.match(name)) and name not in _RESERVED


class Flags(MutableMapping[str, bool]):
    """The flag values of a run: a dict of bools whose set of names is fixed at creation.

    Setting an unknown name raises ``KeyError`` so that a typo in a component does not create a
    new flag silently; values are coerced to ``bool``.

    Args:
        initial: name -> initial value; the standard flags are added unless ``standard=False``.
        standard: include ``STANDARD_FLAGS`` (values in ``initial`` take precedence).
    """

    def __init__(self, initial: Mapping[str, bool] | None = None, *, standard: bool = True) -> None:
        values: dict[str, bool] = dict(STANDARD_FLAGS) if standard else {}
        for name, value in (initial or {}).items():
            values[name] = bool(value)
        self._values = values
        self._initial = dict(values)

    @classmethod
    def merged(cls, declarations: Iterable[Mapping[str, bool]]) -> Flags:
        """Flags from several components' declarations, over the standard flags."""
        initial: dict[str, bool] = {}
        for declared in declarations:
            initial.update(declared)
        return cls(initial)

    @property
    def initial(self) -> dict[str, bool]:
        """The initial values, name -> value (a copy)."""
        return dict(self._initial)

    def reset(self) -> None:
        """Put every flag back to its initial value."""
        self._values = dict(self._initial)

    def update_known(self, updates: Mapping[str, bool]) -> None:
        """Apply updates, refusing names that are not flags of this run."""
        unknown = sorted(set(updates) - set(self._values))
        if unknown:
            raise KeyError(f"unknown flags {unknown}; known: {sorted(self._values)}")
        for name, value in updates.items():
            self._values[name] = bool(value)

    def as_dict(self) -> dict[str, bool]:
        """The current values as a plain dict (a copy)."""
        return dict(self._values)

    def __getitem__(self, name: str) -> bool:
        return self._values[name]

    def __setitem__(self, name: str, value: bool) -> None:
        if name not in self._values:
            raise KeyError(f"unknown flag {name!r}; known: {', '.join(sorted(self._values))}")
        self._values[name] = bool(value)

    def __delitem__(self, name: str) -> None:
        raise TypeError("flags cannot be removed during a run")

    def __iter__(self) -> Iterator[str]:
        return iter(self._values)

    def __len__(self) -> int:
        return len(self._values)

    def __repr__(self) -> str:
        return f"Flags({self._values!r})"
