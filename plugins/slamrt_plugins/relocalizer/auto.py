"""The ``auto`` relocalizer: ``global2d`` on 2D data, ``map_closures`` on 3D data.

A :class:`slamrt_plugins.by_dimension.ByDimension` (built with the run's context, it builds
the inner relocalizer for the atlas's dimension), parameters in a ``planar`` and a ``lidar``
table::

    [components.relocalizer]
    plugin = "auto"
    [components.relocalizer.planar]
    query_maps = 3
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

from pydantic import BaseModel, ConfigDict, Field

from slamrt.components.context import SlamContext
from slamrt.config.types import ParamsModel
from slamrt_plugins.by_dimension import ByDimension
from slamrt_plugins.relocalizer.lidar3d import MapClosuresRelocalizer, Relocalizer3DParams
from slamrt_plugins.relocalizer.planar import GlobalRelocalizer2D
from slamrt_plugins.relocalizer.planar_params import Relocalizer2DParams


class AutoRelocalizerParams(ParamsModel):
    """Parameters of the ``auto`` relocalizer: one table per dimension."""

    model_config = ConfigDict(extra="forbid")

    planar: Relocalizer2DParams = Field(
        default_factory=Relocalizer2DParams, description="2D data: the global2d relocalizer's."
    )
    lidar: Relocalizer3DParams = Field(
        default_factory=Relocalizer3DParams, description="3D data: the map_closures relocalizer's."
    )


class AutoRelocalizer(ByDimension):
    """``global2d`` on 2D data, ``map_closures`` on 3D data."""

    role: ClassVar[str] = "relocalizer"
    operations: ClassVar[tuple[str, ...]] = ("relocalize", "reset")
    flags: ClassVar[Mapping[str, bool]] = {"able_to_relocalize": False}
    Params: ClassVar[type[BaseModel]] = AutoRelocalizerParams
    planar_class = GlobalRelocalizer2D
    lidar_class = MapClosuresRelocalizer

    def relocalize(self, ctx: SlamContext) -> Any:
        """The inner relocalizer's ``relocalize``."""
        return self.inner(ctx).relocalize(ctx)

    def reset(self, ctx: SlamContext) -> Any:
        """The inner relocalizer's ``reset``."""
        return self.inner(ctx).reset(ctx)
