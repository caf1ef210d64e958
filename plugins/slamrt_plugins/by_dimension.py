"""Choosing by the data's dimension: planar (2D laser) or 3D (LiDAR), in one place.

* :func:`is_planar`: whether an atlas or graph of this dimension holds planar data (2; any
  other dimension is treated as 3D);
* :func:`by_dimension`: one of two values (a component class, a parameter, a default) for a
  dimension;
* :class:`ByDimension`: the base of the ``auto`` plugins, which build and forward to the planar
  or the 3D component of their role.

A config is resolved before the data is opened, so a default plugin cannot depend on the
data's dimension; a :class:`ByDimension` plugin can. It is built with the run's context, whose
atlas already has the data's dimension (:meth:`slamrt.session.Session.open` makes the atlas
before the components), and builds its inner component then, or on its first call when the
context has no atlas yet (a context without an atlas counts as 3D): the planar one for 2D
atlases, the 3D one otherwise, each from its own parameter table (``planar`` and ``lidar``
of the plugin's parameters). Operations and flags are the inner component's (the same for
both); other attributes (``stats``, ``accepted``, ``left``, ...) are read through to it.
"""

from __future__ import annotations

from typing import Any, ClassVar, TypeVar

from slamrt.components.context import SlamContext

PLANAR = 2  # the dimension of planar (laser) data

T = TypeVar("T")


def is_planar(dimension: int) -> bool:
    """Whether data of ``dimension`` is planar (2D); every other dimension is 3D."""
    return dimension == PLANAR


def by_dimension(dimension: int, planar: T, lidar: T) -> T:
    """``planar`` for planar data, ``lidar`` for 3D data."""
    return planar if is_planar(dimension) else lidar


class ByDimension:
    """Builds and forwards to the planar or the 3D component (see the module docstring).

    Subclasses name the two classes; their ``Params`` have a ``planar`` and a ``lidar`` table.
    """

    planar_class: ClassVar[type]
    lidar_class: ClassVar[type]

    def __init__(self, params: Any, context: SlamContext | None = None) -> None:
        self.params = params
        self._context = context
        self._inner: Any = None
        atlas = getattr(context, "atlas", None)
        if atlas is not None:
            self._build(atlas.dimension)

    def _build(self, dimension: int) -> Any:
        cls = by_dimension(dimension, self.planar_class, self.lidar_class)
        table = by_dimension(dimension, self.params.planar, self.params.lidar)
        self._inner = cls(table, self._context)
        return self._inner

    def inner(self, ctx: SlamContext | None = None) -> Any:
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
