"""Writers on real data: the Intel lab log, mapped with its reference poses (test-side only).

The atlas is built in the test from the log's GMapping reference poses, a stand-in for what
the pipeline's components would build; no component sees those poses. It checks that the
occupancy grid, PLY and plot hold up on a real building, and that the PLY reads back through
the project's own PLY reader.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from slamrt.atlas import Atlas
from slamrt.io.occupancy import occupancy_grid
from slamrt.io.pointcloud_folder import read_ply
from slamrt.io.writers import write_results
from slamrt.mapstore import load_atlas, save_atlas
from slamrt.posegraph.graph import Edge


def intel_atlas(shared_data: Path, scans_per_map: int = 20) -> Atlas:
    """Local maps of ``scans_per_map`` scans each, anchored at the reference poses."""
    from slamrt.io.carmen import CarmenLog

    log = CarmenLog(shared_data / "intel" / "intel-corrected.log.gz")
    reference = {round(t, 4): pose for t, pose in log.reference_poses()}
    atlas = Atlas(dimension=2, sensor="laser2d")
    batch: list[tuple[float, np.ndarray, np.ndarray]] = []

    def close() -> None:
        anchor = batch[0][1]
        inverse = np.linalg.inv(anchor)
        chunks = []
        for _, pose, points in batch:
            rel = inverse @ pose
            chunks.append(points @ rel[:3, :3].T + rel[:3, 3])
        lm = atlas.new_local_map(anchor, np.concatenate(chunks), batch[0][0])
        if lm.node_id:
            atlas.graph.add_edge(Edge(lm.node_id - 1, lm.node_id, np.eye(4), np.eye(3)))
        for t, pose, _ in batch:
            atlas.add_sample(t, lm.node_id, inverse @ pose, "Mapping")
        batch.clear()

    for m in log:
        points = m.points[np.linalg.norm(m.points, axis=1) < 40.0]
        batch.append((m.timestamp, reference[round(m.timestamp, 4)], points))
        if len(batch) == scans_per_map:
            close()
    if batch:
        close()
    return atlas


def test_intel_outputs(shared_data: Path, tmp_path: Path) -> None:
    atlas = intel_atlas(shared_data)
    grid = occupancy_grid(atlas)
    counts = grid.counts()
    # The lab is about 30 m x 30 m: thousands of wall cells, far more free space.
    assert counts["occupied"] > 10_000 and counts["free"] > 10 * counts["occupied"]
    assert grid.image.shape[0] * 0.05 < 45 and grid.image.shape[1] * 0.05 < 45
    written = write_results(tmp_path, atlas)
    cloud = read_ply(written["map.ply"])
    np.testing.assert_allclose(cloud, atlas.map_points(), atol=1e-4)
    save_atlas(atlas, tmp_path / "atlas")
    assert load_atlas(tmp_path / "atlas").counts() == atlas.counts()
