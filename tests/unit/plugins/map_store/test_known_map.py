"""The ``folder`` map store's read-only operations (a localization-only session) on a small
synthetic atlas: the atlas comes back unchanged, nothing is saved, the report says so."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from slamrt_plugins.map_store.folder import FolderMapStore, MapStoreParams
from slamrt_plugins.map_store.known_map import LoadedMap, folder_digests

from slamrt.atlas import Atlas
from slamrt.components.board import AcceptedClosures, MapHandover, TrackingResult
from slamrt.components.context import SlamContext
from slamrt.errors import ComponentError
from slamrt.mapstore import MapStore, load_atlas
from slamrt.posegraph.graph import Edge, EdgeKind

WALL = np.array([[x, y, 0.0] for x in np.linspace(-3, 3, 61) for y in (-2.0, 2.0)])


def _pose(x: float, y: float = 0.0) -> np.ndarray:
    pose = np.eye(4)
    pose[:2, 3] = x, y
    return pose


def _saved(folder: Path) -> Path:
    """A two-node corridor map with a trajectory, saved in ``folder``."""
    atlas = Atlas(dimension=2, sensor="laser2d")
    a = atlas.new_local_map(_pose(0.0), WALL)
    b = atlas.new_local_map(_pose(3.0), WALL)
    atlas.graph.add_edge(Edge(a.node_id, b.node_id, _pose(3.0), np.eye(3)))
    atlas.add_sample(1.0, a.node_id, np.eye(4))
    atlas.add_sample(2.0, b.node_id, np.eye(4))
    MapStore(folder, fsync=False).save(atlas)
    return folder


def _store(atlas_dir: Path | None, out: Path) -> FolderMapStore:
    params = MapStoreParams.model_validate(
        {"atlas_dir": str(atlas_dir or ""), "output_dir": str(out), "fsync": False}
    )
    return FolderMapStore(params, SlamContext())


def _tracking(pose: np.ndarray, frame_id: int, node: int | None, stamp: float) -> TrackingResult:
    return TrackingResult(
        ok=True,
        reason="ok",
        pose=pose,
        delta=np.eye(4),
        information=np.eye(3),
        inlier_ratio=1.0,
        min_eigenvalue=1.0,
        conflict=None,
        frame=0,
        timestamp=stamp,
        points=WALL,
        frame_id=frame_id,
        frame_node=node,
    )


def test_read_only_needs_an_atlas(tmp_path: Path) -> None:
    store = _store(None, tmp_path / "out")
    with pytest.raises(ComponentError, match="--atlas"):
        store.load_read_only(SlamContext(atlas=Atlas(dimension=2)))
    assert store.run_report() is None  # not a read-only session


def test_the_session_s_additions_are_dropped_and_nothing_is_saved(tmp_path: Path) -> None:
    folder = _saved(tmp_path / "atlas")
    before = folder_digests(folder)
    store = _store(folder, tmp_path / "out")
    ctx = SlamContext(atlas=Atlas(dimension=2, sensor="laser2d"))
    store.load_read_only(ctx)
    atlas = ctx.atlas
    assert atlas is not None and len(atlas.graph.nodes) == 2
    assert atlas.trajectory == [] and atlas.current_map not in atlas.map_ids()
    # what a map merger adds for the relocalizer's query, on the fresh current map
    c = atlas.new_local_map(_pose(10.0), WALL)
    d = atlas.new_local_map(_pose(12.0), WALL)
    atlas.graph.add_edge(Edge(c.node_id, d.node_id, _pose(2.0), np.eye(3)))
    atlas.add_sample(3.0, d.node_id, np.eye(4))
    assert store.known is not None and store.known.changes(atlas)
    assert store.release(ctx) == {"able_to_localize": False}
    assert store.known.changes(atlas) == []
    assert len(atlas.graph.nodes) == 2 and len(atlas.local_maps) == 2 and not atlas.trajectory
    store.checkpoint(ctx)
    store.save(ctx)
    assert not (tmp_path / "out").exists()  # nothing written
    assert folder_digests(folder) == before
    report = store.run_report()
    assert report is not None
    assert report["atlas_written"] is False and report["atlas_files_unchanged"] is True
    assert report["map_unchanged"] is True and report["loaded_trajectory_samples"] == 2
    assert report["atlas_files"] == len(before) and "not written" in report["note"]


def test_a_change_to_the_loaded_map_or_its_files_is_reported(tmp_path: Path) -> None:
    folder = _saved(tmp_path / "atlas")
    atlas = load_atlas(folder)
    known = LoadedMap.of(folder, atlas)
    atlas.graph.nodes[1].pose = _pose(3.2)
    assert any("moved" in change for change in known.changes(atlas))
    assert known.restore(atlas) == 0  # a moved node is not the session's: it stays, reported
    manifest = folder / "manifest.json"
    manifest.write_text(manifest.read_text() + " ")
    assert known.files_changed() == ["manifest.json"]


def test_localize_follows_the_robot_on_the_known_map(tmp_path: Path) -> None:
    folder = _saved(tmp_path / "atlas")
    store = _store(folder, tmp_path / "out")
    ctx = SlamContext(atlas=Atlas(dimension=2, sensor="laser2d"))
    store.load_read_only(ctx)
    with pytest.raises(ComponentError, match="handover"):
        store.localize(ctx)
    ctx.frame = 4
    ctx.board.accepted = AcceptedClosures((), EdgeKind.RELOCALIZATION)
    ctx.board.handover = MapHandover(np.zeros((0, 3)), _pose(0.5), node_id=0, timestamp=5.0)
    assert store.localize(ctx) == {"able_to_localize": True}
    assert ctx.board.accepted is None  # the pool would merge maps: taken off the board
    handover = ctx.board.handover
    assert handover is not None and handover.node_id == 0 and len(handover.points) > 0
    assert ctx.atlas is not None and len(ctx.atlas.trajectory) == 1
    # the tracker now tracks in node 0's frame: the next frame lies on the known map
    ctx.frame = 5
    ctx.board.tracking = _tracking(_pose(0.6), frame_id=7, node=0, stamp=6.0)
    assert store.follow(ctx) == {"able_to_localize": True}
    sample = ctx.atlas.trajectory[-1]
    assert sample.timestamp == 6.0
    assert np.allclose(ctx.atlas.global_pose(sample)[:2, 3], [0.6, 0.0], atol=0.05)
    ctx.frame = 6
    ctx.board.tracking = _tracking(_pose(0.7), frame_id=8, node=None, stamp=7.0)  # a reset
    assert store.follow(ctx) == {"able_to_localize": False}
    store.save(ctx)
    report = store.run_report()
    assert report is not None and report["frames_with_pose"] == 2
    assert report["first_pose_frame"] == 4 and report["frames_without_pose"] == [[6, 6]]
    assert report["frames_off_the_map"] == []  # frame 5's scan lay on the wall points
    [localization] = report["localizations"]
    assert localization["frame"] == 4 and localization["ended_frame"] == 6
    assert localization["ended_reason"] == "tracker_frame_changed"
    assert report["map_unchanged"] is True and report["atlas_files_unchanged"] is True
