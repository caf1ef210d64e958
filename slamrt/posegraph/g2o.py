"""Read and write g2o pose-graph files (VERTEX_SE2, EDGE_SE2, VERTEX_SE3:QUAT, EDGE_SE3:QUAT, FIX).

Information matrices are stored as in the file: (x, y, theta) in 2D and (x, y, z, qx, qy, qz) in
3D, from their upper triangle. An edge from ``i`` to ``i + 1`` is odometry, any other a loop
closure. A file without any VERTEX line starts from chained odometry; otherwise an edge naming a
missing vertex is an error. Unknown tags and disconnected graphs produce warnings, returned with
the graph; only the CLI prints them. The file must be UTF-8 text in a regular file (no FIFO or
device); NaN or infinite numbers are errors naming the line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from slamrt.errors import OptimizerError
from slamrt.io.limits import regular_size
from slamrt.posegraph import se2, se3
from slamrt.posegraph.graph import Edge, EdgeKind, Node, PoseGraph
from slamrt.posegraph.init import odometry_poses
from slamrt.posegraph.problem import components

_VERTEX = {"VERTEX_SE2": (2, 3), "VERTEX_SE3:QUAT": (3, 7)}
_EDGE = {"EDGE_SE2": (2, 3, 6), "EDGE_SE3:QUAT": (3, 7, 21)}
#: Largest g2o file read (the biggest public benchmarks are a few tens of MB).
MAX_G2O_BYTES = 2 << 30


@dataclass
class G2oData:
    """A graph read from a g2o file, the reader's warnings and whether vertices were given."""

    graph: PoseGraph
    warnings: list[str] = field(default_factory=list)
    has_vertices: bool = True


class _NotFinite(ValueError):
    """A number of a g2o line is NaN or infinite."""


def _numbers(tokens: list[str]) -> list[float]:
    values = [float(x) for x in tokens]
    for k, v in enumerate(values):
        if not math.isfinite(v):
            raise _NotFinite(f"value {tokens[k]!r} is not a finite number")
    return values


def _id(token: str) -> int:
    value = int(token)
    if not -(2**62) <= value < 2**62:
        raise ValueError(f"vertex id {token} out of range")
    return value


def _upper_to_full(values: list[float], n: int) -> np.ndarray:
    m = np.zeros((n, n))
    m[np.triu_indices(n)] = values
    return m + np.triu(m, 1).T


def _pose(dim: int, v: list[float]) -> np.ndarray:
    if dim == 2:
        return se2.to_matrix(v[2], v[0], v[1])
    if math.hypot(*v[3:7]) < 1e-12:
        raise _NotFinite("the quaternion has zero norm")
    m = np.eye(4)
    m[:3, :3] = se3.quat_to_matrix(np.asarray([v[3:7]]))[0]
    m[:3, 3] = v[:3]
    return m


def _check_information(edges: list[tuple[int, Edge]], path: Path, repair: bool) -> list[str]:
    """Raise on a non-positive-definite information matrix, or repair it and warn."""
    if not edges:
        return []
    infos = np.stack([e.information for _, e in edges])
    finite = np.all(np.isfinite(infos), axis=(1, 2))
    smallest = np.full(len(edges), -1.0)
    smallest[finite] = np.linalg.eigvalsh(infos[finite])[:, 0]
    bad = np.flatnonzero(smallest <= 0)
    if not bad.size:
        return []
    lineno, e = edges[bad[0]]
    what = (
        f"information matrix of edge {e.source}->{e.target} is not positive definite "
        f"(smallest eigenvalue {smallest[bad[0]]:.3g}); {bad.size} such edge(s) in the file"
    )
    if not repair or not np.all(finite[bad]):
        raise OptimizerError(what, path=path, line=lineno)
    w, v = np.linalg.eigh(infos[bad])
    w = np.maximum(w, 1e-6 * np.abs(w).max(axis=1, keepdims=True))
    fixed = np.einsum("mab,mb,mcb->mac", v, w, v)
    for n, k in enumerate(bad):
        edges[k][1].information = 0.5 * (fixed[n] + fixed[n].T)
    return [f"{path}:{lineno}: {what}; replaced by the nearest positive definite matrices"]


