"""Map store: round trip, versioning, refusal of truncated or tampered stores."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from slamrt.atlas import Atlas
from slamrt.errors import MapStoreError
from slamrt.mapstore import MANIFEST, MapStore, load_atlas, read_manifest, save_atlas
from slamrt.posegraph.graph import Edge, EdgeKind


def random_atlas(local_maps: int = 6, *, dimension: int = 2, seed: int = 0) -> Atlas:
    """An atlas with two maps, odometry chains, one loop pool and a trajectory."""
    rng = np.random.default_rng(seed)
    atlas = Atlas(dimension=dimension, sensor="laser2d" if dimension == 2 else "lidar3d")
    dof = 3 if dimension == 2 else 6
    previous = None
    for i in range(local_maps):
        if i == local_maps // 2:
            atlas.start_new_map()
            previous = None
        pose = np.eye(4)
        pose[:3, 3] = rng.normal(size=3) * [1, 1, dimension == 3]
        lm = atlas.new_local_map(pose, rng.normal(size=(int(rng.integers(0, 50)), 3)), i * 1.0)
        if previous is not None:
            atlas.graph.add_edge(Edge(previous, lm.node_id, np.eye(4), np.eye(dof) * (i + 1)))
        previous = lm.node_id
        for k in range(3):
            atlas.add_sample(i + k / 3, lm.node_id, np.eye(4), ["Mapping", "Localized"][k % 2])
    if local_maps >= 3:
        atlas.graph.add_edge(Edge(0, 2, np.eye(4), np.eye(dof), EdgeKind.LOOP, pool=4))
    if atlas.graph.nodes:
        atlas.graph.fixed = {0}
    return atlas


def assert_same(a: Atlas, b: Atlas) -> None:
    """Two atlases hold the same data."""
    assert (a.dimension, a.sensor, a.current_map) == (b.dimension, b.sensor, b.current_map)
    assert a.counts() == b.counts()
    assert a.graph.fixed == b.graph.fixed
    for i, node in a.graph.nodes.items():
        other = b.graph.nodes[i]
        np.testing.assert_array_equal(node.pose, other.pose)
        assert (node.map_id, node.timestamp) == (other.map_id, other.timestamp)
    for e, f in zip(a.graph.edges, b.graph.edges, strict=True):
        assert (e.source, e.target, e.kind, e.pool) == (f.source, f.target, f.kind, f.pool)
        np.testing.assert_array_equal(e.information, f.information)
    for i, lm in a.local_maps.items():
        assert lm.node_id == b.local_maps[i].node_id
        np.testing.assert_array_equal(lm.points, b.local_maps[i].points)
    assert [s.state for s in a.trajectory] == [s.state for s in b.trajectory]


@pytest.mark.parametrize("dimension", [2, 3])
def test_round_trip(tmp_path: Path, dimension: int) -> None:
    atlas = random_atlas(dimension=dimension)
    trace = tmp_path / "trace.jsonl"
    trace.write_text('{"step": 0}\n')
    manifest = save_atlas(atlas, tmp_path / "atlas", config_text="[run]\n", trace_path=trace)
    assert manifest["format"] == "slamrt-atlas" and manifest["format_version"] == 1
    assert manifest["counts"]["maps"] == 2
    assert_same(atlas, load_atlas(tmp_path / "atlas"))
    store = MapStore(tmp_path / "atlas")
    assert store.read_text("config") == "[run]\n"
    assert store.read_text("trace") == '{"step": 0}\n'


def test_empty_atlas_round_trip(tmp_path: Path) -> None:
    save_atlas(Atlas(dimension=3), tmp_path)
    assert load_atlas(tmp_path).counts()["nodes"] == 0


def test_old_generations_are_removed(tmp_path: Path) -> None:
    store = MapStore(tmp_path, fsync=False)
    (tmp_path / "gen-000005").mkdir()  # debris of an interrupted save
    for n in (2, 3, 4):
        store.save(random_atlas(n))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["gen-000008", MANIFEST, "points"]
    assert load_atlas(tmp_path).counts()["local_maps"] == 4


def test_checkpoints_write_only_new_point_files(tmp_path: Path) -> None:
    atlas = random_atlas(4)
    store = MapStore(tmp_path, fsync=False)
    first = {e["path"] for e in store.save(atlas)["points"]}
    stamps = {p: (tmp_path / p).stat().st_mtime_ns for p in first}
    atlas.new_local_map(np.eye(4), np.ones((7, 3)))
    atlas.local_maps[0].points = np.zeros((2, 3))  # a changed local map gets a new file
    second = {e["path"] for e in store.save(atlas)["points"]}
    assert len(second - first) == 2
    assert all((tmp_path / p).stat().st_mtime_ns == stamps[p] for p in first & second)
    on_disk = {f"points/{p.name}" for p in (tmp_path / "points").iterdir()}
    assert on_disk == second
    assert_same(atlas, load_atlas(tmp_path))


def test_points_keep_float32(tmp_path: Path) -> None:
    atlas = Atlas(dimension=3)
    atlas.new_local_map(np.eye(4), np.ones((5, 3), dtype=np.float32))
    save_atlas(atlas, tmp_path)
    assert load_atlas(tmp_path).local_maps[0].points.dtype == np.float32


def _saved(tmp_path: Path) -> Path:
    save_atlas(random_atlas(), tmp_path)
    return tmp_path


def test_flipped_byte_is_refused_naming_the_file(tmp_path: Path) -> None:
    folder = _saved(tmp_path)
    for section in ("files", "points"):
        save_atlas(random_atlas(), folder)
        manifest = read_manifest(folder / MANIFEST)
        entries = manifest["files"].values() if section == "files" else manifest["points"]
        rel = max(entries, key=lambda e: e["bytes"])["path"]  # the largest: its data, not header
        data = bytearray((folder / rel).read_bytes())
        data[-3] ^= 0x01
        (folder / rel).write_bytes(bytes(data))
        with pytest.raises(MapStoreError, match=f"{rel} does not match its sha256") as info:
            load_atlas(folder)
        assert info.value.path is not None and info.value.path.endswith(rel)


def test_missing_file_is_refused(tmp_path: Path) -> None:
    folder = _saved(tmp_path)
    rel = read_manifest(folder / MANIFEST)["files"]["edges_kind"]["path"]
    (folder / rel).unlink()
    with pytest.raises(
        MapStoreError, match="edges_kind.npy is listed in manifest.json but missing"
    ):
        load_atlas(folder)


def test_truncated_manifest_is_refused(tmp_path: Path) -> None:
    folder = _saved(tmp_path)
    text = (folder / MANIFEST).read_text()
    (folder / MANIFEST).write_text(text[: len(text) // 2])
    with pytest.raises(MapStoreError, match="manifest.json is not valid JSON") as info:
        load_atlas(folder)
    assert info.value.line is not None


def test_missing_store_is_refused(tmp_path: Path) -> None:
    with pytest.raises(MapStoreError, match="manifest.json not found"):
        load_atlas(tmp_path / "nothing")


def _edit_manifest(folder: Path, **changes: object) -> None:
    data = json.loads((folder / MANIFEST).read_text())
    data.update(changes)
    (folder / MANIFEST).write_text(json.dumps(data))


def test_newer_format_version_is_refused(tmp_path: Path) -> None:
    folder = _saved(tmp_path)
    _edit_manifest(folder, format_version=7)
    with pytest.raises(
        MapStoreError, match=r"atlas format version 7 is newer than this slamrt reads \(1\)"
    ):
        load_atlas(folder)


def test_other_format_is_refused(tmp_path: Path) -> None:
    folder = _saved(tmp_path)
    _edit_manifest(folder, format="something-else")
    with pytest.raises(MapStoreError, match="not a slamrt-atlas manifest"):
        load_atlas(folder)


def test_path_outside_the_store_is_refused(tmp_path: Path) -> None:
    folder = _saved(tmp_path / "a")
    data = json.loads((folder / MANIFEST).read_text())
    data["files"]["nodes_id"]["path"] = "../../etc/passwd"
    (folder / MANIFEST).write_text(json.dumps(data))
    with pytest.raises(MapStoreError, match="outside the store"):
        load_atlas(folder)


def test_object_array_is_refused_without_unpickling(tmp_path: Path) -> None:
    folder = _saved(tmp_path)
    data = json.loads((folder / MANIFEST).read_text())
    entry = data["files"]["nodes_time"]
    evil = folder / entry["path"]
    np.save(evil, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    entry["sha256"] = hashlib.sha256(evil.read_bytes()).hexdigest()
    (folder / MANIFEST).write_text(json.dumps(data))
    with pytest.raises(MapStoreError, match="not a numeric .npy array"):
        load_atlas(folder)


def test_dimension_and_sensor_checks(tmp_path: Path) -> None:
    folder = _saved(tmp_path)
    assert load_atlas(folder, dimension=2, sensor="laser2d").dimension == 2
    with pytest.raises(MapStoreError, match="saved atlas is 2D but this session is 3D"):
        load_atlas(folder, dimension=3)
    with pytest.raises(MapStoreError, match="built with sensor 'laser2d'"):
        load_atlas(folder, sensor="lidar3d")


@pytest.mark.parametrize(
    ("changes", "message"),
    [({"format": "other-tool"}, "not a slamrt-atlas manifest"), ({"format_version": 9}, "newer")],
)
def test_save_refuses_to_overwrite_a_foreign_or_newer_store(
    tmp_path: Path, changes: dict, message: str
) -> None:
    folder = _saved(tmp_path)
    _edit_manifest(folder, **changes)
    with pytest.raises(MapStoreError, match=f"will not overwrite manifest.json: .*{message}"):
        save_atlas(random_atlas(), folder)


def test_save_replaces_a_damaged_manifest(tmp_path: Path) -> None:
    folder = _saved(tmp_path)
    (folder / MANIFEST).write_text("{")
    save_atlas(random_atlas(3), folder)
    assert load_atlas(folder).counts()["local_maps"] == 3
