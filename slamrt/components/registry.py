"""The plugin registry: finds component classes through entry points, and nothing else.

Entry-point groups (``[project.entry-points."<group>"]`` in a distribution's pyproject.toml,
each value ``module:Class``, each name the plugin's name in configs):

- ``slamrt.preprocessor``, ``slamrt.initializer``, ``slamrt.tracker``, ``slamrt.map_merger``,
  ``slamrt.loop_detector``, ``slamrt.loop_validator``, ``slamrt.relocalizer``,
  ``slamrt.global_optimizer``, ``slamrt.map_repair``, ``slamrt.map_store``: component classes
  satisfying the role's Protocol in ``slamrt.components.roles``;
- ``slamrt.data_source``: data readers satisfying ``roles.DataSource``.

Example (a third-party distribution)::

    [project.entry-points."slamrt.tracker"]
    constant_velocity = "slamrt_example_plugin.tracker:ConstantVelocityTracker"

The runtime never imports a plugin by module name: listing (``discover``) imports every
registered class and records import errors instead of raising; ``load_plugin`` (components)
and ``load_data_source`` raise ``PluginError`` for an unknown name (listing the installed
ones), a broken import or a class that does not fulfil its role.
"""

from __future__ import annotations

import inspect
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from importlib.metadata import EntryPoint, entry_points

from pydantic import BaseModel

from slamrt.components.flags import is_valid_flag_name
from slamrt.components.roles import (
    DATA_SOURCE_GROUP,
    ROLE_OPERATIONS,
    ROLES,
    Component,
    DataSource,
)
from slamrt.errors import PluginError

GROUP_PREFIX = "slamrt."


def group_of(role: str) -> str:
    """The entry-point group of a role (``tracker`` -> ``slamrt.tracker``)."""
    return GROUP_PREFIX + role


@dataclass(frozen=True)
class PluginInfo:
    """One registered plugin, as ``slamrt plugins`` lists it.

    Attributes:
        role: the role (or ``data_source``).
        name: the entry point's name (what configs write).
        value: the entry point's ``module:Class``.
        distribution: the installing distribution's name, or None when unknown.
        version: that distribution's version, or None.
        imports: whether the class imports (and, for components, fulfils its role).
        error: why not, when ``imports`` is False.
    """

    role: str
    name: str
    value: str
    distribution: str | None
    version: str | None
    imports: bool
    error: str | None = None


def _entry_points(role: str) -> list[EntryPoint]:
    """The entry points of a role, without the duplicates an editable install may show."""
    seen: set[tuple[str, str]] = set()
    found = []
    for ep in entry_points(group=group_of(role)):
        if (ep.name, ep.value) not in seen:
            seen.add((ep.name, ep.value))
            found.append(ep)
    return found


def _dist(ep: EntryPoint) -> tuple[str | None, str | None]:
    dist = getattr(ep, "dist", None)
    if dist is None:
        return None, None
    return dist.name, dist.version


def plugin_names(role: str) -> list[str]:
    """Sorted names of the plugins registered for ``role`` (without importing them)."""
    return sorted({ep.name for ep in _entry_points(role)})


def _unknown_role(role: str) -> PluginError:
    known = ", ".join((*ROLES, "data_source"))
    return PluginError(f"unknown role {role!r}; roles: {known}")


def _find(role: str, name: str) -> EntryPoint:
    if role not in ROLES and role != "data_source":
        raise _unknown_role(role)
    eps = _entry_points(role)
    matches = [ep for ep in eps if ep.name == name]
    if not matches:
        installed = ", ".join(sorted({ep.name for ep in eps})) or "none"
        raise PluginError(f"unknown {role} {name!r}; installed: {installed}")
    if len(matches) > 1:
        dists = ", ".join(sorted(f"{_dist(ep)[0]} ({ep.value})" for ep in matches))
        raise PluginError(f"{role} {name!r} is registered more than once: {dists}")
    return matches[0]


def _import(role: str, ep: EntryPoint) -> type:
    try:
        obj = ep.load()
    except Exception as exc:
        raise PluginError(
            f"{role} plugin {ep.name!r} ({ep.value}) does not import: {type(exc).__name__}: {exc}"
        ) from exc
    if not inspect.isclass(obj):
        raise PluginError(f"{role} plugin {ep.name!r} ({ep.value}) is not a class")
    return obj


