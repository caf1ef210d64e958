"""Benchmark of the pose-graph optimizer against gtsam's Levenberg-Marquardt on g2o files.

For each file, gtsam (optional extra ``bench``) reads the file with its own ``readG2o`` and runs
``LevenbergMarquardtOptimizer`` with default parameters from the file's vertices (from chained
odometry when the file has none, the same start as ours), with a tight prior on the first pose as
gauge. Ours runs from each requested initialisation. Both final estimates are scored by the same
function, :func:`slamrt.posegraph.problem.Problem.chi2` in the gtsam convention, in this run.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from slamrt.errors import OptimizerError
from slamrt.posegraph.g2o import read_g2o
from slamrt.posegraph.optimize import optimize
from slamrt.posegraph.problem import Problem

DEFAULT_FOLDER = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "pose-graph-g2o"


@dataclass
class OursRun:
    """One run of our optimizer."""

    init: str
    chi2: float
    time_s: float
    iterations: int
    converged: bool


@dataclass
class BenchRow:
    """One file's results; ``gtsam_*`` are None when gtsam is not installed."""

    file: str
    nodes: int
    edges: int
    start_chi2: float
    ours: list[OursRun] = field(default_factory=list)
    gtsam_chi2: float | None = None
    gtsam_time_s: float | None = None
    gtsam_iterations: int | None = None

    def best(self) -> OursRun:
        return min(self.ours, key=lambda r: r.chi2)

    def ratio(self) -> float | None:
        """Our best chi2 over gtsam's (<= 1.001 is the target)."""
        if self.gtsam_chi2 is None:
            return None
        return self.best().chi2 / max(self.gtsam_chi2, 1e-300)


def gtsam_available() -> tuple[bool, str]:
    """Whether gtsam imports, and a note saying why not."""
    try:
        import gtsam  # noqa: F401
    except Exception as exc:  # noqa: BLE001 - any import failure
        return False, f"gtsam not importable ({exc}); install the extra: pip install -e '.[bench]'"
    return True, ""


def _run_gtsam(path: Path, dim: int, problem: Problem, start_poses: dict[int, np.ndarray]):
    import gtsam

    graph, values = gtsam.readG2o(str(path), dim == 3)
    initial = gtsam.Values()
    first = problem.ids[0]
    for k in problem.ids:
        m = start_poses[k]
        if dim == 2:
            initial.insert(k, gtsam.Pose2(m[0, 3], m[1, 3], float(np.arctan2(m[1, 0], m[0, 0]))))
        else:
            initial.insert(k, gtsam.Pose3(gtsam.Rot3(m[:3, :3]), m[:3, 3]))
    if dim == 2:
        prior = gtsam.noiseModel.Isotropic.Sigma(3, 1e-6)
        graph.add(gtsam.PriorFactorPose2(first, initial.atPose2(first), prior))
    else:
        prior = gtsam.noiseModel.Isotropic.Sigma(6, 1e-6)
        graph.add(gtsam.PriorFactorPose3(first, initial.atPose3(first), prior))
    params = gtsam.LevenbergMarquardtParams()
    t0 = time.perf_counter()
    opt = gtsam.LevenbergMarquardtOptimizer(graph, initial, params)
    result = opt.optimize()
    elapsed = time.perf_counter() - t0
    mats = np.tile(np.eye(4), (len(problem.ids), 1, 1))
    for n, k in enumerate(problem.ids):
        if dim == 2:
            p = result.atPose2(k)
            mats[n] = _se2(p.theta(), p.x(), p.y())
        else:
            mats[n] = result.atPose3(k).matrix()
    return mats, elapsed, int(opt.iterations())


def _se2(theta: float, x: float, y: float) -> np.ndarray:
    m = np.eye(4)
    c, s = np.cos(theta), np.sin(theta)
    m[:2, :2] = [[c, -s], [s, c]]
    m[:2, 3] = x, y
    return m


def _score(problem: Problem, mats: np.ndarray) -> float:
    from slamrt.posegraph.graph import Node, PoseGraph

    tmp = PoseGraph(problem.dim)
    tmp.nodes = {k: Node(k, mats[n]) for n, k in enumerate(problem.ids)}
    return problem.chi2(problem.state_of(tmp))


def bench_file(path: Path, inits: tuple[str, ...] = ("chordal",), use_gtsam: bool = True):
    """Benchmark one g2o file: ours from each init, gtsam LM from the file's start."""
    data = read_g2o(path)
    graph = data.graph
    problem = Problem(graph)
    start = {k: n.pose.copy() for k, n in graph.nodes.items()}
    row = BenchRow(
        path.name, len(graph.nodes), len(graph.edges), problem.chi2(problem.state_of(graph))
    )
    for init in inits:
        for k, pose in start.items():
            graph.nodes[k].pose = pose.copy()
        res = optimize(graph, init=init)
        final = _score(problem, np.stack([graph.nodes[k].pose for k in problem.ids]))
        row.ours.append(OursRun(init, final, res.time_s, res.iterations, res.converged))
    if use_gtsam:
        mats, elapsed, its = _run_gtsam(path, graph.dimension, problem, start)
        row.gtsam_chi2, row.gtsam_time_s, row.gtsam_iterations = _score(problem, mats), elapsed, its
    return row


def run_bench(
    folder: Path | None = None, inits: tuple[str, ...] = ("chordal",), progress=None
) -> tuple[list[BenchRow], list[str]]:
    """Benchmark every ``*.g2o`` file in ``folder``; returns the rows and notes."""
    folder = Path(folder or DEFAULT_FOLDER)
    files = sorted(folder.glob("*.g2o"), key=lambda p: p.name.lower())
    if not files:
        raise OptimizerError("no .g2o files found", path=folder)
    ok, note = gtsam_available()
    notes = [] if ok else [note]
    rows = []
    for path in files:
        if progress is not None:
            progress(path.name)
        rows.append(bench_file(path, inits, ok))
    return rows, notes


def rows_as_json(rows: list[BenchRow], notes: list[str]) -> dict:
    """A JSON-serialisable summary."""
    out = []
    for r in rows:
        d = asdict(r)
        d["best_init"] = r.best().init
        d["ratio_to_gtsam"] = r.ratio()
        out.append(d)
    return {"files": out, "notes": notes, "target_ratio": 1.001}
