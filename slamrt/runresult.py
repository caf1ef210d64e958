"""What a run produced (:class:`RunResult`), and the timing of its component calls."""

from __future__ import annotations

import time
from collections import defaultdict
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from slamrt.atlas import Atlas
from slamrt.components.componentset import ComponentBindings, ComponentSet
from slamrt.components.context import SlamContext
from slamrt.errors import SlamrtError


class TimedComponents:
    """Wraps a ``ComponentSet`` to add up the seconds spent in each ``role.operation``."""

    def __init__(self, components: ComponentSet) -> None:
        self.components = components
        self.seconds: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)

    def bindings(self) -> ComponentBindings:
        """The wrapped set's bindings."""
        return self.components.bindings()

    def component(self, role: str) -> Any:
        """The wrapped set's component of ``role``."""
        return self.components.component(role)

    def call(self, name: str, ctx: SlamContext) -> Mapping[str, bool]:
        """Call ``name`` on the wrapped set and time it."""
        start = time.perf_counter()
        try:
            return self.components.call(name, ctx)
        finally:
            self.seconds[name] += time.perf_counter() - start
            self.calls[name] += 1


@dataclass
class RunResult:
    """What a run produced.

    Attributes:
        output_dir: the results folder.
        frames: measurements delivered.
        wall_time: seconds from the chart's start to the end of the run.
        states: the states entered, in the order of their first entry.
        outputs: every file written, by file name (``trajectory.tum``, ``trace.jsonl``,
            ``config.toml``, ``atlas``, ...).
        interrupted: whether the run was stopped before the end of the data.
        error: the failure that ended the run, or None.
        atlas: the atlas at the end of the run (saved or not).
    """

    output_dir: Path
    frames: int
    wall_time: float
    states: list[str]
    outputs: dict[str, Path] = field(default_factory=dict)
    interrupted: bool = False
    error: SlamrtError | None = None
    atlas: Atlas | None = None

    @property
    def fps(self) -> float:
        """Measurements per second of wall time."""
        return self.frames / self.wall_time if self.wall_time > 0 else 0.0
