"""``slamrt optimize`` through the CLI runner: JSON keys, written output, errors."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from slamrt.cli import app
from slamrt.posegraph.g2o import read_g2o, write_g2o
from slamrt.posegraph.problem import graph_chi2
from slamrt.posegraph.synthetic import add_wrong_closures, grid_walk_2d

KEYS = {
    "initial_chi2",
    "final_chi2",
    "iterations",
    "time_s",
    "converged",
    "nodes",
    "edges",
    "warnings",
}


def test_optimize_json_and_output(tmp_path: Path) -> None:
    graph, _ = grid_walk_2d(150, seed=2)
    add_wrong_closures(graph, 0.1, seed=4)
    src, out = tmp_path / "in.g2o", tmp_path / "out.g2o"
    write_g2o(graph, src)
    result = CliRunner().invoke(
        app,
        ["optimize", str(src), "-o", str(out), "--kernel", "dcs", "--init", "chordal", "--json"],
    )
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert KEYS <= set(summary)
    assert summary["converged"] and summary["kernel"] == "dcs" and summary["init"] == "chordal"
    assert summary["nodes"] == len(graph.nodes) and summary["edges"] == len(graph.edges)
    assert graph_chi2(read_g2o(out).graph) == summary["final_chi2"]


def test_optimize_human_output(tmp_path: Path) -> None:
    graph, _ = grid_walk_2d(50, seed=1)
    src = tmp_path / "in.g2o"
    write_g2o(graph, src)
    result = CliRunner().invoke(app, ["optimize", str(src), "-o", str(tmp_path / "o.g2o")])
    assert result.exit_code == 0, result.output
    assert "chi2" in result.stdout and "iterations" in result.stdout


def test_optimize_bad_file_is_one_line_error(tmp_path: Path, capsys) -> None:
    from slamrt.cli import main

    src = tmp_path / "bad.g2o"
    src.write_text("VERTEX_SE2 0 0 0 0\nEDGE_SE2 0 3 1 0 0 1 0 0 1 0 1\n")
    try:
        main(["optimize", str(src), "-o", str(tmp_path / "o.g2o")])
    except SystemExit as exc:
        assert exc.code == 1
    err = capsys.readouterr().err
    assert f"{src}:2:" in err and "vertex 3" in err


def test_optimize_json_is_strict_json_when_chi2_overflows(tmp_path: Path) -> None:
    src = tmp_path / "big.g2o"
    src.write_text(
        "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1e200 0 0\nEDGE_SE2 0 1 1 0 0 1e300 0 0 1e300 0 1e300\n"
    )
    result = CliRunner().invoke(
        app, ["optimize", str(src), "-o", str(tmp_path / "o.g2o"), "--json"]
    )
    assert result.exit_code == 0, result.output

    def refuse(name: str) -> None:
        raise AssertionError(f"{name} in --json output")

    summary = json.loads(result.stdout, parse_constant=refuse)
    assert summary["input_chi2"] is None
    assert "input_chi2 is not finite (inf): written as null" in summary["notes"]
