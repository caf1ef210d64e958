"""ComponentSet: bindings for the chart checker, and ``call`` with its flag-update checks."""

from __future__ import annotations

from collections.abc import Mapping
from typing import ClassVar

import numpy as np
import pytest
from pydantic import BaseModel, ConfigDict, Field

from slamrt.components import componentset
from slamrt.components.componentset import ComponentSet, bindings_for_plugins
from slamrt.components.context import SlamContext
from slamrt.components.flags import STANDARD_FLAGS, Flags, is_valid_flag_name
from slamrt.components.roles import ROLE_OPERATIONS, ROLES
from slamrt.config import default_config, parse_config
from slamrt.errors import ComponentError, ConfigError, MapStoreError, PluginError


class ScriptedParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    answer: object = Field(None, description="What every operation returns.")
    fail: bool = Field(False, description="Raise instead.")


class Scripted:
    """A tracker whose operations return what its params say (or raise)."""

    role: ClassVar[str] = "tracker"
    operations: ClassVar[tuple[str, ...]] = ("track", "reset", "load_local_map")
    flags: ClassVar[Mapping[str, bool]] = {"able_to_track": False, "odometry_ok": True}
    Params: ClassVar[type[BaseModel]] = ScriptedParams

    def __init__(self, params: ScriptedParams, context: SlamContext) -> None:
        self.params = params

    def track(self, ctx: SlamContext):
        if self.params.fail:
            raise ValueError("no points")
        return self.params.answer

    def reset(self, ctx: SlamContext):
        raise MapStoreError("kept as it is")

    def load_local_map(self, ctx: SlamContext):
        return None


def _set(answer=None, fail=False) -> tuple[ComponentSet, SlamContext]:
    ctx = SlamContext()
    tracker = Scripted(ScriptedParams(answer=answer, fail=fail), ctx)
    components = ComponentSet({"tracker": tracker}, {"tracker": "scripted"})
    ctx.flags = components.initial_flags()
    return components, ctx


def test_default_config_gives_every_role_and_all_bindings() -> None:
    ctx = SlamContext()
    components = ComponentSet.from_config(default_config(), ctx)
    assert set(components.roles) == set(ROLES)
    bindings = components.bindings()
    assert set(STANDARD_FLAGS) <= set(bindings.flags)
    expected = {f"{role}.{op}" for role in ROLES for op in ROLE_OPERATIONS[role]}
    assert expected <= bindings.actions


def test_fake_config_gives_standard_flags_and_counts_calls() -> None:
    text = "\n".join(f'[components.{role}]\nplugin = "fake"' for role in ROLES)
    ctx = SlamContext()
    components = ComponentSet.from_config(parse_config(text, path="fakes.toml"), ctx)
    assert dict(components.bindings().flags) == dict(STANDARD_FLAGS)
    assert components.call("tracker.track", ctx) == {}
    assert components.component("tracker").calls["track"] == 1


def test_bindings_include_plugin_flags_and_operations() -> None:
    components, _ = _set()
    bindings = components.bindings()
    assert bindings.flags["odometry_ok"] is True
    assert bindings.flags["consistent_map"] is True
    assert bindings.actions == {"tracker.track", "tracker.reset", "tracker.load_local_map"}


def test_call_returns_and_applies_declared_updates() -> None:
    components, ctx = _set(answer={"able_to_track": np.bool_(True)})
    updates = components.call("tracker.track", ctx)
    assert dict(updates) == {"able_to_track": True}
    assert ctx.flags["able_to_track"] is True


def test_updating_an_undeclared_flag_is_a_component_error() -> None:
    components, ctx = _set(answer={"consistent_map": False})
    with pytest.raises(ComponentError) as info:
        components.call("tracker.track", ctx)
    assert "tracker.track updated flag 'consistent_map'" in str(info.value)
    assert "declares: able_to_track, odometry_ok" in str(info.value)
    assert ctx.flags["consistent_map"] is True


def test_a_non_bool_flag_value_is_a_component_error() -> None:
    components, ctx = _set(answer={"able_to_track": "yes"})
    with pytest.raises(ComponentError, match="set flag 'able_to_track' to 'yes', not a bool"):
        components.call("tracker.track", ctx)


