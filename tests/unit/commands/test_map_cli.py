"""``slamrt map info``: what a saved atlas holds, as a table or JSON; exit 1 if it cannot load."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from slamrt.cli import app, main
from slamrt.mapstore import MANIFEST, save_atlas
from tests.unit.mapstore.test_mapstore import random_atlas

runner = CliRunner()


def test_info_json(tmp_path: Path) -> None:
    save_atlas(random_atlas(6), tmp_path, config_text="[x]\n")
    result = runner.invoke(app, ["map", "info", str(tmp_path), "--json"])
    assert result.exit_code == 0, result.output
    info = json.loads(result.stdout)
    assert (info["maps"], info["local_maps"], info["nodes"]) == (2, 6, 6)
    assert info["edges_by_kind"] == {"odometry": 4, "loop": 1, "relocalization": 0}
    assert (info["closures"], info["pools"], info["trajectory"]) == (1, 1, 18)
    assert (info["dimension"], info["format_version"]) == (2, 1)
    assert info["per_pool"] == {"4": {"edges": 1, "kinds": ["loop"]}}
    assert info["stored_files"] == ["config"]


def test_info_table(tmp_path: Path) -> None:
    save_atlas(random_atlas(4, dimension=3), tmp_path)
    result = runner.invoke(app, ["map", "info", str(tmp_path)])
    assert result.exit_code == 0, result.output
    for text in ("slamrt-atlas version 1", "3D", "local maps", "closures", "trajectory samples"):
        assert text in result.stdout


def test_info_of_a_damaged_store_exits_1(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    save_atlas(random_atlas(3), tmp_path)
    (tmp_path / MANIFEST).write_text('{"format": "slamrt-atlas", "format_vers')
    with pytest.raises(SystemExit) as exit_info:
        main(["map", "info", str(tmp_path)])
    assert exit_info.value.code == 1
    err = capsys.readouterr().err
    assert "manifest.json is not valid JSON" in err and str(tmp_path) in err


def test_info_of_a_missing_folder_exits_1(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["map", "info", str(tmp_path / "none")])
    assert exit_info.value.code == 1
    assert "no saved atlas here" in capsys.readouterr().err


def test_export_writes_the_map_outputs(tmp_path: Path) -> None:
    trace = tmp_path / "trace.jsonl"
    trace.write_text('{"step": 0, "time": null, "wall": 0.0, "event": "start", "entered": ["A"]}\n')
    save_atlas(random_atlas(4), tmp_path / "atlas", trace_path=trace)
    result = runner.invoke(
        app, ["map", "export", str(tmp_path / "atlas"), "-o", str(tmp_path / "out"), "--no-plot"]
    )
    assert result.exit_code == 0, result.output
    names = {p.name for p in (tmp_path / "out").iterdir()}
    assert {"map.ply", "map.pgm", "map.yaml", "graph.g2o", "summary.json"} <= names
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["local_maps"] == 4 and summary["states"]["A"]["visits"] == 1


def test_info_refuses_a_crafted_atlas_naming_file_and_field(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    from tests.unit.mapstore.test_atlas_checks import _nan_pose, tamper

    save_atlas(random_atlas(3), tmp_path)
    rel = tamper(tmp_path, "nodes_pose", _nan_pose)
    with pytest.raises(SystemExit) as exit_info:
        main(["map", "info", str(tmp_path)])
    assert exit_info.value.code == 1
    err = capsys.readouterr().err
    assert f"error: {tmp_path / rel}: field nodes_pose (row 1)" in err
    assert "internal error" not in err
