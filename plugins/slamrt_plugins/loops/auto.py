"""The ``auto`` loop detector and loop validator: the planar or the 3D one, by the data.

Each is a :class:`slamrt_plugins.by_dimension.ByDimension` (built with the run's context, it
builds the inner component for the atlas's dimension, each with its own parameter table):

=================  ==========================================  ==========================
role               2D (``planar``)                             3D (``lidar``)
=================  ==========================================  ==========================
loop_detector      ``grid2d`` (GridLoopDetector2D)             ``map_closures``
loop_validator     ``consensus`` (ConsensusLoopValidator)      ``consensus3d``
=================  ==========================================  ==========================

in TOML::

    [components.loop_detector]
    plugin = "auto"
    [components.loop_detector.lidar]
    density_map_resolution = 0.05

The ``auto`` relocalizer is :mod:`slamrt_plugins.relocalizer.auto`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

from pydantic import BaseModel, ConfigDict, Field

from slamrt.components.context import SlamContext
from slamrt.config.types import ParamsModel
from slamrt_plugins.by_dimension import ByDimension
from slamrt_plugins.loops.detector_2d import GridLoopDetector2D, LoopDetector2DParams
from slamrt_plugins.loops.detector_3d import LoopDetector3DParams, MapClosuresLoopDetector
from slamrt_plugins.loops.validator import ConsensusLoopValidator, LoopValidatorParams
from slamrt_plugins.loops.validator_3d import ConsensusLoopValidator3D, LoopValidator3DParams


class AutoLoopDetectorParams(ParamsModel):
    """Parameters of the ``auto`` loop detector: one table per dimension."""

    model_config = ConfigDict(extra="forbid")

    planar: LoopDetector2DParams = Field(
        default_factory=LoopDetector2DParams, description="2D data: the grid2d detector's."
    )
    lidar: LoopDetector3DParams = Field(
        default_factory=LoopDetector3DParams, description="3D data: the map_closures detector's."
    )


class AutoLoopDetector(ByDimension):
    """``grid2d`` on 2D data, ``map_closures`` on 3D data."""

    role: ClassVar[str] = "loop_detector"
    operations: ClassVar[tuple[str, ...]] = ("detect",)
    flags: ClassVar[Mapping[str, bool]] = {}
    Params: ClassVar[type[BaseModel]] = AutoLoopDetectorParams
    planar_class = GridLoopDetector2D
    lidar_class = MapClosuresLoopDetector

    def detect(self, ctx: SlamContext) -> Any:
        """The inner detector's ``detect``."""
        return self.inner(ctx).detect(ctx)


class AutoLoopValidatorParams(ParamsModel):
    """Parameters of the ``auto`` loop validator: one table per dimension."""

    model_config = ConfigDict(extra="forbid")

    planar: LoopValidatorParams = Field(
        default_factory=LoopValidatorParams, description="2D data: the consensus validator's."
    )
    lidar: LoopValidator3DParams = Field(
        default_factory=LoopValidator3DParams, description="3D data: the 3D consensus validator's."
    )


class AutoLoopValidator(ByDimension):
    """The planar consensus validator on 2D data, the 3D one on 3D data."""

    role: ClassVar[str] = "loop_validator"
    operations: ClassVar[tuple[str, ...]] = ("validate", "reset")
    flags: ClassVar[Mapping[str, bool]] = {"able_to_localize": False}
    Params: ClassVar[type[BaseModel]] = AutoLoopValidatorParams
    planar_class = ConsensusLoopValidator
    lidar_class = ConsensusLoopValidator3D

    def validate(self, ctx: SlamContext) -> Any:
        """The inner validator's ``validate``."""
        return self.inner(ctx).validate(ctx)

    def reset(self, ctx: SlamContext) -> Any:
        """The inner validator's ``reset``."""
        return self.inner(ctx).reset(ctx)
