"""Loop closing and relocalization plugins that pick the planar or the 3D component by data.

A config is resolved before the data is opened, so a default plugin cannot depend on the
data's dimension; these wrappers can. Each is built with the run's context, whose atlas
already has the data's dimension (:meth:`slamrt.session.Session.open` makes the atlas before
the components), and builds its inner component then (or on its first call, when the context
has no atlas yet): the planar one for 2D atlases, the 3D one otherwise, each with its own
parameter table:

=================  ==========================================  ==========================
role               2D (``planar``)                             3D (``lidar``)
=================  ==========================================  ==========================
loop_detector      ``grid2d`` (GridLoopDetector2D)             ``map_closures``
loop_validator     ``consensus`` (ConsensusLoopValidator)      ConsensusLoopValidator3D
relocalizer        ``global2d`` (GlobalRelocalizer2D)          ``map_closures``
=================  ==========================================  ==========================

in TOML::

    [components.loop_detector]
    plugin = "auto"
    [components.loop_detector.lidar]
    density_map_resolution = 0.05

Operations and flags are the inner component's (the same for both); other attributes
(``stats``, ``accepted``, ``left``, ...) are read through to it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

from pydantic import BaseModel, ConfigDict, Field

from slamrt_plugins.loops.detector_2d import GridLoopDetector2D, LoopDetector2DParams
from slamrt_plugins.loops.detector_3d import LoopDetector3DParams, MapClosuresLoopDetector
from slamrt_plugins.loops.validator import ConsensusLoopValidator, LoopValidatorParams
from slamrt_plugins.loops.validator_3d import ConsensusLoopValidator3D, LoopValidator3DParams
from slamrt_plugins.relocalizer.lidar3d import MapClosuresRelocalizer, Relocalizer3DParams
from slamrt_plugins.relocalizer.planar import GlobalRelocalizer2D, Relocalizer2DParams


class _ByDimension:
    """Builds and forwards to the planar or the 3D component (see the module docstring)."""

    planar_class: ClassVar[type]
    lidar_class: ClassVar[type]

    def __init__(self, params: Any, context: Any = None) -> None:
        self.params = params
        self._context = context
        self._inner: Any = None
        atlas = getattr(context, "atlas", None)
        if atlas is not None:
            self._build(atlas.dimension)

    def _build(self, dimension: int) -> Any:
        if dimension == 2:
            self._inner = self.planar_class(self.params.planar, self._context)
        else:
            self._inner = self.lidar_class(self.params.lidar, self._context)
        return self._inner

    def inner(self, ctx: Any = None) -> Any:
        """The component in use (built from ``ctx``'s atlas if not yet)."""
        if self._inner is None:
            atlas = getattr(ctx, "atlas", None)
            self._build(getattr(atlas, "dimension", 3))
        return self._inner

    def __getattr__(self, name: str) -> Any:
        inner = self.__dict__.get("_inner")
        if inner is None or name.startswith("__"):
            raise AttributeError(name)
        return getattr(inner, name)


class AutoLoopDetectorParams(BaseModel):
    """Parameters of the ``auto`` loop detector: one table per dimension."""

    model_config = ConfigDict(extra="forbid")

    planar: LoopDetector2DParams = Field(
        default_factory=LoopDetector2DParams, description="2D data: the grid2d detector's."
    )
    lidar: LoopDetector3DParams = Field(
        default_factory=LoopDetector3DParams, description="3D data: the map_closures detector's."
    )


class AutoLoopDetector(_ByDimension):
    """``grid2d`` on 2D data, ``map_closures`` on 3D data."""

    role: ClassVar[str] = "loop_detector"
    operations: ClassVar[tuple[str, ...]] = ("detect",)
    flags: ClassVar[Mapping[str, bool]] = {}
    Params: ClassVar[type[BaseModel]] = AutoLoopDetectorParams
    planar_class = GridLoopDetector2D
    lidar_class = MapClosuresLoopDetector

    def detect(self, ctx: Any) -> Any:
        """The inner detector's ``detect``."""
        return self.inner(ctx).detect(ctx)


class AutoLoopValidatorParams(BaseModel):
    """Parameters of the ``auto`` loop validator: one table per dimension."""

    model_config = ConfigDict(extra="forbid")

    planar: LoopValidatorParams = Field(
        default_factory=LoopValidatorParams, description="2D data: the consensus validator's."
    )
    lidar: LoopValidator3DParams = Field(
        default_factory=LoopValidator3DParams, description="3D data: the 3D consensus validator's."
    )


class AutoLoopValidator(_ByDimension):
    """The planar consensus validator on 2D data, the 3D one on 3D data."""

    role: ClassVar[str] = "loop_validator"
    operations: ClassVar[tuple[str, ...]] = ("validate", "reset")
    flags: ClassVar[Mapping[str, bool]] = {"able_to_localize": False}
    Params: ClassVar[type[BaseModel]] = AutoLoopValidatorParams
    planar_class = ConsensusLoopValidator
    lidar_class = ConsensusLoopValidator3D

    def validate(self, ctx: Any) -> Any:
        """The inner validator's ``validate``."""
        return self.inner(ctx).validate(ctx)

    def reset(self, ctx: Any) -> Any:
        """The inner validator's ``reset``."""
        return self.inner(ctx).reset(ctx)


class AutoRelocalizerParams(BaseModel):
    """Parameters of the ``auto`` relocalizer: one table per dimension."""

    model_config = ConfigDict(extra="forbid")

    planar: Relocalizer2DParams = Field(
        default_factory=Relocalizer2DParams, description="2D data: the global2d relocalizer's."
    )
    lidar: Relocalizer3DParams = Field(
        default_factory=Relocalizer3DParams, description="3D data: the map_closures relocalizer's."
    )


class AutoRelocalizer(_ByDimension):
    """``global2d`` on 2D data, ``map_closures`` on 3D data."""

    role: ClassVar[str] = "relocalizer"
    operations: ClassVar[tuple[str, ...]] = ("relocalize", "reset")
    flags: ClassVar[Mapping[str, bool]] = {"able_to_relocalize": False}
    Params: ClassVar[type[BaseModel]] = AutoRelocalizerParams
    planar_class = GlobalRelocalizer2D
    lidar_class = MapClosuresRelocalizer

    def relocalize(self, ctx: Any) -> Any:
        """The inner relocalizer's ``relocalize``."""
        return self.inner(ctx).relocalize(ctx)

    def reset(self, ctx: Any) -> Any:
        """The inner relocalizer's ``reset``."""
        return self.inner(ctx).reset(ctx)
