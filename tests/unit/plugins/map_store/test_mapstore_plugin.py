"""The ``folder`` map_store plugin: load, save and checkpoint through the component interface."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest
from slamrt_plugins.map_store.folder import FolderMapStore, MapStoreParams

from slamrt.atlas import Atlas
from slamrt.components.context import SlamContext
from slamrt.components.registry import check_component_class, load_plugin
from slamrt.config import default_config
from slamrt.errors import MapStoreError
from slamrt.mapstore import MapStore, StoreRunSettings, load_atlas, save_atlas


def _store(**params: object) -> FolderMapStore:
    return FolderMapStore(MapStoreParams.model_validate(params), SlamContext())


def _grow(atlas: Atlas, n: int) -> None:
    for _ in range(n):
        atlas.new_local_map(np.eye(4), np.zeros((3, 3)))


def test_registered_and_fulfils_its_role() -> None:
    cls = load_plugin("map_store", "folder")
    assert cls is FolderMapStore
    assert issubclass(MapStoreParams, StoreRunSettings)  # the run gives it its folders
    check_component_class("map_store", cls, name="folder")
    assert all(f.description for f in MapStoreParams.model_fields.values())


def test_checkpoint_saves_every_n_local_maps(tmp_path: Path) -> None:
    trace = tmp_path / "trace.jsonl"
    trace.write_text("{}\n")
    ctx = SlamContext(atlas=Atlas(dimension=2))
    store = _store(
        output_dir=str(tmp_path / "out"), trace_path=str(trace), checkpoint_every=3, fsync=False
    )
    saved = []
    for _ in range(7):
        _grow(ctx.atlas, 1)
        assert store.checkpoint(ctx) is None
        out = MapStore(tmp_path / "out")
        saved.append(load_atlas(out.folder).counts()["local_maps"] if out.exists() else 0)
    assert saved == [0, 0, 3, 3, 3, 6, 6]
    assert MapStore(tmp_path / "out").read_text("trace") is None  # not in checkpoints
    store.save(ctx)
    assert MapStore(tmp_path / "out").read_text("trace") == "{}\n"
    assert load_atlas(tmp_path / "out").counts()["local_maps"] == 7
    assert store.last_save is not None and store.last_save.local_maps == 7
    assert store.last_save.folder == tmp_path / "out"


def test_save_without_output_dir_does_nothing(tmp_path: Path) -> None:
    store = _store()
    assert store.save(SlamContext(atlas=Atlas())) is None and store.last_save is None


def test_load_replaces_the_atlas_and_starts_a_new_map(tmp_path: Path) -> None:
    saved = Atlas(dimension=2, sensor="laser2d")
    _grow(saved, 4)
    save_atlas(saved, tmp_path)
    ctx = SlamContext(atlas=Atlas(dimension=2))
    store = _store(atlas_dir=str(tmp_path), output_dir=str(tmp_path / "next"), checkpoint_every=2)
    store.load(ctx)
    assert len(ctx.atlas.local_maps) == 4 and ctx.atlas.current_map == 1
    _grow(ctx.atlas, 1)
    store.load(ctx)  # Init entered again after a reset: the session's map stays
    assert len(ctx.atlas.local_maps) == 5
    store.checkpoint(ctx)  # only one new local map since the load: no save yet
    assert not MapStore(tmp_path / "next").exists()


def test_load_nothing_when_no_atlas_dir() -> None:
    ctx = SlamContext(atlas=Atlas())
    before = ctx.atlas
    _store().load(ctx)
    assert ctx.atlas is before


def test_load_refuses_another_dimension(tmp_path: Path) -> None:
    save_atlas(Atlas(dimension=3), tmp_path)
    with pytest.raises(MapStoreError, match="3D but this session is 2D"):
        _store(atlas_dir=str(tmp_path)).load(SlamContext(atlas=Atlas(dimension=2)))


def test_save_stores_the_run_config(tmp_path: Path) -> None:
    config = default_config()
    ctx = SlamContext(atlas=Atlas(), config=config)
    _grow(ctx.atlas, 1)
    _store(output_dir=str(tmp_path), fsync=False).save(ctx)
    text = MapStore(tmp_path).read_text("config")
    assert text is not None and tomllib.loads(text)["chart"] == config.chart
