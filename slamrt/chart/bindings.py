"""Bindings: the flag names (with initial values) and ``role.operation`` names a chart may use.

Without a configuration, charts are checked against :func:`default_bindings`: the standard
flags and the operations each role declares in the components contract. The checker reads
bindings through :class:`ChartBindings`, so any record with ``flags`` and ``actions`` (such as
the bindings of a configured component set) serves.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Set
from dataclasses import dataclass, field
from typing import Protocol

from slamrt.components.flags import STANDARD_FLAGS as _FLAGS
from slamrt.components.roles import ROLE_OPERATIONS, ROLE_OPTIONAL_OPERATIONS

#: The standard flags and the operations of each role: the components' contract, re-exported.
STANDARD_FLAGS: Mapping[str, bool] = _FLAGS
STANDARD_OPERATIONS: Mapping[str, tuple[str, ...]] = ROLE_OPERATIONS


class ChartBindings(Protocol):
    """What the chart checker reads: flags (name -> initial value) and ``role.operation``s."""

    @property
    def flags(self) -> Mapping[str, bool]: ...

    @property
    def actions(self) -> Set[str]: ...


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
    """The standard flags and every operation of every role, required or optional
    (``slamrt/components/roles.py``)."""
    operations = {
        role: (*ops, *ROLE_OPTIONAL_OPERATIONS.get(role, ()))
        for role, ops in STANDARD_OPERATIONS.items()
    }
    return Bindings.from_roles(STANDARD_FLAGS, operations)