def test_exceptions_are_wrapped_and_slamrt_errors_pass() -> None:
    components, ctx = _set(fail=True)
    with pytest.raises(ComponentError, match=r"tracker.track raised ValueError: no points") as info:
        components.call("tracker.track", ctx)
    assert isinstance(info.value.__cause__, ValueError)
    with pytest.raises(MapStoreError):
        components.call("tracker.reset", ctx)


def test_unknown_operation_lists_the_known_ones() -> None:
    components, ctx = _set()
    with pytest.raises(ComponentError, match="unknown operation 'tracker.trak'; known: tracker."):
        components.call("tracker.trak", ctx)
    with pytest.raises(ComponentError, match="no component for role 'map_store'"):
        components.component("map_store")


def test_conflicting_initial_values_are_refused() -> None:
    ctx = SlamContext()
    tracker = Scripted(ScriptedParams(), ctx)
    agreeing = ComponentSet(
        {"tracker": tracker, "initializer": _initializer(ctx, odometry_ok=True)}
    )
    assert agreeing.initial_flags()["odometry_ok"] is True
    with pytest.raises(PluginError, match="flag 'odometry_ok' has initial value"):
        ComponentSet({"tracker": tracker, "initializer": _initializer(ctx, odometry_ok=False)})


def _initializer(ctx: SlamContext, **flags: bool):
    from slamrt_plugins.fake import FakeInitializer

    cls = type("FlaggedInitializer", (FakeInitializer,), {"flags": {"initialized": False, **flags}})
    return cls(cls.Params(), ctx)


def test_create_validates_params_and_names_the_key() -> None:
    ctx = SlamContext()
    with pytest.raises(ConfigError, match=r"components\.tracker\.voxel: Extra inputs"):
        ComponentSet.create({"tracker": ("fake", {"voxel": 1})}, ctx)
    components = ComponentSet.create({"tracker": ("fake", None)}, ctx)
    assert components.plugins == {"tracker": "fake"}


class Counting(Scripted):
    """A scripted tracker that counts its ``track`` calls."""

    def __init__(self, params: ScriptedParams, context: SlamContext) -> None:
        super().__init__(params, context)
        self.tracked = 0

    def track(self, ctx: SlamContext):
        self.tracked += 1
        return super().track(ctx)


def test_call_runs_the_operation_once_and_checks_the_plugin_only_when_built(monkeypatch) -> None:
    """What keeps ``call`` cheap, on any machine: the plugin is checked and its operations bound
    when the set is built; a call is a lookup, the operation once, and a check of the flags it
    returned."""
    ctx = SlamContext()
    tracker = Counting(ScriptedParams(answer={"able_to_track": True}), ctx)
    components = ComponentSet({"tracker": tracker}, {"tracker": "counting"})
    ctx.flags = components.initial_flags()

    def checked_again(*args: object, **kwargs: object) -> None:
        raise AssertionError("the plugin was checked or loaded again on a call")

    monkeypatch.setattr(componentset, "check_component_class", checked_again)
    monkeypatch.setattr(componentset, "load_plugin", checked_again)
    for _ in range(1000):
        assert components.call("tracker.track", ctx) == {"able_to_track": True}
    assert tracker.tracked == 1000
    assert ctx.flags["able_to_track"] is True


def test_flags_helper_refuses_unknown_names_and_resets() -> None:
    flags = Flags({"odometry_ok": True})
    assert flags["consistent_map"] is True and flags["odometry_ok"] is True
    flags["able_to_track"] = 1
    assert flags["able_to_track"] is True
    with pytest.raises(KeyError, match="unknown flag 'able_to_trak'"):
        flags["able_to_trak"] = True
    with pytest.raises(KeyError):
        flags.update_known({"nope": True})
    flags.reset()
    assert flags.as_dict() == {**STANDARD_FLAGS, "odometry_ok": True}
    assert Flags.merged([{"a": True}, {"b": False}]).initial["a"] is True
    assert is_valid_flag_name("able_to_track") and not is_valid_flag_name("and")


def test_bindings_without_instances_match_the_component_set() -> None:
    config = default_config()
    plugins = {role: choice.plugin for role, choice in config.components}
    components = ComponentSet.from_config(config, SlamContext())
    assert bindings_for_plugins(plugins) == components.bindings()
