"""The components of one run: one configured plugin per role, called by name from the chart.

``ComponentSet`` instantiates each role's plugin with its validated parameters, tells the chart
checker which flags and ``role.operation`` names exist (``bindings``), and runs an operation
for the engine (``call``), checking that the component only updates the flags it declares.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np
from pydantic import BaseModel, ValidationError

from slamrt.components.context import SlamContext
from slamrt.components.flags import STANDARD_FLAGS
from slamrt.components.registry import check_component_class, load_plugin
from slamrt.errors import ComponentError, ConfigError, PluginError, SlamrtError

_NO_UPDATES: Mapping[str, bool] = MappingProxyType({})
# numpy booleans are fine as flag values; they are stored as bool
_BOOLS = (bool, np.bool_)


@dataclass(frozen=True)
class ComponentBindings:
    """What a chart may name: flags (with initial values) and ``role.operation`` actions.

    Same attribute names as ``slamrt.chart.Bindings``, so the chart checker can take either.
    """

    flags: Mapping[str, bool] = field(default_factory=dict)
    actions: frozenset[str] = frozenset()


def bindings_for_plugins(plugins: Mapping[str, str]) -> ComponentBindings:
    """Bindings of the plugins ``role -> name`` without instantiating them (for ``validate``).

    Raises:
        PluginError: a plugin is unknown, broken or does not fulfil its role.
    """
    flags: dict[str, bool] = dict(STANDARD_FLAGS)
    actions: set[str] = set()
    for role, name in plugins.items():
        cls = load_plugin(role, name)
        flags.update(cls.flags)
        actions.update(f"{role}.{op}" for op in cls.operations)
    return ComponentBindings(flags=flags, actions=frozenset(actions))


class ComponentSet:
    """The component instances of a run, by role.

    Args:
        components: role -> component instance (each class must fulfil its role).
        plugins: role -> plugin name, for messages and listings (defaults to class names).
    """

    def __init__(self, components: Mapping[str, Any], plugins: Mapping[str, str] | None = None):
        self._components = dict(components)
        self._plugins = {role: type(c).__name__ for role, c in self._components.items()}
        self._plugins.update(plugins or {})
        flags: dict[str, bool] = dict(STANDARD_FLAGS)
        owners: dict[str, str] = {}
        ops: dict[str, tuple[Callable[[SlamContext], Any], frozenset[str]]] = {}
        for role, component in self._components.items():
            cls = type(component)
            check_component_class(role, cls, name=self._plugins[role])
            for flag, initial in cls.flags.items():
                if flag in owners and flags[flag] != initial:
                    raise PluginError(
                        f"flag {flag!r} has initial value {flags[flag]} in {owners[flag]} "
                        f"but {initial} in {role} plugin {self._plugins[role]!r}"
                    )
                owners.setdefault(flag, f"{role} plugin {self._plugins[role]!r}")
                flags[flag] = initial
            declared = frozenset(cls.flags)
            for op in cls.operations:
                ops[f"{role}.{op}"] = (getattr(component, op), declared)
        self._flags = flags
        self._ops = ops

    @classmethod
    def create(
        cls,
        choices: Mapping[str, tuple[str, BaseModel | Mapping[str, Any] | None]],
        context: SlamContext,
    ) -> ComponentSet:
        """Load, validate and instantiate plugins: ``choices`` is role -> (plugin, params).

        Raises:
            PluginError: unknown, broken or non-conforming plugin, or its constructor failed.
            ConfigError: parameters that its ``Params`` model rejects (the key path is named).
        """
        components: dict[str, Any] = {}
        plugins: dict[str, str] = {}
        for role, (name, params) in choices.items():
            plugin_cls = load_plugin(role, name)
            if not isinstance(params, plugin_cls.Params):
                raw = params.model_dump() if isinstance(params, BaseModel) else dict(params or {})
                try:
                    params = plugin_cls.Params.model_validate(raw)
                except ValidationError as exc:
                    first = exc.errors()[0]
                    key = ".".join(str(p) for p in ("components", role, *first["loc"]))
                    raise ConfigError(f"{key}: {first['msg']}") from exc
            try:
                components[role] = plugin_cls(params, context)
            except SlamrtError:
                raise
            except Exception as exc:
                raise PluginError(
                    f"{role} plugin {name!r} failed to start: {type(exc).__name__}: {exc}"
                ) from exc
            plugins[role] = name
        return cls(components, plugins)

    @classmethod
    def from_config(cls, config: Any, context: SlamContext) -> ComponentSet:
        """Instantiate the plugins a ``slamrt.config.SlamrtConfig`` selects."""
        return cls.create(config.component_choices(), context)

    @property
    def roles(self) -> tuple[str, ...]:
        """The roles that have a component."""
        return tuple(self._components)

    @property
    def plugins(self) -> dict[str, str]:
        """role -> plugin name."""
        return dict(self._plugins)

    def component(self, role: str) -> Any:
        """The component instance of ``role``."""
        try:
            return self._components[role]
        except KeyError:
            raise ComponentError(
                f"no component for role {role!r}; configured: {', '.join(self._components)}"
            ) from None

    def initial_flags(self) -> dict[str, bool]:
        """Every flag of the run with its initial value (standard and plugin-declared)."""
        return dict(self._flags)

    def bindings(self) -> ComponentBindings:
        """Flags (name -> initial value) and ``role.operation`` names, for the chart checker."""
        return ComponentBindings(flags=dict(self._flags), actions=frozenset(self._ops))

    def call(self, name: str, ctx: SlamContext) -> Mapping[str, bool]:
        """Run operation ``name`` (``role.operation``), apply its flag updates to ``ctx.flags``.

        Returns:
            The flag updates the component returned (empty when it returned None).

        Raises:
            ComponentError: unknown operation, the operation raised (chained; SlamrtErrors pass
                unchanged), or it updated a flag its plugin does not declare or to a non-bool.
        """
        try:
            method, declared = self._ops[name]
        except KeyError:
            known = ", ".join(sorted(self._ops))
            raise ComponentError(f"unknown operation {name!r}; known: {known}") from None
        try:
            updates = method(ctx)
        except SlamrtError:
            raise
        except Exception as exc:
            raise ComponentError(
                f"{name} raised {type(exc).__name__}: {exc} (frame {ctx.frame})"
            ) from exc
        if not updates:
            return _NO_UPDATES
        for flag, value in updates.items():
            if flag not in declared:
                allowed = ", ".join(sorted(declared)) or "none"
                plugin = self._plugins[name.split(".", 1)[0]]
                raise ComponentError(
                    f"{name} updated flag {flag!r}, which its plugin {plugin!r} "
                    f"does not declare (declares: {allowed})"
                )
            if not isinstance(value, _BOOLS):
                raise ComponentError(f"{name} set flag {flag!r} to {value!r}, not a bool")
            ctx.flags[flag] = bool(value)
        return updates
