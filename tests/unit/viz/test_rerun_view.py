"""The Rerun view of a run: a short simulated drive recorded to an ``.rrd`` file and read back
with the SDK's chunk reader: the chart states, scans, map and trajectory are in it."""

from __future__ import annotations

from pathlib import Path

import pytest

from slamrt.pipeline import run
from slamrt.sim.dataset import write_dataset
from slamrt.sim.scenario import load_scenario

rr = pytest.importorskip("rerun", reason="rerun-sdk is not installed (extra slamrt[viz])")
chunk = pytest.importorskip("rerun.chunk", reason="this rerun-sdk has no rerun.chunk reader")

WORLD = "walls:\n  - rect: [0, 0, 12, 6]\n  - {box: [5, 2, 6, 3]}\n"
SCENARIO = """\
world: w.yaml
start: [1, 1]
steps:
  - {label: "on", wait: 0.2}
  - {label: "drive", path: [[1, 1.8]], stop: true}
"""


def _recorded(tmp_path: Path) -> tuple[dict[str, list[dict]], list[str]]:
    from slamrt.viz.rerun_view import RerunView

    (tmp_path / "w.yaml").write_text(WORLD, encoding="utf-8")
    (tmp_path / "s.yaml").write_text(SCENARIO, encoding="utf-8")
    data = write_dataset(load_scenario(tmp_path / "s.yaml"), tmp_path / "sim", "laser2d")[0]
    views: list[RerunView] = []
    recording = tmp_path / "run.rrd"
    result = run(
        data,
        output_dir=tmp_path / "out",
        plot=False,
        on_open=lambda session: views.append(RerunView(session, recording)),
        progress=lambda record, frames: views[0].step(record),
    )
    views[0].close()
    by_entity: dict[str, list[dict]] = {}
    for piece in chunk.RrdReader(recording).stream():
        columns = piece.to_record_batch()
        rows = {name: columns.column(name).to_pylist() for name in columns.schema.names
                if "log_time" not in name}  # fmt: skip
        by_entity.setdefault(piece.entity_path, []).append(rows)
    return by_entity, result.states


def test_a_recording_holds_the_chart_states_scans_and_map(tmp_path: Path) -> None:
    by_entity, visited = _recorded(tmp_path)
    changes = sorted(  # (frame, active leaves); the start has no frame yet
        (frame if frame is not None else -1, value[0])
        for rows in by_entity["/chart/state"]
        for frame, value in zip(
            rows.get("frame", [None] * len(rows["StateChange:state"])),
            rows["StateChange:state"],
            strict=True,
        )
        if value
    )
    assert changes[0] == (-1, "Init")  # the start, then every change of the active leaves
    assert [s for _, s in changes[1:3]] == ["Idle", "Mapping+Relocalize"], changes
    leaves = {leaf for _, value in changes for leaf in value.split("+")}
    assert {"Init", "Idle", "Mapping", "Relocalize"} <= leaves <= set(visited)
    for entity in ("/world/scan", "/world/map", "/world/trajectory", "/world/pose"):
        assert entity in by_entity, sorted(by_entity)
    frames = sorted(f for rows in by_entity["/world/scan"] for f in rows["frame"])
    assert len(frames) >= 10 and len(set(frames)) == len(frames)  # one scan a tracked frame
