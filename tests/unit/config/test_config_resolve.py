"""Resolving a config for the data's dimension: the None defaults filled in as the components
fill them in, nested parameter models included, values given in the file kept."""

from __future__ import annotations

import tomllib

import pytest
from pydantic import BaseModel
from slamrt_plugins.map_merger.local_maps import MapMergerParams
from slamrt_plugins.tracker.gicp3d import AutoTrackerParams
from slamrt_plugins.tracker.kiss_icp import KissIcpTracker, KissTrackerParams

from slamrt.config import (
    DimensionDefaults,
    config_to_toml,
    default_config,
    parse_config,
    resolve_for_dimension,
    resolve_params,
)


@pytest.mark.parametrize("dimension", [2, 3])
def test_the_tracker_and_merger_defaults_are_those_the_components_use(dimension) -> None:
    config = resolve_for_dimension(default_config(), dimension)
    auto = config.component("tracker").params
    assert isinstance(auto, AutoTrackerParams)  # kiss_icp on 2D data (gicp on 3D)
    tracker = auto.planar
    assert isinstance(tracker, KissTrackerParams)
    kiss = KissIcpTracker(KissTrackerParams()).kiss_config(dimension)
    assert tracker.voxel_size == kiss.mapping.voxel_size
    assert tracker.max_range == kiss.data.max_range
    merger = config.component("map_merger").params
    assert isinstance(merger, MapMergerParams)
    unset = MapMergerParams()
    assert merger.distance == unset.distance_for(dimension)
    assert merger.rotation_deg == unset.rotation_deg_for(dimension)
    assert merger.voxel_size == unset.voxel_size_for(dimension)
    expected = (0.1, 30.0, 3.0, 60.0, 0.05) if dimension == 2 else (1.0, 100.0, 10.0, 90.0, 0.5)
    got = (tracker.voxel_size, tracker.max_range, merger.distance, merger.rotation_deg)
    assert (*got, merger.voxel_size) == expected


def test_values_given_in_the_file_are_kept() -> None:
    text = (
        '[components.tracker]\nplugin = "kiss_icp"\nvoxel_size = 0.3\n'
        "[components.map_merger]\ndistance = 5.0\n"
    )
    config = resolve_for_dimension(parse_config(text), 2)
    tracker, merger = config.component("tracker").params, config.component("map_merger").params
    assert isinstance(tracker, KissTrackerParams) and isinstance(merger, MapMergerParams)
    assert (tracker.voxel_size, tracker.max_range, merger.distance) == (0.3, 30.0, 5.0)


def test_the_resolved_config_is_written_and_reads_back_equal() -> None:
    config = resolve_for_dimension(default_config(), 3)
    text = config_to_toml(config)
    tracker = tomllib.loads(text)["components"]["tracker"]["planar"]
    assert tracker["voxel_size"] == 1.0 and tracker["max_range"] == 100.0
    assert parse_config(text) == config


class _Inner(BaseModel):
    radius: float | None = None

    def for_dimension(self, dimension: int) -> _Inner:
        return self.model_copy(update={"radius": self.radius or float(dimension)})


class _Outer(BaseModel):
    inner: _Inner = _Inner()
    name: str = "x"


def test_nested_models_are_resolved() -> None:
    assert isinstance(_Inner(), DimensionDefaults)
    assert not isinstance(_Outer(), DimensionDefaults)
    resolved = resolve_params(_Outer(), 3)
    assert isinstance(resolved, _Outer) and resolved.inner.radius == 3.0
    kept = resolve_params(_Outer(inner=_Inner(radius=0.5)), 2)
    assert isinstance(kept, _Outer) and kept.inner.radius == 0.5


def test_the_keys_left_none_are_listed_in_the_written_file() -> None:
    config = parse_config('[components.relocalizer]\nplugin = "global2d"\n')
    assert config.component("relocalizer").params.model_dump()["max_map_conflict"] is None
    text = config_to_toml(resolve_for_dimension(config, 2))
    assert "#   components.relocalizer.max_map_conflict\n" in text
    assert "max_map_conflict =" not in text
    assert parse_config(text) == resolve_for_dimension(config, 2)
