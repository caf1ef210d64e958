"""``slamrt bench tracker`` runs both loops on the same frames and reports comparable figures."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from slamrt.cli import app


def test_bench_tracker_json_has_figures_per_sequence(tmp_path):
    result = CliRunner().invoke(
        app,
        [
            "bench",
            "tracker",
            "--intel",
            str(tmp_path / "absent.log"),
            "--frames-3d",
            "20",
            "--repeats",
            "1",
            "--json",
        ],
    )
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert set(data["sequences"]) == {"synthetic_3d"}
    seq = data["sequences"]["synthetic_3d"]
    assert seq["frames"] == 20
    assert seq["slamrt_fps"] > 0 and seq["bare_fps"] > 0
    assert data["ratio"] == seq["ratio"] == seq["slamrt_fps"] / seq["bare_fps"]
