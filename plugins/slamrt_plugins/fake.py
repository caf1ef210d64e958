"""Fake components: one plugin named ``fake`` for every role, doing nothing.

They offer their role's operations, compute nothing and return None, so they never change a
flag: in dry runs the flags come from the script, not from components. They exist so that a
chart can be checked and stepped without any real SLAM code, and as the smallest example of a
component. Each remembers how often each operation ran (``calls``), which tests read.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Mapping
from typing import ClassVar

from pydantic import BaseModel, ConfigDict

from slamrt.components.context import SlamContext
from slamrt.components.roles import ROLE_OPTIONAL_OPERATIONS
from slamrt.config.types import ParamsModel


class FakeParams(ParamsModel):
    """Fakes take no parameters."""

    model_config = ConfigDict(extra="forbid")


class _Fake:
    """Base of the fakes: subclasses name their role and operations, each becomes a no-op."""

    role: ClassVar[str] = ""
    operations: ClassVar[tuple[str, ...]] = ()
    flags: ClassVar[Mapping[str, bool]] = {}
    Params: ClassVar[type[BaseModel]] = FakeParams

    def __init__(self, params: FakeParams, context: SlamContext) -> None:
        self.params = params
        self.calls: Counter[str] = Counter()

    def __init_subclass__(cls, **kwargs: object) -> None:
        super().__init_subclass__(**kwargs)
        for op in cls.operations:
            setattr(cls, op, _counting(op))


def _counting(op: str) -> Callable[[_Fake, SlamContext], None]:
    def operation(self: _Fake, ctx: SlamContext) -> None:
        self.calls[op] += 1
        return None

    operation.__name__ = op
    operation.__qualname__ = op
    operation.__doc__ = f"Fake ``{op}``: counts the call, changes nothing."
    return operation


class FakePreprocessor(_Fake):
    """Passes measurements through unchanged."""

    role = "preprocessor"
    operations = ("process",)


class FakeInitializer(_Fake):
    """Never reports ``initialized`` by itself."""

    role = "initializer"
    operations = ("initialize", "reset")
    flags = {"initialized": False}


class FakeTracker(_Fake):
    """Never reports ``able_to_track`` by itself."""

    role = "tracker"
    operations = ("track", "reset", "load_local_map")
    flags = {"able_to_track": False}


class FakeMapMerger(_Fake):
    """Adds nothing to any map."""

    role = "map_merger"
    operations = ("merge", "new_map")


class FakeLoopDetector(_Fake):
    """Finds no candidates."""

    role = "loop_detector"
    operations = ("detect",)


class FakeLoopValidator(_Fake):
    """Validates nothing."""

    role = "loop_validator"
    operations = ("validate", "reset")
    flags = {"able_to_localize": False}


class FakeRelocalizer(_Fake):
    """Never relocalizes."""

    role = "relocalizer"
    operations = ("relocalize", "reset")
    flags = {"able_to_relocalize": False}


class FakeGlobalOptimizer(_Fake):
    """Optimizes nothing; the map stays as consistent as the script says."""

    role = "global_optimizer"
    operations = ("optimize", "refine", *ROLE_OPTIONAL_OPERATIONS["global_optimizer"])
    flags = {"consistent_map": True}


class FakeMapRepair(_Fake):
    """Repairs nothing."""

    role = "map_repair"
    operations = ("repair",)
    flags = {"repaired": False}


class FakeMapStore(_Fake):
    """Saves and loads nothing."""

    role = "map_store"
    operations = ("load", "save", "checkpoint", *ROLE_OPTIONAL_OPERATIONS["map_store"])
