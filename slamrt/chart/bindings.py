"""Bindings: the flag names (with initial values) and ``role.operation`` names a chart may use.

Without a configuration, charts are checked against :func:`default_bindings`: the standard
flags and the operations each role declares in the components contract.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

STANDARD_FLAGS: dict[str, bool] = {
    "initialized": False,
    "able_to_track": False,
    "able_to_localize": False,
    "able_to_relocalize": False,
    "consistent_map": True,
    "repaired": False,
}

STANDARD_OPERATIONS: dict[str, tuple[str, ...]] = {
    "preprocessor": ("process",),
    "initializer": ("initialize", "reset"),
    "tracker": ("track", "reset", "load_local_map"),
    "map_merger": ("merge", "new_map"),
    "loop_detector": ("detect",),
    "loop_validator": ("validate", "reset"),
    "relocalizer": ("relocalize", "reset"),
    "global_optimizer": ("optimize", "refine"),
    "map_repair": ("repair",),
    "map_store": ("load", "save", "checkpoint"),
}


@dataclass(frozen=True)
class Bindings:
    """Known flags (name -> initial value) and known actions (``role.operation``)."""

    flags: Mapping[str, bool] = field(default_factory=dict)
    actions: frozenset[str] | set[str] = field(default_factory=frozenset)

    @classmethod
    def from_roles(
        cls, flags: Mapping[str, bool], operations: Mapping[str, Iterable[str]]
    ) -> Bindings:
        actions = {f"{role}.{op}" for role, ops in operations.items() for op in ops}
        return cls(flags=dict(flags), actions=frozenset(actions))


def default_bindings() -> Bindings:
    """The standard flags and every operation of every role (CONTRACTS.md)."""
    return Bindings.from_roles(STANDARD_FLAGS, STANDARD_OPERATIONS)