def read_g2o(path: str | Path, *, repair_information: bool = False) -> G2oData:
    """Read a g2o file into a :class:`PoseGraph`.

    Args:
        path: the file.
        repair_information: replace information matrices that are not positive definite by
            the nearest ones (eigenvalues clipped to 1e-6 of the largest) with a warning,
            instead of raising. (cubicle.g2o has 5021 such edges.)

    Raises:
        OptimizerError: malformed lines, mixed 2D/3D, an edge naming a missing vertex, an
            information matrix that is not positive definite (each naming the line).
    """
    path = Path(path)
    regular_size(path, error=OptimizerError, what="g2o file", limit=MAX_G2O_BYTES)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise OptimizerError(f"cannot read g2o file: {exc.strerror}", path=path) from exc
    try:
        lines = data.decode("utf-8").splitlines()
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise OptimizerError(
            f"not a UTF-8 text file (byte {exc.start}: {exc.reason}); g2o files are text",
            path=path,
            line=line,
        ) from exc
    dim: int | None = None
    warnings: list[str] = []
    vertices: dict[int, np.ndarray] = {}
    edges: list[tuple[int, Edge]] = []
    fixed: set[int] = set()
    for lineno, text in enumerate(lines, 1):
        tok = text.split()
        if not tok or tok[0].startswith("#"):
            continue
        tag = tok[0]
        kind = _VERTEX.get(tag) or _EDGE.get(tag)
        if tag == "FIX":
            try:
                fixed.update(_id(t) for t in tok[1:])
            except ValueError as exc:
                raise OptimizerError("FIX expects vertex ids", path=path, line=lineno) from exc
            continue
        if kind is None:
            warnings.append(f"{path}:{lineno}: unknown tag {tag!r} ignored")
            continue
        if dim is None:
            dim = kind[0]
        elif dim != kind[0]:
            raise OptimizerError(f"{tag} in a {dim}D graph", path=path, line=lineno)
        try:
            if tag in _VERTEX:
                n = kind[1]
                if len(tok) < 2 + n:
                    raise ValueError
                vid = _id(tok[1])
                if vid in vertices:
                    warnings.append(f"{path}:{lineno}: vertex {vid} defined again; last one kept")
                vertices[vid] = _pose(dim, _numbers(tok[2 : 2 + n]))
                continue
            _, n, ni = _EDGE[tag]
            if len(tok) < 3 + n + ni:
                raise ValueError
            i, j = _id(tok[1]), _id(tok[2])
            meas = _pose(dim, _numbers(tok[3 : 3 + n]))
            info = _upper_to_full(_numbers(tok[3 + n : 3 + n + ni]), 3 if dim == 2 else 6)
        except _NotFinite as exc:
            raise OptimizerError(f"{tag}: {exc}", path=path, line=lineno) from exc
        except ValueError as exc:
            need = f"{tag} id pose" if tag in _VERTEX else f"{tag} i j measurement information"
            raise OptimizerError(
                f"malformed line: expected '{need}'", path=path, line=lineno
            ) from exc
        if i == j:
            raise OptimizerError(f"edge from vertex {i} to itself", path=path, line=lineno)
        edges.append((lineno, Edge(i, j, meas, info)))
    if dim is None:
        raise OptimizerError("no vertices or edges in g2o file", path=path)
    warnings += _check_information(edges, path, repair_information)
    graph = PoseGraph(dimension=dim)
    graph.nodes = {k: Node(k, v) for k, v in sorted(vertices.items())}
    has_vertices = bool(vertices)
    if not has_vertices:
        ids = sorted({e.source for _, e in edges} | {e.target for _, e in edges})
        graph.nodes = {k: Node(k, np.eye(4)) for k in ids}
    seen_odometry: set[tuple[int, int]] = set()
    for lineno, edge in edges:
        for end in (edge.source, edge.target):
            if end not in graph.nodes:
                raise OptimizerError(
                    f"edge names vertex {end}, which the file does not define",
                    path=path,
                    line=lineno,
                )
        pair = (edge.source, edge.target)
        if edge.target == edge.source + 1 and pair not in seen_odometry:
            seen_odometry.add(pair)
        else:
            edge.kind = EdgeKind.LOOP
        graph.edges.append(edge)
    graph.fixed = fixed & set(graph.nodes)
    if not has_vertices:
        warnings.append(f"{path}: no VERTEX lines; poses start from chained odometry")
        for node_id, pose in odometry_poses(graph).items():
            graph.nodes[node_id].pose = pose
    n_comp = len(components(graph))
    if n_comp > 1:
        warnings.append(
            f"{path}: graph has {n_comp} disconnected components; "
            "each is anchored at its own first node"
        )
    return G2oData(graph, warnings, has_vertices)


def _fmt(values) -> str:
    return " ".join(repr(float(v)) for v in values)


def write_g2o(graph: PoseGraph, path: str | Path) -> None:
    """Write ``graph`` as a g2o file with full float precision (``repr`` round-trips)."""
    out: list[str] = []
    ids = sorted(graph.nodes)
    mats = np.stack([graph.nodes[k].pose for k in ids]) if ids else np.zeros((0, 4, 4))
    if graph.dimension == 2:
        th, t = se2.from_matrices(mats)
        out += [f"VERTEX_SE2 {k} {_fmt((t[n, 0], t[n, 1], th[n]))}" for n, k in enumerate(ids)]
    else:
        q = se3.matrix_to_quat(mats[:, :3, :3]) if ids else np.zeros((0, 4))
        out += [
            f"VERTEX_SE3:QUAT {k} {_fmt(mats[n, :3, 3])} {_fmt(q[n])}" for n, k in enumerate(ids)
        ]
    tri = np.triu_indices(graph.dof)
    for e in graph.edges:
        m = e.measurement
        if graph.dimension == 2:
            meas = _fmt((m[0, 3], m[1, 3], np.arctan2(m[1, 0], m[0, 0])))
            tag = "EDGE_SE2"
        else:
            meas = f"{_fmt(m[:3, 3])} {_fmt(se3.matrix_to_quat(m[None, :3, :3])[0])}"
            tag = "EDGE_SE3:QUAT"
        out.append(f"{tag} {e.source} {e.target} {meas} {_fmt(e.information[tri])}")
    if graph.fixed:
        out.append("FIX " + " ".join(str(k) for k in sorted(graph.fixed)))
    try:
        Path(path).write_text("\n".join(out) + "\n")
    except OSError as exc:
        raise OptimizerError(f"cannot write g2o file: {exc.strerror}", path=path) from exc
