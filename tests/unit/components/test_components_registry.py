"""The plugin registry: discovery through entry points, errors that list what is installed,
and the checks that refuse a class which does not fulfil its role."""

from __future__ import annotations

import sys
import types
from collections.abc import Callable
from importlib.metadata import EntryPoint
from typing import ClassVar

import pytest
from pydantic import BaseModel
from slamrt_plugins import fake

from slamrt.components import registry
from slamrt.components.context import SlamContext
from slamrt.components.roles import ROLE_OPERATIONS, ROLE_PROTOCOLS, ROLES, Component
from slamrt.errors import PluginError

Register = Callable[..., None]


@pytest.fixture
def register(monkeypatch: pytest.MonkeyPatch) -> Register:
    """Register test classes as entry points: ``register(role, name, cls, only=False)``.

    With ``only=True`` the role's real entry points are hidden, so listings are exact.
    """
    module = types.ModuleType("slamrt_test_plugins")
    monkeypatch.setitem(sys.modules, "slamrt_test_plugins", module)
    extra: dict[str, list[EntryPoint]] = {}
    hidden: set[str] = set()
    real = registry.entry_points

    def entry_points(*, group: str) -> list[EntryPoint]:
        found = [] if group in hidden else list(real(group=group))
        return found + extra.get(group, [])

    monkeypatch.setattr(registry, "entry_points", entry_points)

    def add(role: str, name: str, cls: type | None = None, *, value: str = "", only=False):
        group = registry.group_of(role)
        if cls is not None:
            setattr(module, cls.__name__, cls)
            value = f"slamrt_test_plugins:{cls.__name__}"
        if only:
            hidden.add(group)
        extra.setdefault(group, []).append(EntryPoint(name, value, group))

    return add


class Params(BaseModel):
    pass


class GoodTracker:
    role: ClassVar[str] = "tracker"
    operations: ClassVar[tuple[str, ...]] = ("track", "reset", "load_local_map")
    flags: ClassVar[dict[str, bool]] = {"able_to_track": False}
    Params: ClassVar[type[BaseModel]] = Params

    def __init__(self, params, context):
        pass

    def track(self, ctx):
        return None

    def reset(self, ctx):
        return None

    def load_local_map(self, ctx):
        return None


def test_fakes_are_registered_for_every_role_by_slamrt() -> None:
    infos = {(i.role, i.name): i for i in registry.discover()}
    for role in ROLES:
        info = infos[(role, "fake")]
        assert info.distribution == "slamrt"
        assert info.imports, info.error
        assert "fake" in registry.plugin_names(role)


@pytest.mark.parametrize("role", ROLES)
def test_fake_instances_satisfy_their_protocol(role: str) -> None:
    cls = registry.load_plugin(role, "fake")
    component = cls(cls.Params(), None)
    assert isinstance(component, ROLE_PROTOCOLS[role])
    assert set(ROLE_OPERATIONS[role]) <= set(cls.operations)
    for op in cls.operations:
        assert getattr(component, op)(SlamContext()) is None
    assert cls.__module__ == fake.__name__


def test_unknown_plugin_lists_the_installed_ones_sorted(register: Register) -> None:
    register("tracker", "kiss_icp", GoodTracker, only=True)
    register("tracker", "fake", fake.FakeTracker)
    with pytest.raises(PluginError) as info:
        registry.load_plugin("tracker", "kis_icp")
    assert str(info.value) == "unknown tracker 'kis_icp'; installed: fake, kiss_icp"


def test_unknown_role_lists_roles() -> None:
    with pytest.raises(PluginError, match="unknown role 'trackr'; roles: preprocessor, "):
        registry.load_plugin("trackr", "fake")


def test_a_class_missing_an_operation_is_refused_with_a_clear_message(register: Register) -> None:
    class NoLoadTracker(GoodTracker):
        operations = ("track", "reset")

    register("tracker", "noload", NoLoadTracker)
    with pytest.raises(PluginError) as info:
        registry.load_plugin("tracker", "noload")
    message = str(info.value)
    assert "tracker plugin 'noload'" in message
    assert "does not declare required operations: load_local_map" in message
    listed = {i.name: i for i in registry.discover(["tracker"])}["noload"]
    assert not listed.imports and "load_local_map" in listed.error


def test_a_declared_operation_without_its_method_is_refused(register: Register) -> None:
    class Declares(GoodTracker):
        operations = ("track", "reset", "load_local_map", "warp")

    register("tracker", "declares", Declares)
    with pytest.raises(PluginError, match="has no method 'warp'"):
        registry.load_plugin("tracker", "declares")


@pytest.mark.parametrize(
    ("flags", "expected"),
    [
        ({"able_to_track": 0}, "flag 'able_to_track' has initial value 0, not a bool"),
        ({"not": False}, "flag 'not' is not a valid flag name"),
        ({"odometry ok": True}, "flag 'odometry ok' is not a valid flag name"),
        (["able_to_track"], "'flags' must be a mapping"),
    ],
)
def test_bad_flag_declarations_are_refused(register: Register, flags, expected: str) -> None:
    bad = type("BadFlags", (GoodTracker,), {"flags": flags})
    register("tracker", "badflags", bad)
    with pytest.raises(PluginError, match=expected):
        registry.load_plugin("tracker", "badflags")


def test_wrong_role_and_missing_params_are_refused(register: Register) -> None:
    bad = type("Mislabelled", (GoodTracker,), {"role": "loop_detector", "Params": dict})
    register("tracker", "mislabelled", bad)
    with pytest.raises(PluginError) as info:
        registry.load_plugin("tracker", "mislabelled")
    assert "declares role 'loop_detector', expected 'tracker'" in str(info.value)
    assert "'Params' must be a pydantic BaseModel subclass" in str(info.value)


def test_import_errors_are_recorded_by_discover_and_raised_by_load(register: Register) -> None:
    register("tracker", "ghost", value="slamrt_no_such_module:Tracker")
    listed = {i.name: i for i in registry.discover(["tracker"])}["ghost"]
    assert not listed.imports
    assert "ModuleNotFoundError" in listed.error
    with pytest.raises(PluginError, match="'ghost' .* does not import: ModuleNotFoundError"):
        registry.load_plugin("tracker", "ghost")


def test_a_name_registered_twice_is_refused(register: Register) -> None:
    register("tracker", "twice", GoodTracker)
    register("tracker", "twice", fake.FakeTracker)
    with pytest.raises(PluginError, match="registered more than once"):
        registry.load_plugin("tracker", "twice")


def test_data_sources_are_checked_against_their_protocol(register: Register) -> None:
    class NotASource:
        name = "nothing"

    register("data_source", "nothing", NotASource)
    with pytest.raises(PluginError, match="has no 'Params'; has no method 'sniff'"):
        registry.load_data_source("nothing")


@pytest.mark.parametrize("role", ROLES)
def test_each_protocol_declares_exactly_its_roles_operations(role: str) -> None:
    protocol = ROLE_PROTOCOLS[role]
    methods = {n for n, v in vars(protocol).items() if callable(v) and not n.startswith("_")}
    assert methods == set(ROLE_OPERATIONS[role])
    assert Component in protocol.__mro__
    assert set(Component.__annotations__) == {"role", "operations", "flags", "Params"}
