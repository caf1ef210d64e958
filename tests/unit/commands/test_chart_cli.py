"""``slamrt validate`` and ``slamrt render`` through the CLI's own test runner."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from slamrt.cli import app
from tests.paths import TEST_CHARTS

CHARTS = TEST_CHARTS
SLAM = Path(__file__).parents[3] / "statecharts" / "slam.scxml"
VALID = CHARTS / "valid" / "parallel.scxml"
INVALID = CHARTS / "invalid" / "many_problems.scxml"
runner = CliRunner()


def test_validate_valid_chart_exits_0():
    result = runner.invoke(app, ["validate", str(VALID)])
    assert result.exit_code == 0, result.output
    assert "valid (0 errors, 0 warnings)" in result.output


def test_validate_prints_every_diagnostic_and_exits_1():
    result = runner.invoke(app, ["validate", str(VALID), str(INVALID)])
    assert result.exit_code == 1
    assert f"{INVALID}:6:28: error: transition target 'Nowhere' names no state" in result.output
    assert "did you mean 'initialized'?" in result.output
    assert "tracker.trak" in result.output
    assert "invalid (3 errors, 0 warnings)" in result.output


def test_validate_json_report():
    result = runner.invoke(app, ["validate", str(INVALID), "--json"])
    assert result.exit_code == 1
    report = json.loads(result.stdout)
    assert report["valid"] is False
    [chart] = report["charts"]
    assert chart["chart"] == str(INVALID)
    assert {d["line"] for d in chart["diagnostics"]} == {5, 6, 7}
    assert all(d["severity"] == "error" for d in chart["diagnostics"])


def test_validate_warnings_do_not_fail():
    chart = CHARTS / "invalid" / "no_final_reachable.scxml"
    result = runner.invoke(app, ["validate", str(chart)])
    assert result.exit_code == 0
    assert "warning: no top-level final state is reachable" in result.output


def test_validate_missing_file_exits_1():
    result = runner.invoke(app, ["validate", "no/such/chart.scxml"])
    assert result.exit_code == 1
    assert "no/such/chart.scxml:0:0: error: chart file not found" in result.output


def test_render_dot_and_mermaid_have_clusters(tmp_path: Path):
    dot = tmp_path / "c.dot"
    result = runner.invoke(app, ["render", str(VALID), "--format", "dot", "-o", str(dot)])
    assert result.exit_code == 0, result.output
    text = dot.read_text()
    assert "subgraph cluster_Core" in text and "subgraph cluster_Region1" in text
    assert "style=dashed" in text  # the parallel state
    mmd = tmp_path / "c.mmd"
    result = runner.invoke(app, ["render", str(VALID), "--format", "mermaid", "-o", str(mmd)])
    assert result.exit_code == 0
    text = mmd.read_text()
    assert text.startswith("stateDiagram-v2") and "state Core {" in text and "  --" in text


def test_render_svg_with_graphviz(tmp_path: Path):
    import shutil

    if shutil.which("dot") is None:
        import pytest

        pytest.skip("Graphviz dot not installed")
    svg = tmp_path / "c.svg"
    result = runner.invoke(app, ["render", str(VALID), "--format", "svg", "-o", str(svg)])
    assert result.exit_code == 0, result.output
    assert "<svg" in svg.read_text()


def test_render_without_graphviz_prints_dot(tmp_path: Path, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path))  # no dot here
    png = tmp_path / "c.png"
    args = ["render", str(VALID), "--format", "png", "--layout", "graphviz", "-o", str(png)]
    result = runner.invoke(app, args)
    assert result.exit_code == 1
    assert "Graphviz 'dot' was not found on PATH" in result.output
    assert "digraph" in result.output
    assert not png.exists()


def test_render_invalid_chart_is_an_error(tmp_path: Path):
    from slamrt.cli import main

    out = tmp_path / "x.svg"
    try:
        main(["render", str(INVALID), "-o", str(out)])
    except SystemExit as exc:
        assert exc.code == 1
    else:  # pragma: no cover
        raise AssertionError("render of an invalid chart must exit 1")


def test_validate_with_config_uses_the_configured_plugins(tmp_path: Path):
    from slamrt.config import config_to_toml, default_config

    config = tmp_path / "run.toml"
    config.write_text(config_to_toml(default_config()))
    result = runner.invoke(app, ["validate", str(VALID), "--config", str(config)])
    assert result.exit_code == 0, result.output
    result = runner.invoke(app, ["validate", str(INVALID), "--config", str(config)])
    assert result.exit_code == 1
    assert "no configured component provides action 'tracker.trak'" in result.output


def test_validate_with_broken_config_is_one_clear_error(tmp_path: Path):
    from slamrt.cli import main

    config = tmp_path / "bad.toml"
    config.write_text("[components.tracker]\nplugin = 'no_such_tracker'\n")
    try:
        main(["validate", str(VALID), "--config", str(config)])
    except SystemExit as exc:
        assert exc.code == 1
    else:  # pragma: no cover
        raise AssertionError("a broken config must exit 1")


def test_render_with_python_statemachine_contrib(tmp_path: Path):
    import pytest

    pytest.importorskip("pydot")
    out = tmp_path / "c.dot"
    args = ["render", str(VALID), "-f", "dot", "-o", str(out), "--renderer", "statemachine"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    text = out.read_text()
    assert "cluster" in text and "Relocalize" in text
    mmd = tmp_path / "c.mmd"
    args = ["render", str(VALID), "-f", "mermaid", "-o", str(mmd), "--renderer", "statemachine"]
    assert runner.invoke(app, args).exit_code == 0
    text = mmd.read_text()
    assert text.startswith("stateDiagram-v2") and "Core" in text and "--" in text


def test_render_svg_and_png_need_no_system_package(tmp_path: Path, monkeypatch):
    """The default layout is matplotlib's: SVG and PNG without Graphviz on PATH."""
    from slamrt.chart import load_chart

    monkeypatch.setenv("PATH", str(tmp_path))  # no dot here
    svg, png = tmp_path / "c.svg", tmp_path / "c.png"
    result = runner.invoke(app, ["render", "slam", "-o", str(svg)])
    assert result.exit_code == 0, result.output
    text = svg.read_text()
    for state in load_chart(SLAM).states:  # every state named, as text
        assert f">{state}<" in text, state
    assert "[not consistent_map]" in text  # edge labels too
    result = runner.invoke(app, ["render", "slam", "-f", "png", "-o", str(png)])
    assert result.exit_code == 0, result.output
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_drawing_layout_nests_boxes_without_overlaps():
    """Every state's box lies inside its parent's, siblings do not overlap, and a state's
    text fits its box."""
    from slamrt.chart import load_chart
    from slamrt.chart.drawing import CHAR, _Layout, _text_width

    chart = load_chart(SLAM)
    layout = _Layout(chart)
    for top in chart.top:
        layout.absolute(layout.build(top))
    boxes = layout.boxes

    def inside(outer, inner) -> bool:
        return (outer.x <= inner.x and outer.y <= inner.y
                and inner.x + inner.width <= outer.x + outer.width
                and inner.y + inner.height <= outer.y + outer.height)  # fmt: skip

    for state_id, node in chart.states.items():
        box = boxes[state_id]
        assert box.width >= _text_width(box.lines) - CHAR, state_id
        if node.parent is not None:
            assert inside(boxes[node.parent], box), state_id
        siblings = [boxes[c] for c in node.children]
        for i, a in enumerate(siblings):
            for b in siblings[i + 1 :]:
                apart = (a.x + a.width <= b.x or b.x + b.width <= a.x
                         or a.y + a.height <= b.y or b.y + b.height <= a.y)  # fmt: skip
                assert apart, (a.state, b.state)
