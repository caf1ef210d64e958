"""The built-in initializer: waits for the first measurements a tracker can start from.

A laser needs no structure-from-motion, but it does need scans worth tracking: after a power-on
in the dark, or with a sensor still spinning up, the first frames are empty or have a handful of
returns. The initializer sets ``initialized`` once ``frames`` consecutive measurements each have
at least ``min_points`` points spread over at least ``min_extent`` metres.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from slamrt.components.context import SlamContext
from slamrt.config.types import ParamsModel


class InitializerParams(ParamsModel):
    """Parameters of the ``points`` initializer."""

    model_config = ConfigDict(extra="forbid")

    min_points: int = Field(30, ge=1, description="Points a measurement needs to count as valid.")
    min_extent: float = Field(
        0.5, ge=0.0, description="Metres the valid points must span (bounding-box diagonal)."
    )
    frames: int = Field(1, ge=1, description="Consecutive valid measurements needed to start.")


class PointsInitializer:
    """Reports ``initialized`` after enough consecutive measurements with enough structure."""

    role: ClassVar[str] = "initializer"
    operations: ClassVar[tuple[str, ...]] = ("initialize", "reset")
    flags: ClassVar[Mapping[str, bool]] = {"initialized": False}
    Params: ClassVar[type[BaseModel]] = InitializerParams

    def __init__(self, params: InitializerParams, context: SlamContext | None = None) -> None:
        self.params = params
        self._valid_run = 0

    def initialize(self, ctx: SlamContext) -> Mapping[str, bool]:
        """Count this measurement towards the start; report whether the system can start."""
        measurement = ctx.measurement
        if measurement is not None and self._is_valid(measurement.points):
            self._valid_run += 1
        else:
            self._valid_run = 0
        return {"initialized": self._valid_run >= self.params.frames}

    def reset(self, ctx: SlamContext) -> Mapping[str, bool]:
        """Forget what was seen; the system must initialize again."""
        self._valid_run = 0
        return {"initialized": False}

    def _is_valid(self, points: np.ndarray) -> bool:
        finite = points[np.isfinite(points).all(axis=1)] if len(points) else points
        if len(finite) < self.params.min_points:
            return False
        extent = float(np.linalg.norm(finite.max(axis=0) - finite.min(axis=0)))
        return extent >= self.params.min_extent
