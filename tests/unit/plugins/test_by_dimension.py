"""Choosing by the data's dimension: the helpers and the ``auto`` plugins' base."""

from types import SimpleNamespace
from typing import Any, ClassVar

import pytest
from slamrt_plugins.by_dimension import ByDimension, by_dimension, is_planar

from slamrt.atlas import Atlas


def test_only_dimension_two_is_planar() -> None:
    assert is_planar(2)
    assert not is_planar(3) and not is_planar(6)
    assert by_dimension(2, "laser", "lidar") == "laser"
    assert by_dimension(3, "laser", "lidar") == "lidar"


class _Inner:
    def __init__(self, params: Any, context: Any) -> None:
        self.params, self.context, self.stats = params, context, {"built": True}


class _Planar(_Inner):
    pass


class _Lidar(_Inner):
    pass


class _Picker(ByDimension):
    planar_class: ClassVar[type] = _Planar
    lidar_class: ClassVar[type] = _Lidar


def test_the_inner_component_follows_the_atlas_and_gets_its_table() -> None:
    params = SimpleNamespace(planar="planar table", lidar="lidar table")
    for dimension, cls, table in ((2, _Planar, "planar table"), (3, _Lidar, "lidar table")):
        ctx = SimpleNamespace(atlas=Atlas(dimension=dimension))
        picker = _Picker(params, ctx)
        inner = picker.inner()
        assert type(inner) is cls and inner.params == table and inner.context is ctx
        assert picker.stats == {"built": True}  # other attributes read through


def test_without_an_atlas_the_component_is_built_on_first_use() -> None:
    params = SimpleNamespace(planar="p", lidar="l")
    picker = _Picker(params, None)
    with pytest.raises(AttributeError):
        _ = picker.stats  # nothing built yet
    assert type(picker.inner(SimpleNamespace(atlas=Atlas(dimension=2)))) is _Planar
    assert type(_Picker(params, None).inner(None)) is _Lidar  # no atlas at all: 3D