def check_component_class(role: str, cls: type, *, name: str = "") -> None:
    """Check that ``cls`` fulfils ``role``'s Protocol; raise PluginError saying what is wrong.

    Checks: ``role`` matches, ``operations`` is a tuple of names that includes the role's
    required operations and each is a method, ``flags`` maps valid flag names to bools,
    ``Params`` is a pydantic model.
    """
    what = f"{role} plugin {name or cls.__name__!r} ({cls.__module__}.{cls.__qualname__})"
    problems: list[str] = []
    declared_role = getattr(cls, "role", None)
    if declared_role != role:
        problems.append(f"declares role {declared_role!r}, expected {role!r}")
    operations = getattr(cls, "operations", None)
    if not isinstance(operations, tuple) or not all(isinstance(o, str) for o in operations):
        problems.append("'operations' must be a tuple of operation names")
        operations = ()
    missing = [op for op in ROLE_OPERATIONS[role] if op not in operations]
    if missing:
        problems.append(f"does not declare required operations: {', '.join(missing)}")
    for op in (*operations, *missing):
        if not callable(getattr(cls, op, None)):
            problems.append(f"has no method {op!r}")
    flags = getattr(cls, "flags", None)
    if not isinstance(flags, Mapping):
        problems.append("'flags' must be a mapping of flag name -> initial bool")
    else:
        for flag, initial in flags.items():
            if not is_valid_flag_name(flag):
                problems.append(f"flag {flag!r} is not a valid flag name (an identifier)")
            if not isinstance(initial, bool):
                problems.append(f"flag {flag!r} has initial value {initial!r}, not a bool")
    params = getattr(cls, "Params", None)
    if not (inspect.isclass(params) and issubclass(params, BaseModel)):
        problems.append("'Params' must be a pydantic BaseModel subclass")
    if problems:
        raise PluginError(f"{what} does not fulfil its role: " + "; ".join(problems))


def check_data_source_class(cls: type, *, name: str = "") -> None:
    """Check that ``cls`` fulfils ``roles.DataSource``; raise PluginError if not."""
    problems = [f"has no {attr!r}" for attr in ("name", "Params") if not hasattr(cls, attr)]
    for method in ("sniff", "__iter__"):
        if not callable(getattr(cls, method, None)):
            problems.append(f"has no method {method!r}")
    if problems:
        what = f"data source {name or cls.__name__!r} ({cls.__module__}.{cls.__qualname__})"
        raise PluginError(f"{what} does not fulfil its role: " + "; ".join(problems))


def load_plugin(role: str, name: str) -> type[Component]:
    """Import the class registered as ``name`` for component role ``role`` and check it
    fulfils the role (data sources: :func:`load_data_source`).

    Raises:
        PluginError: unknown role or name (listing the installed ones), the class does not
            import, or it does not fulfil its role's interface.
    """
    if role == "data_source":
        raise PluginError(f"data source {name!r}: data sources load with load_data_source")
    ep = _find(role, name)
    cls = _import(role, ep)
    check_component_class(role, cls, name=name)
    return cls


def load_data_source(name: str) -> type[DataSource]:
    """Import the data source registered as ``name`` and check it fulfils ``DataSource``.

    Raises:
        PluginError: unknown name (listing the installed ones), the class does not import, or
            it does not fulfil the ``DataSource`` protocol.
    """
    ep = _find("data_source", name)
    cls = _import("data_source", ep)
    check_data_source_class(cls, name=name)
    return cls


def discover(roles: Iterable[str] | None = None) -> list[PluginInfo]:
    """Every registered plugin of ``roles`` (default: all roles and data sources), imported.

    Import errors and interface violations are recorded in ``PluginInfo.error``, not raised.
    """
    infos = []
    for role in (*ROLES, "data_source") if roles is None else tuple(roles):
        if role not in ROLES and role != "data_source":
            raise _unknown_role(role)
        for ep in sorted(_entry_points(role), key=lambda e: (e.name, e.value)):
            dist, version = _dist(ep)
            error = None
            try:
                cls = _import(role, ep)
                if role == "data_source":
                    check_data_source_class(cls, name=ep.name)
                else:
                    check_component_class(role, cls, name=ep.name)
            except PluginError as exc:
                error = str(exc)
            infos.append(PluginInfo(role, ep.name, ep.value, dist, version, error is None, error))
    return infos


__all__ = [
    "DATA_SOURCE_GROUP",
    "GROUP_PREFIX",
    "PluginInfo",
    "check_component_class",
    "check_data_source_class",
    "discover",
    "group_of",
    "load_plugin",
    "plugin_names",
]
