"""The component roles of the paper's Table I as typed interfaces (``Protocol``s).

A component is a class registered under the entry-point group ``slamrt.<role>``. It declares, as
class attributes, its ``role``, the ``operations`` a chart may call (``role.operation``), the
``flags`` it reports with their initial values, and a pydantic ``Params`` model of its
parameters. It is constructed as ``Class(params, context)`` and every operation has the
signature ``(self, ctx: SlamContext) -> Mapping[str, bool] | None``: the mapping holds updates
of the flags the component declares, None means "no change". Components hand each other the
typed records of ``ctx.board`` (:mod:`slamrt.components.board`); each role's Protocol below
says which it reads and writes, and ``docs/plugins.md`` shows how to write one.

Data sources (group ``slamrt.data_source``) follow the smaller ``DataSource`` protocol.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, runtime_checkable

if TYPE_CHECKING:  # annotations only: the chart checker imports this module and stays light
    from pathlib import Path

    from pydantic import BaseModel

    from slamrt.components.context import SlamContext
    from slamrt.measurement import Measurement

#: What an operation returns: flag updates (only the component's declared flags) or None.
FlagUpdates = Mapping[str, bool] | None

#: Every role, in the order of the paper's Table I.
ROLES: tuple[str, ...] = (
    "preprocessor",
    "initializer",
    "tracker",
    "map_merger",
    "loop_detector",
    "loop_validator",
    "relocalizer",
    "global_optimizer",
    "map_repair",
    "map_store",
)

#: The operations each role must offer (a plugin may declare more).
ROLE_OPERATIONS: Mapping[str, tuple[str, ...]] = MappingProxyType(
    {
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
)

#: Operations a role's plugin may offer beyond the required ones, with a documented meaning
#: (``docs/plugins.md``): a shipped chart may call them (the map store's read-only operations of
#: ``statecharts/localization.scxml``), so chart checks without a configuration know them; a run
#: checks them against its configured plugins like any operation.
ROLE_OPTIONAL_OPERATIONS: Mapping[str, tuple[str, ...]] = MappingProxyType(
    {
        "map_store": ("load_read_only", "release", "localize", "follow"),
        "global_optimizer": ("check",),
    }
)

#: The standard flag each role reports by convention (informative; not enforced).
ROLE_FLAGS: Mapping[str, tuple[str, ...]] = MappingProxyType(
    {
        "preprocessor": (),
        "initializer": ("initialized",),
        "tracker": ("able_to_track",),
        "map_merger": (),
        "loop_detector": (),
        "loop_validator": ("able_to_localize",),
        "relocalizer": ("able_to_relocalize",),
        "global_optimizer": ("consistent_map",),
        "map_repair": ("repaired",),
        "map_store": (),
    }
)


class Component(Protocol):
    """What every component class declares, whatever its role.

    ``Class(params, context)`` builds it: ``params`` is an instance of its ``Params`` model,
    ``context`` the run's ``SlamContext`` (every operation receives it again).
    """

    role: ClassVar[str]
    operations: ClassVar[tuple[str, ...]]
    flags: ClassVar[Mapping[str, bool]]
    Params: ClassVar[type[BaseModel]]

    def __init__(self, params: BaseModel, context: SlamContext) -> None: ...


@runtime_checkable
class Preprocessor(Component, Protocol):
    """Cleans a raw measurement; ``process`` replaces ``ctx.measurement`` and writes
    ``board.preprocess`` (a ``PreprocessReport``). Called by the engine before each measurement;
    may read ``board.tracking`` (the previous frame's result)."""

    def process(self, ctx: SlamContext) -> FlagUpdates: ...


@runtime_checkable
class Initializer(Component, Protocol):
    """Aggregates data until the system can start; reports ``initialized``."""

    def initialize(self, ctx: SlamContext) -> FlagUpdates: ...
    def reset(self, ctx: SlamContext) -> FlagUpdates: ...


@runtime_checkable
class Tracker(Component, Protocol):
    """Pose of the robot in the current local map; reports ``able_to_track``.

    ``track`` writes ``board.tracking`` (a ``TrackingResult``) on every call; ``reset`` starts a
    new frame; ``load_local_map`` continues in the frame of ``board.handover`` (a
    ``MapHandover``) and raises when there is none.
    """

    def track(self, ctx: SlamContext) -> FlagUpdates: ...
    def reset(self, ctx: SlamContext) -> FlagUpdates: ...
    def load_local_map(self, ctx: SlamContext) -> FlagUpdates: ...


@runtime_checkable
class MapMerger(Component, Protocol):
    """Integrates a tracked measurement into the local map; starts new local maps.

    ``merge`` reads ``board.tracking`` (and ``board.localized`` when mapping resumes in a loaded
    frame) and grows ``ctx.atlas``; ``new_map`` starts a new, unconnected map.
    """

    def merge(self, ctx: SlamContext) -> FlagUpdates: ...
    def new_map(self, ctx: SlamContext) -> FlagUpdates: ...


@runtime_checkable
class LoopDetector(Component, Protocol):
    """Closure candidates between the current and earlier local maps: ``detect`` writes
    ``board.closure_candidates`` (``ClosureCandidate``s, an empty list when none) on every call."""

    def detect(self, ctx: SlamContext) -> FlagUpdates: ...


@runtime_checkable
class LoopValidator(Component, Protocol):
    """Accepts or rejects candidates by consensus of a pool; reports ``able_to_localize``.

    Reads ``board.closure_candidates``; on acceptance writes ``board.accepted`` (an
    ``AcceptedClosures`` of kind ``EdgeKind.LOOP``) and ``board.handover``. While localized it
    reads ``board.tracking`` and writes ``board.localized`` (a ``LocalizedPose``).
    """

    def validate(self, ctx: SlamContext) -> FlagUpdates: ...
    def reset(self, ctx: SlamContext) -> FlagUpdates: ...


@runtime_checkable
class Relocalizer(Component, Protocol):
    """Global localization against earlier, unmerged maps; reports ``able_to_relocalize``.

    Writes ``board.relocalization`` (a ``RelocalizationStatus``) on every call; on success
    ``board.accepted`` (kind ``EdgeKind.RELOCALIZATION``) and ``board.handover``, and empties
    ``board.closure_candidates``; while ``board.accepted`` is not None a pool is pending and the
    hand-over waits. Reads ``board.tracking`` (its ``gap`` is a prior).
    """

    def relocalize(self, ctx: SlamContext) -> FlagUpdates: ...
    def reset(self, ctx: SlamContext) -> FlagUpdates: ...


@runtime_checkable
class GlobalOptimizer(Component, Protocol):
    """Optimizes the pose graph and checks its residuals; reports ``consistent_map``.

    ``optimize`` takes ``board.take_accepted()`` and inserts its closures as one pool (maps it
    merges are recorded in ``board.merges``), then writes ``board.consistency`` (a
    ``ConsistencyReport``); it may read ``board.tracking``, ``board.localized`` and
    ``board.repair``.
    """

    def optimize(self, ctx: SlamContext) -> FlagUpdates: ...
    def refine(self, ctx: SlamContext) -> FlagUpdates: ...


@runtime_checkable
class MapRepair(Component, Protocol):
    """Finds and removes the closure pool that corrupted the map; reports ``repaired``.

    Reads ``board.consistency`` and ``board.merges``; writes ``board.repair`` (a
    ``RepairReport``) on every call.
    """

    def repair(self, ctx: SlamContext) -> FlagUpdates: ...


@runtime_checkable
class MapStore(Component, Protocol):
    """Saves and loads the atlas (maps, graph, config, trace)."""

    def load(self, ctx: SlamContext) -> FlagUpdates: ...
    def save(self, ctx: SlamContext) -> FlagUpdates: ...
    def checkpoint(self, ctx: SlamContext) -> FlagUpdates: ...


#: role -> its Protocol.
ROLE_PROTOCOLS: Mapping[str, type] = MappingProxyType(
    {
        "preprocessor": Preprocessor,
        "initializer": Initializer,
        "tracker": Tracker,
        "map_merger": MapMerger,
        "loop_detector": LoopDetector,
        "loop_validator": LoopValidator,
        "relocalizer": Relocalizer,
        "global_optimizer": GlobalOptimizer,
        "map_repair": MapRepair,
        "map_store": MapStore,
    }
)

#: Entry-point group of data sources.
DATA_SOURCE_GROUP = "slamrt.data_source"


@runtime_checkable
class DataSource(Protocol):
    """A reader of one kind of recorded data (group ``slamrt.data_source``).

    The registered class is the reader: ``Class(path, params)`` opens ``path`` (a file or a
    folder) with reader parameters validated by its ``Params`` model, and iterating the
    instance yields the measurements in order (``slamrt.io.sources.open_source`` does this).
    ``sniff`` is a classmethod saying, cheaply (suffix, first bytes), whether a path is of this
    kind. Optional: ``suffixes`` (the file suffixes it reads), ``dimension`` (2 or 3), and
    ``ground_truth()`` returning ground truth for evaluation only: it never enters a
    measurement and never reaches a component.

    Attributes:
        name: short name used on the command line and in configs (``carmen``, ``kitti``).
        Params: pydantic model of the reader's parameters.
    """

    name: ClassVar[str]
    Params: ClassVar[type[BaseModel]]

    def __init__(self, path: str | Path, params: Mapping[str, Any] | None = None) -> None: ...

    @classmethod
    def sniff(cls, path: Path) -> bool: ...

    def __iter__(self) -> Iterator[Measurement]: ...
