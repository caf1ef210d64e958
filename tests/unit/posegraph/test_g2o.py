"""g2o reading and writing: formats, precision, warnings and errors naming the line."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from slamrt.errors import OptimizerError
from slamrt.posegraph.g2o import read_g2o, write_g2o
from slamrt.posegraph.graph import EdgeKind
from slamrt.posegraph.problem import graph_chi2

SE2_INFO = "100 0 0 100 0 1000"
SE3_INFO = "100 0 0 0 0 0 100 0 0 0 0 100 0 0 0 400 0 0 400 0 400"


def _write(tmp_path: Path, text: str, name: str = "g.g2o") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_se2_round_trip_keeps_full_precision(tmp_path: Path) -> None:
    src = _write(
        tmp_path,
        "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1.0000000000000002 0.1 0.30000000000000004\n"
        "VERTEX_SE2 2 2 0.2 0.5\n"
        f"EDGE_SE2 0 1 1 0.1 0.3 {SE2_INFO}\nEDGE_SE2 1 2 1 0.1 0.2 {SE2_INFO}\n"
        f"EDGE_SE2 0 2 2 0.2 0.5 {SE2_INFO}\nFIX 0\n",
    )
    data = read_g2o(src)
    g = data.graph
    assert g.dimension == 2 and len(g.nodes) == 3 and len(g.edges) == 3
    assert [e.kind for e in g.edges] == [EdgeKind.ODOMETRY, EdgeKind.ODOMETRY, EdgeKind.LOOP]
    assert g.fixed == {0} and data.warnings == [] and data.has_vertices
    out = tmp_path / "out.g2o"
    write_g2o(g, out)
    again = read_g2o(out).graph
    for k in g.nodes:
        np.testing.assert_array_equal(again.nodes[k].pose, g.nodes[k].pose)
    assert again.fixed == {0}
    assert graph_chi2(again) == graph_chi2(g)


def test_se3_round_trip(tmp_path: Path) -> None:
    q = np.array([0.1, -0.2, 0.3, 0.9])
    q /= np.linalg.norm(q)
    qs = " ".join(repr(float(v)) for v in q)
    src = _write(
        tmp_path,
        f"VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\nVERTEX_SE3:QUAT 1 1 2 3 {qs}\n"
        f"EDGE_SE3:QUAT 0 1 1 2 3 {qs} {SE3_INFO}\n",
    )
    g = read_g2o(src).graph
    assert g.dimension == 3 and g.edges[0].information.shape == (6, 6)
    assert g.edges[0].information[3, 3] == 400  # stored in the file's (x, y, z, rot) order
    out = tmp_path / "out.g2o"
    write_g2o(g, out)
    again = read_g2o(out).graph
    np.testing.assert_allclose(again.nodes[1].pose, g.nodes[1].pose, atol=1e-15)
    assert graph_chi2(g) == pytest.approx(0.0, abs=1e-20)


def test_unknown_tag_is_a_warning_naming_the_line(tmp_path: Path) -> None:
    src = _write(
        tmp_path,
        f"VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nVERTEX_XY 7 1 2\nEDGE_SE2 0 1 1 0 0 {SE2_INFO}\n",
    )
    data = read_g2o(src)
    assert len(data.warnings) == 1 and ":3: unknown tag 'VERTEX_XY'" in data.warnings[0]


def test_edge_to_missing_vertex_is_an_error_naming_the_line(tmp_path: Path) -> None:
    src = _write(tmp_path, f"VERTEX_SE2 0 0 0 0\nEDGE_SE2 0 5 1 0 0 {SE2_INFO}\n")
    with pytest.raises(OptimizerError, match="vertex 5") as info:
        read_g2o(src)
    assert info.value.line == 2 and str(info.value).startswith(f"{src}:2:")


def test_file_without_vertices_starts_from_chained_odometry(tmp_path: Path) -> None:
    src = _write(
        tmp_path,
        f"EDGE_SE2 0 1 1 0 {np.pi / 2} {SE2_INFO}\nEDGE_SE2 1 2 1 0 0 {SE2_INFO}\n"
        f"EDGE_SE2 2 0 5 5 0 {SE2_INFO}\n",
    )
    data = read_g2o(src)
    assert not data.has_vertices and "chained odometry" in data.warnings[0]
    np.testing.assert_allclose(data.graph.nodes[2].pose[:2, 3], [1.0, 1.0], atol=1e-12)


def test_non_positive_definite_information_is_an_error_or_repaired(tmp_path: Path) -> None:
    src = _write(
        tmp_path,
        f"VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 1 1 0 0 {SE2_INFO}\n"
        "EDGE_SE2 0 1 1 0 0 1 5 0 1 0 1\n",
    )
    with pytest.raises(OptimizerError, match="not positive definite") as info:
        read_g2o(src)
    assert info.value.line == 4
    data = read_g2o(src, repair_information=True)
    assert "nearest positive definite" in data.warnings[0]
    assert np.linalg.eigvalsh(data.graph.edges[1].information).min() > 0


def test_malformed_line_and_mixed_dimensions(tmp_path: Path) -> None:
    with pytest.raises(OptimizerError, match="malformed") as info:
        read_g2o(_write(tmp_path, "VERTEX_SE2 0 0 0\n"))
    assert info.value.line == 1
    with pytest.raises(OptimizerError, match="2D graph"):
        read_g2o(_write(tmp_path, "VERTEX_SE2 0 0 0 0\nVERTEX_SE3:QUAT 1 0 0 0 0 0 0 1\n"))


def test_disconnected_graph_warns(tmp_path: Path) -> None:
    text = "".join(f"VERTEX_SE2 {k} {k} 0 0\n" for k in range(4))
    text += f"EDGE_SE2 0 1 1 0 0 {SE2_INFO}\nEDGE_SE2 2 3 1 0 0 {SE2_INFO}\n"
    data = read_g2o(_write(tmp_path, text))
    assert any("2 disconnected components" in w for w in data.warnings)


def test_reads_the_intel_benchmark(shared_data: Path) -> None:
    data = read_g2o(shared_data / "pose-graph-g2o" / "intel.g2o")
    assert len(data.graph.nodes) == 1728 and len(data.graph.edges) == 2512
    # gtsam 4.3's 2 * NonlinearFactorGraph.error at the file's vertices: 553.995795564201
    assert graph_chi2(data.graph) == pytest.approx(553.995795564201, rel=1e-12)


def test_duplicate_vertex_warns_and_self_loop_is_an_error(tmp_path: Path) -> None:
    data = read_g2o(_write(tmp_path, "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 0 1 0 0\n"))
    assert ":2: vertex 0 defined again" in data.warnings[0]
    assert data.graph.nodes[0].pose[0, 3] == 1.0
    with pytest.raises(OptimizerError, match="to itself") as info:
        read_g2o(_write(tmp_path, f"VERTEX_SE2 0 0 0 0\nEDGE_SE2 0 0 1 0 0 {SE2_INFO}\n"))
    assert info.value.line == 2


@pytest.mark.parametrize(
    ("data", "line"),
    [
        ("VERTEX_SE2 0 0 0 0\n".encode("utf-16"), 1),  # UTF-16 with its byte-order mark
        (b"VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 0 0 \xff\n", 2),  # invalid UTF-8
        (b"VERTEX_SE2 0 0 0 0\n\n\x89PNG\r\n\x1a\n\x00\x00\xd0", 3),  # binary
    ],
)
def test_non_utf8_file_is_an_error_naming_the_line(tmp_path: Path, data: bytes, line: int) -> None:
    path = tmp_path / "g.g2o"
    path.write_bytes(data)
    with pytest.raises(OptimizerError, match=rf"g\.g2o:{line}: not a UTF-8 text file"):
        read_g2o(path)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("VERTEX_SE2 0 nan 0 0\n", r"g\.g2o:1: VERTEX_SE2: value 'nan' is not a finite"),
        ("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 0 0 0\nEDGE_SE2 0 1 1 0 0 100 0 0 inf 0 1\n",
         r"g\.g2o:3: EDGE_SE2: value 'inf' is not a finite"),
        ("VERTEX_SE3:QUAT 0 0 0 0 0 0 0 0\n", r"g\.g2o:1: VERTEX_SE3:QUAT: the quaternion"),
        ("VERTEX_SE2 99999999999999999999999 0 0 0\n", r"g\.g2o:1: malformed line"),
    ],
)  # fmt: skip
def test_non_finite_values_and_huge_ids_name_the_line(
    tmp_path: Path, text: str, message: str
) -> None:
    with pytest.raises(OptimizerError, match=message):
        read_g2o(_write(tmp_path, text))


def test_fifo_is_not_read(tmp_path: Path) -> None:
    import os

    os.mkfifo(tmp_path / "f.g2o")
    with pytest.raises(OptimizerError, match=r"f\.g2o: g2o file is not a regular file"):
        read_g2o(tmp_path / "f.g2o")
